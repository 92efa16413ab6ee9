"""The exported PhasorNet: onnx.checker's full check in both op forms, and Python onnxruntime with
the plugin agreeing with the standard-op export.

Tolerance 1e-5 of each output's scale: both files are float32 and differ only in how the FFT,
wavelet and fused ops are computed, that is in summation order (measured about 5e-7 of the scale;
tests/python/test_twin.py holds both to 8x the float32 twin's own rounding). The exception is what
reads the finest volume when d_init's window takes another peak at a position whose top two
hypotheses are within 2 x 1e-5 of the volume's scale (docs/ops.md, the certificate): such a flip is
allowed there and nowhere else, and the outputs downstream of it are then certified by `phasor
check` on one volume (crates/cli/tests/cli/phasor.rs), not here.
"""

import subprocess

import numpy as np
import onnx
import pytest
from conftest import RELEASE, ROOT, session


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    d = tmp_path_factory.mktemp("phasornet")
    paths = {}
    for form in ["custom", "standard"]:
        paths[form] = d / f"{form}.onnx"
        # seeded: these tests are about the graph, whichever checkpoint ships (test_shipped.py)
        subprocess.run(
            [str(RELEASE / "phasor-export"), str(paths[form]), "--ops", form, "--seed", "0", "--probes"], check=True
        )
    return paths


OUTPUTS = ["disparity", "disparity_init", "disparity_half", "disparity_quarter"]
VOLUME = "probe.c2f.cvr1"


def relative(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def assert_agree(a, b):
    """Two runs' outputs (dicts) agree within 1e-5 of each one's scale; where d_init's peak
    flipped at an ambiguous position, the outputs that read the volume are not compared."""
    va, vb = a[VOLUME], b[VOLUME]
    assert relative(va, vb) < 1e-5
    top2 = np.partition(vb, -2, axis=1)[:, -2:]
    ambiguous = top2[:, 1] - top2[:, 0] <= 2e-5 * np.abs(vb).max()
    flipped = va.argmax(1) != vb.argmax(1)
    assert not (flipped & ~ambiguous).any(), "a peak flipped where the volume's top two are well apart"
    for name in OUTPUTS:
        if flipped.any() and name in ("disparity", "disparity_init"):
            continue
        assert relative(a[name], b[name]) < 1e-5, name


@pytest.mark.parametrize("form", ["custom", "standard"])
def test_full_check(exports, form):
    model = onnx.load(exports[form])
    onnx.checker.check_model(model, full_check=True)
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["phasornet.ops"] == form
    # pinned: dropping or resizing any module changes it (c2f.cvr4 alone is 247,328); a change
    # updates docs/architecture.md's table in the same commit (test_summary_is_the_documented_table)
    assert int(meta["phasornet.parameters"]) == 5_301_985


def table_rows(text):
    return [line for line in text.splitlines() if line.startswith("| ")]


def test_summary_is_the_documented_table(tmp_path):
    o = subprocess.run(
        [str(RELEASE / "phasor-export"), str(tmp_path / "m.onnx"), "--summary"],
        capture_output=True,
        text=True,
        check=True,
    )
    docs = (ROOT / "docs" / "architecture.md").read_text()
    section = docs.split("### Parameters and GFLOPs per module at 384x1248")[1].split("\n## ")[0]
    summary = table_rows(o.stdout)
    assert summary[0] == "| module | parameters | GFLOPs at 1x3x384x1248 |"
    assert summary[-1] == "| total | 5301985 | 570.96 |"
    assert table_rows(section) == summary


def test_odd_sizes_equal_the_crop_of_the_edge_padded_input(exports, plugin):
    # The graph pads H and W at the bottom and right to a multiple of 32 by repeating the edge, and
    # crops the outputs back. So a 67x131 pair must give the top-left 67x131 of what the same
    # pair, edge-padded by numpy to 96x160 (which the graph does not pad again), gives. Same
    # float32 graph on the same padded tensor: equal to rounding (1e-5 of scale); padding the
    # top or left instead moves the disparity by about 0.5 px.
    rng = np.random.default_rng(3)
    left = rng.uniform(0, 255, (1, 3, 67, 131)).astype(np.float32)
    right = np.roll(left, -3, axis=3)
    pad = ((0, 0), (0, 0), (0, 96 - 67), (0, 160 - 131))
    s = session(exports["custom"], plugin)
    names = OUTPUTS + [VOLUME]
    odd = dict(zip(names, s.run(names, {"left": left, "right": right}), strict=True))
    padded = s.run(names, {"left": np.pad(left, pad, mode="edge"), "right": np.pad(right, pad, mode="edge")})
    padded = dict(zip(names, padded, strict=True))
    for name, scale in zip(OUTPUTS, [1, 1, 2, 4], strict=True):
        h, w = -(-67 // scale), -(-131 // scale)
        padded[name] = padded[name][..., :h, :w]
        assert odd[name].shape == padded[name].shape == (1, 1, h, w)
    # the volume is at the padded size in both runs: the same positions
    assert_agree(odd, padded)


@pytest.mark.parametrize("shape", [(1, 3, 64, 128), (1, 3, 67, 131)])
def test_plugin_and_standard_forms_agree(exports, plugin, shape):
    rng = np.random.default_rng(9)
    left = rng.uniform(0, 255, shape).astype(np.float32)
    right = np.roll(left, -4, axis=3)
    feeds = {"left": left, "right": right}
    runs = []
    for s in (session(exports["custom"], plugin), session(exports["standard"])):
        names = [o.name for o in s.get_outputs()]
        runs.append(dict(zip(names, s.run(None, feeds), strict=True)))
    h, w = shape[2:]
    for name, s in zip(OUTPUTS, [1, 1, 2, 4], strict=True):
        assert runs[0][name].shape == (shape[0], 1, -(-h // s), -(-w // s))
    assert_agree(runs[0], runs[1])


def test_the_disparity_is_aligned_with_the_left_image(tmp_path, plugin):
    # The disparity map is in the left image's coordinates: a bright 5x5 patch in the left view
    # at (y0, x0) changes the disparity most near (y0, x0), even under seeded weights. Measured:
    # the peak lies within 2 px of the patch; padding on the wrong side, or a crop off by the
    # padding, moves it by about 31 px. 4 px allows for the receptive field's asymmetry.
    # The paper's full soft-argmin (d_init_window 0): the default's window jumps by whole
    # hypotheses wherever the patch tips a far pixel's largest one (measured: 17 px away), and
    # padding and cropping are the same with it or without it.
    (tmp_path / "paper.json").write_text("{}")
    model = tmp_path / "paper.onnx"
    export = [str(RELEASE / "phasor-export"), str(model), "--config", str(tmp_path / "paper.json"), "--seed", "0"]
    subprocess.run(export, check=True, capture_output=True)
    rng = np.random.default_rng(3)
    left = rng.uniform(0, 255, (1, 3, 67, 131)).astype(np.float32)
    s = session(model, plugin)

    def disparity(left):
        return s.run(["disparity"], {"left": left, "right": np.roll(left, -3, axis=3)})[0][0, 0]

    base = disparity(left)
    for y0, x0 in [(20, 40), (45, 100), (10, 10), (60, 125)]:
        patched = left.copy()
        patched[..., y0 - 2 : y0 + 3, x0 - 2 : x0 + 3] = 255.0
        diff = np.abs(disparity(patched) - base)
        y, x = np.unravel_index(diff.argmax(), diff.shape)
        assert abs(y - y0) <= 4 and abs(x - x0) <= 4, ((y0, x0), (y, x))
