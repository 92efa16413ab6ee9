"""The exported PhasorNet: onnx.checker's full check in both op forms, and Python onnxruntime with
the plugin agreeing with the standard-op export.

Tolerance 1e-5 of the disparity's scale: both files are float32 and differ only in how the FFT and
wavelet ops are computed (measured about 5e-7 of the scale).
"""
import subprocess

import numpy as np
import onnx
import pytest

from conftest import RELEASE, session


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    d = tmp_path_factory.mktemp("phasornet")
    paths = {}
    for form in ["custom", "standard"]:
        paths[form] = d / f"{form}.onnx"
        subprocess.run([str(RELEASE / "phasor-export"), str(paths[form]), "--ops", form], check=True)
    return paths


@pytest.mark.parametrize("form", ["custom", "standard"])
def test_full_check(exports, form):
    model = onnx.load(exports[form])
    onnx.checker.check_model(model, full_check=True)
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["phasornet.ops"] == form
    assert 5_035_000 <= int(meta["phasornet.parameters"]) <= 5_565_000


@pytest.mark.parametrize("shape", [(1, 3, 64, 128), (1, 3, 67, 131)])
def test_plugin_and_standard_forms_agree(exports, plugin, shape):
    rng = np.random.default_rng(9)
    left = rng.uniform(0, 255, shape).astype(np.float32)
    right = np.roll(left, -4, axis=3)
    feeds = {"left": left, "right": right}
    custom = session(exports["custom"], plugin).run(None, feeds)
    standard = session(exports["standard"]).run(None, feeds)
    h, w = shape[2:]
    for out, s in zip(custom, [1, 1, 2, 4]):
        assert out.shape == (shape[0], 1, -(-h // s), -(-w // s))
    for a, b in zip(custom, standard):
        assert np.abs(a - b).max() / np.abs(b).max() < 1e-5
