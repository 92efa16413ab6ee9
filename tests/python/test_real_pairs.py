"""The real stereo pairs (tools/real_pairs.py; test data only): each shipped checkpoint scores on
them what its label says, and the pairs are made as documented.

The label records `phasor eval` (onnxruntime) per pair and size. As in test_shipped.py, another
sitting gives the same numbers up to float32 summation order inside onnxruntime's kernels (about
1e-6 px a pixel): EPE moves by far less than 0.005 px, and D1 by the few pixels whose error sits
within that of the 3 px threshold, far below 0.05 percentage points (39 of Motorcycle's 79,005
known pixels at half size, the smaller pair). Half and third size are re-scored; full size, which
takes longer, is in the label too.
"""

import json
import subprocess

import numpy as np
import pytest
from conftest import RELEASE, ROOT, read_pfm, tool
from test_shipped import CHECKPOINTS, WEIGHTS

REAL = ROOT / "data" / "real"
EPE_TOLERANCE = 0.005
D1_TOLERANCE = 0.05
RESCORED = ("half", "third")

real_pairs = tool("real_pairs")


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


def test_motorcycle_calibration_is_scikit_images_at_each_size(pairs):
    """calib.txt at full size is scikit-image's documented camera (tests/python/test_depth.py
    checks the scaling to the smaller sizes)."""
    full = (pairs / "full" / "motorcycle" / "calib.txt").read_text()
    assert "cam0=[994.978000 0 311.193000; 0 994.978000 254.877000; 0 0 1]" in full
    assert "doffs=31.086000" in full and "baseline=193.001" in full and "width=741" in full


def test_each_size_sees_the_same_depths(pairs, tmp_path):
    """Each size's calib.txt turns its own truth into the same depths: a half-size pixel's depth
    is that of the full-size 2x2 block it was made from. The half-size truth is the block's mean
    disparity halved, with f and doffs halved too, so its depth is exactly the harmonic mean of
    the block's depths; float32 files leave a few roundings (measured: at most 2.1e-7)."""
    z = {}
    for size in ("full", "half"):
        pair = pairs / size / "motorcycle"
        out = tmp_path / f"{size}.pfm"
        o = run([RELEASE / "phasor", "depth", pair / "disp0GT.pfm", "--calib", pair / "calib.txt", "--depth", out])
        assert o.returncode == 0, o.stderr
        z[size] = read_pfm(out).astype(np.float64)
    h, w = z["half"].shape
    blocks = z["full"][: 2 * h, : 2 * w].reshape(h, 2, w, 2)
    # unknown depths are inf, whose reciprocal 0 would pass for a depth: those blocks drop out
    whole = np.isfinite(blocks).all((1, 3))
    harmonic = np.where(whole, 1 / np.where(whole[:, None, :, None], 1 / blocks, 1).mean((1, 3)), np.inf)
    known = np.isfinite(z["half"]) & whole
    relative = np.abs(z["half"][known] - harmonic[known]) / harmonic[known]
    assert known.sum() > 0.5 * h * w
    assert relative.max() < 1e-6, relative.max()


def test_a_real_point_cloud(pairs, tmp_path):
    """`phasor infer --calib --ply` on half-size Motorcycle with the shipped default, against the
    cloud of the truth (`phasor depth`)."""
    pair = pairs / "half" / "motorcycle"
    model = tmp_path / "model.onnx"
    o = run([RELEASE / "phasor-export", model])
    assert o.returncode == 0, o.stderr
    o = run(
        [RELEASE / "phasor", "infer", "--model", model, pair / "im0.png", pair / "im1.png", "-o", tmp_path / "d.pfm"]
        + ["--calib", pair / "calib.txt", "--depth", tmp_path / "z.pfm", "--ply", tmp_path / "p.ply", "--threads", "2"]
    )
    assert o.returncode == 0, o.stderr
    o = run(
        [RELEASE / "phasor", "depth", pair / "disp0GT.pfm", "--calib", pair / "calib.txt", "--left", pair / "im0.png"]
        + ["--depth", tmp_path / "z_truth.pfm", "--ply", tmp_path / "truth.ply"]
    )
    assert o.returncode == 0, o.stderr
    from plyfile import PlyData

    truth_z = read_pfm(tmp_path / "z_truth.pfm")
    known = np.isfinite(truth_z)
    z = read_pfm(tmp_path / "z.pfm")
    vertices = PlyData.read(str(tmp_path / "p.ply"))["vertex"]
    assert len(vertices) == np.isfinite(z).sum() == z.size
    assert len(PlyData.read(str(tmp_path / "truth.ply"))["vertex"]) == known.sum()
    # the truth's depths: 2.1 m to 5.0 m, as the scene (a motorcycle before a workshop wall) is
    assert 2.0 < truth_z[known].min() and truth_z[known].max() < 5.5
    # relative depth error is about the disparity's error over d + doffs: the shipped default's
    # (phasornet-real-v6) median is 0.48 px of a median 35.5 px here (1.4%), measured 1.5% in
    # depth (phasornet-real-v5 and -v4: 0.48 px, 1.5%; phasornet-real-v3: 0.49 px, 1.5%;
    # phasornet-real-v2: 0.50 px, 1.5%; phasornet-real-v1: 0.52 px, 1.6%; the procedural
    # checkpoint: 0.76 px, 2.4%);
    # 4% bounds it with room for another checkpoint, and a wrong focal length, baseline or doffs
    # moves it by far more (measured: doffs left out, 84%; a baseline 10% long, 12%)
    relative = np.abs(z - truth_z)[known] / truth_z[known]
    assert np.median(relative) < 0.04, np.median(relative)
    # the cloud holds the depth file's points, in the image's order
    zs = np.asarray(vertices["z"])
    np.testing.assert_allclose(zs, z.reshape(-1), rtol=1e-7)


@pytest.mark.parametrize("name", sorted(CHECKPOINTS))
def test_check_certifies_each_shipped_checkpoint_out_of_the_box(name, tmp_path):
    # a new user's first command (docs/deploy.md): exit 0 on every host, with the ambiguous
    # positions of the finest volume counted and every custom node held to its standard form
    model = tmp_path / "model.onnx"
    assert run([RELEASE / "phasor-export", model, *CHECKPOINTS[name]]).returncode == 0
    o = run([RELEASE / "phasor", "check", "--model", model])
    assert o.returncode == 0, o.stdout + o.stderr
    assert "positions ambiguous" in o.stdout and "certified" in o.stdout, o.stdout
    assert "every custom node agrees with its standard form" in o.stdout, o.stdout


def test_check_on_motorcycle_holds_every_pixel_given_one_volume(pairs, tmp_path):
    # tract against onnxruntime on Motorcycle as scikit-image ships it (741x500), the shipped
    # default: every output within 1e-5 of its scale given one volume, the volume itself too, and
    # a flipped peak only at an ambiguous position, reported with what it moves end to end
    model = tmp_path / "model.onnx"
    assert run([RELEASE / "phasor-export", model]).returncode == 0
    pair = [pairs / "full" / "motorcycle" / f"im{i}.png" for i in (0, 1)]
    o = run([RELEASE / "phasor", "check", "--model", model, "--images", *pair])
    assert o.returncode == 0, o.stdout + o.stderr
    rows = [line.split() for line in o.stdout.splitlines() if line.startswith("model (tract)")]
    given = {r[2]: float(r[7]) for r in rows if r[3:5] == ["one", "volume"]}
    assert set(given) == {"disparity", "disparity_init", "disparity_half", "disparity_quarter"}, o.stdout
    assert max(given.values()) <= 1e-5, given
    if "flipped at" in o.stdout:
        assert "end to end differs beyond the tolerance" in o.stdout, o.stdout


def test_the_measures_without_truth_read_the_right_view_at_x_minus_d():
    # a right view that is a ramp r(x) = x: the left pixel at x with disparity d reads x - d
    h, w = 2, 8
    right = np.tile(np.arange(w, dtype=np.float64), (h, 1))
    d = np.full((h, w), 1.5)
    got, inside = real_pairs.at_x_minus_d(right, d)
    assert inside[:, 2:].all() and not inside[:, :2].any()
    np.testing.assert_array_equal(got[:, 2:], np.broadcast_to(np.arange(2, w) - 1.5, (h, w - 2)))
    # a whole x reads its own pixel: an unknown neighbour leaves it known
    r = np.ones((1, 4))
    r[0, 2] = np.nan
    v, inside = real_pairs.at_x_minus_d(r, np.ones((1, 4)))
    assert v[0, 2] == 1.0 and inside[0, 1:].all()
    # consistent: a plane at 2 px seen at 2 px by both views, apart from the 2 columns the right
    # view does not see; a right map 1.5 px off is consistent nowhere
    plane = np.full((4, 10), 2.0)
    assert real_pairs.left_right_consistent(plane, plane) == pytest.approx(0.8)
    assert real_pairs.left_right_consistent(plane, plane + 1.5) == 0.0
    assert real_pairs.left_right_consistent(plane, plane + 1.0) == pytest.approx(0.8)
    # photometric: a right view that is the left moved by 3 px warps back exactly at d = 3, and a
    # grey step is seen where d is wrong
    rng = np.random.default_rng(0)
    left_image = rng.uniform(0, 255, (6, 40))
    right_image = np.roll(left_image, -3, axis=1)
    mean, above = real_pairs.photometric(left_image, right_image, np.full((6, 40), 3.0))
    assert mean == pytest.approx(0.0, abs=1e-12) and above == 0.0
    mean, above = real_pairs.photometric(left_image, right_image, np.full((6, 40), 5.0))
    assert mean > 20 and above > 0.5


def test_the_chessboard_room_is_scored_without_truth(pairs, tmp_path):
    """The chessboard room calibrated and rectified (`rectify-chessboard`), then `consistency` on
    one of its pairs at half size: both methods' measures within their ranges, and a model that
    agrees with SGBM on most of SGBM's own matches."""
    (tmp_path / "chessboard").symlink_to(pairs / "chessboard")
    assert real_pairs.main(["rectify-chessboard", str(tmp_path)]) == 0
    rectified = sorted(p.name for p in (tmp_path / "chessboard-rectified").iterdir())
    # opencv-doc ships 13 pairs, numbered 01 to 14 without 10
    assert rectified == [f"{n:02d}" for n in range(1, 15) if n != 10], rectified
    one = tmp_path / "pairs" / "06"
    one.mkdir(parents=True)
    for name in ("im0.png", "im1.png"):
        image = real_pairs.Image.open(tmp_path / "chessboard-rectified" / "06" / name)
        assert image.size == (640, 480)
        image.resize((320, 240), real_pairs.Image.Resampling.BOX).save(one / name)
    o = run([RELEASE / "phasor-export", tmp_path / "model.onnx"])
    assert o.returncode == 0, o.stderr
    assert (
        real_pairs.main(
            [
                "consistency",
                str(tmp_path / "pairs"),
                "--model",
                str(tmp_path / "model.onnx"),
                "--num-disp",
                "96",
                "--json",
                str(tmp_path / "c.json"),
            ]
        )  # fmt: skip
        == 0
    )
    table = json.loads((tmp_path / "c.json").read_text())
    row = table["06"]
    for method in ("phasornet", "sgbm"):
        m = row[method]
        assert 0 < m["lr_1px"] <= 1 and 0 <= m["photometric_over_10"] <= 1, (method, m)
        assert 0 < m["photometric"] < 255, (method, m)
    assert 0 < row["sgbm"]["matched"] < 1
    # rectified, the two methods agree on most of SGBM's matches (the board is a repeated
    # structure, so not on all). Measured on this pair at 320x240: 74.8% (SGBM with 112
    # disparities, `consistency` over all 13 pairs). Half is the bound: a model that takes the
    # wrong squares agrees on far fewer (pairs 03 and 05 at 640x480: 7.8% and 6.3%)
    assert row["phasornet"]["sgbm_agree_3px"] > 0.5, row
