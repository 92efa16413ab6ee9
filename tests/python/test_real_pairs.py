"""The real stereo pairs (tools/real_pairs.py; test data only): each shipped checkpoint scores on
them what its label says, and the pairs are made as documented.

The label records `phasor eval` (onnxruntime) per pair and size. As in test_shipped.py, another
sitting gives the same numbers up to float32 summation order inside onnxruntime's kernels (about
1e-6 px a pixel): EPE moves by far less than 0.005 px, and D1 by the few pixels whose error sits
within that of the 3 px threshold, far below 0.05 percentage points (39 of Motorcycle's 79,005
known pixels at half size, the smaller pair). Half and third size are re-scored; full size, which
takes longer, is in the label too.
"""

import importlib.util
import json
import subprocess

import numpy as np
import pytest
from conftest import RELEASE, ROOT, read_pfm
from test_shipped import CHECKPOINTS, WEIGHTS

REAL = ROOT / "data" / "real"
EPE_TOLERANCE = 0.005
D1_TOLERANCE = 0.05
RESCORED = ("half", "third")

spec = importlib.util.spec_from_file_location("real_pairs", ROOT / "graphs/phasornet/python/tools/real_pairs.py")
real_pairs = importlib.util.module_from_spec(spec)
spec.loader.exec_module(real_pairs)


def run(args):
    return subprocess.run([str(a) for a in args], capture_output=True, text=True)


@pytest.fixture(scope="module")
def pairs():
    assert (REAL / "pairs.json").is_file(), (
        f"{REAL} is missing: scripts/setup.sh --dev fetches it (scripts/fetch_data.sh real)"
    )
    return REAL


@pytest.fixture(scope="module", params=sorted(CHECKPOINTS))
def scored(request, pairs, tmp_path_factory):
    name = request.param
    label = json.loads((WEIGHTS / f"{name}.json").read_text())
    d = tmp_path_factory.mktemp("real")
    o = run([RELEASE / "phasor-export", d / "model.onnx", *CHECKPOINTS[name]])
    assert o.returncode == 0, o.stderr
    results = {}
    for size in RESCORED:
        o = run(
            [
                RELEASE / "phasor",
                "eval",
                "--model",
                d / "model.onnx",
                "--dataset",
                "middlebury",
                "--root",
                pairs / size,
                "--json",
                d / f"{size}.json",
                "--threads",
                "2",
            ]
        )
        assert o.returncode == 0, o.stderr
        results[size] = {i["image"]: i for i in json.loads((d / f"{size}.json").read_text())["images"]}
    return label, results


def test_scores_its_documented_real_pair_figures(scored):
    label, results = scored
    for size in RESCORED:
        want = label["real_pairs"]["model"][size]
        assert sorted(results[size]) == sorted(want) == ["aloe", "motorcycle"]
        for pair, w in want.items():
            got = results[size][pair]
            assert abs(got["epe"] - w["epe"]) <= EPE_TOLERANCE, (size, pair, got["epe"], w["epe"])
            assert abs(got["d1"] - w["d1"]) <= D1_TOLERANCE, (size, pair, got["d1"], w["d1"])


def test_the_pairs_are_the_documented_sizes(pairs):
    # Aloe 1282x1110 and Motorcycle 741x500, box-filtered by 2 and 3 (remainders cropped)
    want = {"aloe": (1110, 1282), "motorcycle": (500, 741)}
    for size, k in real_pairs.SIZES.items():
        for pair, (h, w) in want.items():
            gt = read_pfm(pairs / size / pair / "disp0GT.pfm")
            assert gt.shape == (h // k, w // k), (size, pair, gt.shape)
            known = gt[np.isfinite(gt)]
            assert known.size > 0.5 * gt.size and known.min() > 0
    # Aloe's truth reaches about 210 px at full size; halving halves it
    full = read_pfm(pairs / "full" / "aloe" / "disp0GT.pfm")
    half = read_pfm(pairs / "half" / "aloe" / "disp0GT.pfm")
    assert np.nanmax(np.where(np.isfinite(half), half, np.nan)) == pytest.approx(
        np.nanmax(np.where(np.isfinite(full), full, np.nan)) / 2, abs=1.0
    )


def test_a_smaller_truth_is_unknown_across_depth_edges():
    d = np.full((4, 6), 10.0, np.float32)
    d[:, 3:] = 40.0  # an edge inside the middle 2x2 block's columns 2..3
    d[0, 0] = np.inf  # one unknown pixel
    small = real_pairs.shrink_truth(d, 2)
    assert small.shape == (2, 3)
    assert np.isinf(small[0, 0])  # a block with an unknown pixel
    assert np.isinf(small[0, 1]) and np.isinf(small[1, 1])  # 10 and 40 in one block: no disparity
    assert small[1, 0] == 5.0 and small[0, 2] == 20.0  # the mean, halved with the width
    img = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    assert real_pairs.shrink_image(img, 3).shape == (1, 2, 3)
    assert real_pairs.shrink_image(img, 2)[0, 0, 0] == round(img[:2, :2, 0].mean())
