"""The Python deployment example (examples/python/infer.py) gets the Rust result."""

import subprocess
import sys

import numpy as np
import pytest
from conftest import RELEASE, ROOT, read_pfm

EXAMPLE = ROOT / "examples" / "python" / "infer.py"
# Cross-runtime agreement as in the Rust PhasorNet tests: kernels that sum in another order differ
# by float32 rounding, a few 1e-7 of the disparities' scale; 1e-5 leaves room and still fails on
# any wrong pixel, border or layout.
TOLERANCE = 1e-5


def run(args, **kw):
    return subprocess.run([str(a) for a in args], capture_output=True, text=True, **kw)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("deploy")
    o = run([RELEASE / "phasor-export", d / "model.onnx"])
    assert o.returncode == 0, o.stderr
    # an odd size: the graph pads to a multiple of 32 and crops back
    o = run([RELEASE / "phasor", "synth", d / "pairs", "--count", "1", "--size", "67x131"])
    assert o.returncode == 0, o.stderr
    return d, d / "pairs" / "scene_000"


def test_the_example_matches_phasor_infer_in_both_backends(setup, plugin):
    d, scene = setup
    py_npy, py_pfm = d / "python.npy", d / "python.pfm"
    for out in (py_npy, py_pfm):
        o = run(
            [
                sys.executable,
                EXAMPLE,
                "--model",
                d / "model.onnx",
                "--plugin",
                plugin,
                scene / "im0.png",
                scene / "im1.png",
                "-o",
                out,
            ]
        )
        assert o.returncode == 0, o.stderr
    python = np.load(py_npy)
    assert python.shape == (67, 131) and python.dtype == np.float32
    assert np.array_equal(read_pfm(py_pfm), python)
    assert np.isfinite(python).all() and python.std() > 0
    for backend in ("ort", "tract"):
        out = d / f"rust-{backend}.npy"
        o = run(
            [
                RELEASE / "phasor",
                "infer",
                "--model",
                d / "model.onnx",
                "--backend",
                backend,
                scene / "im0.png",
                scene / "im1.png",
                "-o",
                out,
            ]
        )
        assert o.returncode == 0, o.stderr
        rust = np.load(out)
        assert rust.shape == python.shape
        scale = np.abs(rust).max()
        worst = np.abs(rust.astype(np.float64) - python).max()
        assert worst <= TOLERANCE * scale, f"{backend}: max |diff| {worst} of scale {scale}"


def test_a_custom_op_model_without_the_plugin_fails_clearly(setup):
    d, scene = setup
    out = d / "none.npy"
    o = run([sys.executable, EXAMPLE, "--model", d / "model.onnx", scene / "im0.png", scene / "im1.png", "-o", out])
    assert o.returncode != 0
    assert "needs the phasornet_ops package or --plugin" in o.stderr and "Traceback" not in o.stderr, o.stderr
    assert not out.exists()


def test_missing_and_mismatched_inputs_fail_clearly(setup, plugin, tmp_path):
    d, scene = setup
    o = run(
        [
            sys.executable,
            EXAMPLE,
            "--model",
            d / "model.onnx",
            "--plugin",
            plugin,
            scene / "im0.png",
            tmp_path / "nope.png",
            "-o",
            tmp_path / "x.npy",
        ]
    )
    assert o.returncode != 0 and "nope.png: no such file" in o.stderr, o.stderr
    from PIL import Image

    Image.new("RGB", (130, 67)).save(tmp_path / "small.png")
    o = run(
        [
            sys.executable,
            EXAMPLE,
            "--model",
            d / "model.onnx",
            "--plugin",
            plugin,
            scene / "im0.png",
            tmp_path / "small.png",
            "-o",
            tmp_path / "x.npy",
        ]
    )
    assert o.returncode != 0 and "131x67" in o.stderr and "130x67" in o.stderr, o.stderr
    assert "Traceback" not in o.stderr and not (tmp_path / "x.npy").exists()
