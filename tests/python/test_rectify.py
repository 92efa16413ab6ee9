"""`phasor rectify` (Rust, Bouguet's method) against OpenCV's stereoRectify, initUndistortRectifyMap
and remap; and on a real rig, OpenCV's stereo_calib chessboards (opencv-doc, fetched by
scripts/fetch_data.sh real): after rectification a chessboard corner has one row in both views."""

import re
import subprocess
import sys

import cv2
import numpy as np
import pytest
from conftest import RELEASE, ROOT, read_pfm, tool
from phasornet.training.datasets import write_pfm
from plyfile import PlyData

CHESSBOARD = ROOT / "data" / "real" / "chessboard"
PAIRS = ["01", "02", "03", "04", "05", "06", "07", "08", "09", "11", "12", "13", "14"]
W, H = 320, 240


def run(args):
    return subprocess.run([str(a) for a in args], capture_output=True, text=True)


def write_storage(path, nodes):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for name, value in nodes.items():
        fs.write(name, value)
    fs.release()


def read_storage(path, names):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    out = {n: fs.getNode(n).mat() for n in names}
    fs.release()
    return out


# a rig with unequal cameras, both distortions, toe-in and roll; T in centimetres
K1 = np.array([[300.0, 0, 165.0], [0, 302.0, 118.0], [0, 0, 1]])
K2 = np.array([[305.0, 0, 158.0], [0, 304.0, 123.0], [0, 0, 1]])
D1 = np.array([[-0.25, 0.08, 0.001, -0.0015, -0.01]])
D2 = np.array([[0.1, -0.2, -0.002, 0.001, 0.03]])
R = cv2.Rodrigues(np.array([0.02, -0.04, 0.01]))[0]
T = np.array([[-6.2], [0.15], [0.3]])


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    d = tmp_path_factory.mktemp("rig")
    write_storage(d / "intrinsics.yml", {"M1": K1, "D1": D1, "M2": K2, "D2": D2})
    write_storage(d / "extrinsics.xml", {"R": R, "T": T})
    rng = np.random.default_rng(0)
    texture = cv2.resize(
        rng.integers(0, 255, (H // 8, W // 8, 3), dtype=np.uint8), (W, H), interpolation=cv2.INTER_CUBIC
    )
    cv2.imwrite(str(d / "l.png"), texture)
    cv2.imwrite(str(d / "r.png"), texture[::-1].copy())
    return d


def assert_rectifies_as_opencv(rig, tmp_path, calib, d1, d2, r, alpha):
    """`phasor rectify --calib` each of `calib` on the fixture's pair, against OpenCV's
    stereoRectify, initUndistortRectifyMap and remap on the same rig (K1, K2, T; d1, d2, r)."""
    out = [tmp_path / "l.png", tmp_path / "r.png"]
    o = run(
        [RELEASE / "phasor", "rectify", *[a for f in calib for a in ("--calib", f)], rig / "l.png", rig / "r.png"]
        + ["-o", *out, "--alpha", alpha, "--rectified-calib", tmp_path / "rect.yml"]
    )
    assert o.returncode == 0, o.stderr
    r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(K1, d1, K2, d2, (W, H), r, T, alpha=alpha)
    mine = read_storage(tmp_path / "rect.yml", ["R1", "R2", "P1", "P2", "Q"])
    # rotations: double precision throughout, both sides (a rotation vector goes through
    # Rodrigues' formula both ways: a few ulps)
    np.testing.assert_allclose(mine["R1"], r1, atol=1e-12)
    np.testing.assert_allclose(mine["R2"], r2, atol=1e-12)
    # OpenCV keeps the undistorted corners in float32 (2^-24 of a few hundred pixels is 2e-5 px
    # a point); measured: at most 1.5e-5 px, on P2's -f T_x of 1880
    for name, ref in [("P1", p1), ("P2", p2), ("Q", q)]:
        np.testing.assert_allclose(mine[name], ref, atol=1e-4, rtol=1e-9, err_msg=name)
    # the images: OpenCV's remap interpolates with 1/32-step fixed-point weights, which moves a
    # pixel by at most one grey level from exact bilinear sampling (measured: max 1, mean 0.0)
    for got, k, d, rr, pp, src in [(out[0], K1, d1, r1, p1, "l.png"), (out[1], K2, d2, r2, p2, "r.png")]:
        mx, my = cv2.initUndistortRectifyMap(k, d, rr, pp, (W, H), cv2.CV_32FC1)
        ref = cv2.remap(cv2.imread(str(rig / src)), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        diff = np.abs(ref.astype(int) - cv2.imread(str(got)).astype(int))
        assert diff.max() <= 1 and diff.mean() < 0.05, (src, diff.max(), diff.mean())


@pytest.mark.parametrize("alpha", [-1, 0, 0.5, 1])
def test_matches_opencv(rig, tmp_path, alpha):
    assert_rectifies_as_opencv(rig, tmp_path, [rig / "intrinsics.yml", rig / "extrinsics.xml"], D1, D2, R, alpha)


# every distortion model OpenCV writes: 4, 5 (above), 8 (rational), 12 (thin prism) and 14
# coefficients (the tilt at zero); the extra terms sized to move a corner by several pixels
MODELS = {
    "4": ([-0.2, 0.05, 0.002, -0.001], [0.08, -0.1, -0.001, 0.002]),
    "8": ([-0.25, 0.08, 0.001, -0.0015, -0.01, 0.05, -0.02, 0.01], [0.1, -0.2, -0.002, 0.001, 0.03, -0.04, 0.03, 0.02]),
    "12": (
        [-0.25, 0.08, 0.001, -0.0015, -0.01, 0.05, -0.02, 0.01, 0.004, -0.002, -0.003, 0.001],
        [0.1, -0.2, -0.002, 0.001, 0.03, -0.04, 0.03, 0.02, -0.005, 0.001, 0.004, -0.002],
    ),
    "14": (
        [-0.25, 0.08, 0.001, -0.0015, -0.01, 0.05, -0.02, 0.01, 0.004, -0.002, -0.003, 0.001, 0.0, 0.0],
        [0.1, -0.2, -0.002, 0.001, 0.03, -0.04, 0.03, 0.02, -0.005, 0.001, 0.004, -0.002, 0.0, 0.0],
    ),
}


def write_rig(tmp_path, d1, d2, r_stored):
    write_storage(tmp_path / "intrinsics.yml", {"M1": K1, "D1": d1, "M2": K2, "D2": d2})
    write_storage(tmp_path / "extrinsics.yml", {"R": r_stored, "T": T})
    return [tmp_path / "intrinsics.yml", tmp_path / "extrinsics.yml"]


@pytest.mark.parametrize(
    "model,r_form,alpha", [("4", "matrix", -1), ("8", "vector", 1), ("12", "matrix", 0.5), ("14", "vector", 1)]
)
def test_every_distortion_model_and_r_as_a_vector_match_opencv(rig, tmp_path, model, r_form, alpha):
    """Each model, with K's fx != fy, and R stored as stereoCalibrate's 3x3 matrix or as the 3x1
    rotation vector OpenCV's samples also write; the scaling alphas, whose rectangles each model
    bends its own way."""
    d1, d2 = (np.array([c]) for c in MODELS[model])
    stored = R if r_form == "matrix" else cv2.Rodrigues(R)[0]
    assert stored.shape == ((3, 3) if r_form == "matrix" else (3, 1))
    assert_rectifies_as_opencv(rig, tmp_path, write_rig(tmp_path, d1, d2, stored), d1, d2, R, alpha)


@pytest.mark.parametrize("yaw", [0.12, -0.12])
@pytest.mark.parametrize("alpha", [0, 1])
def test_a_toed_in_rig_matches_opencv_where_each_side_bounds_the_scale(rig, tmp_path, yaw, alpha):
    """A rig turned about y by 0.12 rad either way: one side of the rectified images reaches
    furthest out, so the scale's left and right terms (not only the top and bottom ones) decide
    alpha's crop."""
    r = cv2.Rodrigues(np.array([0.0, yaw, 0.0]))[0]
    d1, d2 = (np.array([c]) for c in MODELS["4"])
    assert_rectifies_as_opencv(rig, tmp_path, write_rig(tmp_path, d1, d2, r), d1, d2, r, alpha)


def test_the_rectified_cameras_give_depth(rig, tmp_path):
    """The rectified calibration feeds `phasor depth`: a constant disparity comes back at
    f b / d with OpenCV's f and b."""
    out = [tmp_path / "l.png", tmp_path / "r.png"]
    o = run(
        [RELEASE / "phasor", "rectify", "--calib", rig / "intrinsics.yml", "--calib", rig / "extrinsics.xml"]
        + [rig / "l.png", rig / "r.png", "-o", *out, "--rectified-calib", tmp_path / "rect.yml"]
    )
    assert o.returncode == 0, o.stderr
    d = np.full((H, W), 20.0, np.float32)
    np.save(tmp_path / "d.npy", d)
    o = run(
        [RELEASE / "phasor", "depth", tmp_path / "d.npy", "--calib", tmp_path / "rect.yml", "--calib-unit", "cm"]
        + ["--depth", tmp_path / "z.npy"]
    )
    assert o.returncode == 0, o.stderr
    _, _, p1, p2, _, _, _ = cv2.stereoRectify(K1, D1, K2, D2, (W, H), R, T, alpha=-1)
    baseline_m = -p2[0, 3] / p2[0, 0] / 100
    np.testing.assert_allclose(np.load(tmp_path / "z.npy"), p1[0, 0] * baseline_m / 20.0, rtol=1e-6)


CALIBRATE = ROOT / "graphs" / "phasornet" / "python" / "tools" / "calibrate.py"


@pytest.fixture(scope="module")
def chessboard_rig(tmp_path_factory):
    """The rig of OpenCV's stereo_calib sample, calibrated from its 13 chessboard pairs by
    tools/calibrate.py as a user runs it (OpenCV's stereoCalibrate with the sample's flags): 14
    distortion coefficients (the rational model, tilt zero), and T in mm for squares taken as
    25 mm (the sample does not give its board's size)."""
    assert (CHESSBOARD / "intrinsics.yml").is_file(), f"{CHESSBOARD}: run scripts/fetch_data.sh real"
    d = tmp_path_factory.mktemp("chessboard")
    o = run(
        [sys.executable, CALIBRATE, CHESSBOARD / "left*.jpg", CHESSBOARD / "right*.jpg"]
        + ["--board", "9x6", "--square", "25", "--unit", "mm", "-o", d]
    )
    assert o.returncode == 0, o.stderr
    # measured: 0.471 px, the sample's own 0.47; a board found in the wrong corner order is
    # pixels off
    rms = float(re.search(r"RMS reprojection error ([\d.]+) px", o.stdout)[1])
    assert rms < 1.0, o.stdout
    views = re.findall(r"^  left(\d+)\.jpg \+ right\1\.jpg: ([\d.]+) px left, ([\d.]+) px right$", o.stdout, re.M)
    assert [n for n, _, _ in views] == PAIRS, o.stdout
    # each view's error is an RMS over its 54 corners, so the whole RMS is theirs pooled (to the
    # 3 decimals printed, 5e-4 on each)
    pooled = np.sqrt(np.mean([float(e) ** 2 for _, *lr in views for e in lr]))
    assert abs(pooled - rms) < 2e-3, (pooled, rms)
    intr = read_storage(d / "intrinsics.yml", ["M1", "D1", "M2", "D2"])
    ext = read_storage(d / "extrinsics.yml", ["R", "T"])
    assert intr["D1"].size == 14
    size = cv2.imread(str(CHESSBOARD / "left01.jpg")).shape[1::-1]
    return d, intr, ext["R"], ext["T"], size


def corners(gray):
    ok, c = cv2.findChessboardCorners(gray, (9, 6))
    assert ok, "no chessboard found"
    return cv2.cornerSubPix(gray, c, (11, 11), (-1, -1), (3, 30, 0.01)).reshape(-1, 2)


def test_chessboard_rows_match_after_rectification(chessboard_rig, tmp_path):
    """Every pair of the sample, rectified with alpha 0: a corner's rows agree in the two views
    as well as after OpenCV's own rectification (stereoRectify + initUndistortRectifyMap +
    remap), and far better than before."""
    d, intr, r, t, size = chessboard_rig
    r1, r2, p1, p2, *_ = cv2.stereoRectify(intr["M1"], intr["D1"], intr["M2"], intr["D2"], size, r, t, alpha=0)
    maps = [
        cv2.initUndistortRectifyMap(intr["M1"], intr["D1"], r1, p1, size, cv2.CV_32FC1),
        cv2.initUndistortRectifyMap(intr["M2"], intr["D2"], r2, p2, size, cv2.CV_32FC1),
    ]
    out = [tmp_path / "l.png", tmp_path / "r.png"]
    means = []
    for pair in PAIRS:
        o = run(
            [RELEASE / "phasor", "rectify", "--calib", d / "intrinsics.yml", "--calib", d / "extrinsics.yml"]
            + [CHESSBOARD / f"left{pair}.jpg", CHESSBOARD / f"right{pair}.jpg", "-o", *out, "--alpha", "0"]
        )
        assert o.returncode == 0, o.stderr
        images = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in out]
        sources = [
            cv2.imread(str(CHESSBOARD / f"{side}{pair}.jpg"), cv2.IMREAD_GRAYSCALE) for side in ("left", "right")
        ]
        references = [cv2.remap(g, *m, cv2.INTER_LINEAR) for g, m in zip(sources, maps, strict=True)]
        # the same images as OpenCV's rectification: at alpha 0 and with this strongly distorted
        # lens OpenCV 5.1's scale differs from ours by 2e-5 (f 510.776 against 510.786 px), which
        # moves a pixel by at most 0.01 px, and OpenCV's 1/32-step weights add a grey level
        # (measured: means of 0.024 to 0.032 grey levels, at most 2)
        for ours, theirs in zip(images, references, strict=True):
            diff = np.abs(ours.astype(int) - theirs.astype(int))
            assert diff.mean() < 0.1 and diff.max() <= 3, (pair, diff.mean(), diff.max())
        ours, theirs, raw = (
            [corners(g) for g in images],
            [corners(g) for g in references],
            [corners(g) for g in sources],
        )
        rows = np.abs(ours[0][:, 1] - ours[1][:, 1])
        their_rows = np.abs(theirs[0][:, 1] - theirs[1][:, 1])
        assert abs(rows.max() - their_rows.max()) < 0.05, (pair, rows.max(), their_rows.max())
        # before: rows apart by pixels
        assert np.abs(raw[0][:, 1] - raw[1][:, 1]).mean() > 2.0, pair
        means.append(rows.mean())
    # after, measured: a mean row difference of 0.10 to 0.29 px per pair, and at most 0.43 to
    # 0.78 px but for one pair, 2.6 px, where OpenCV's own gives the same: the residual of the
    # calibration (0.47 px), not of the rectification
    assert max(means) < 0.5, means


def test_the_camera_chain_runs_on_the_chessboard_as_deploy_md_writes_it(chessboard_rig, tmp_path):
    """docs/deploy.md's chain on a real rig: calibrate (the fixture), rectify, then infer with the
    rectified calibration, writing depth and a cloud. Each file is checked against the one it
    came from: the depth is f B / (d + doffs) of the disparity with the rectified cameras' f, B
    and doffs, the cloud holds the known depths, and the board's corners, by their own
    disparities, land where OpenCV triangulates them. The model's accuracy on the board is not
    asserted here: it is a measurement (docs/training.md), and this checks the chain."""
    d, *_ = chessboard_rig
    left, right, rect = tmp_path / "L.png", tmp_path / "R.png", tmp_path / "rectified.yml"
    o = run(
        [RELEASE / "phasor", "rectify", "--calib", d / "intrinsics.yml", "--calib", d / "extrinsics.yml"]
        + [CHESSBOARD / "left03.jpg", CHESSBOARD / "right03.jpg", "-o", left, right, "--rectified-calib", rect]
    )
    assert o.returncode == 0, o.stderr
    model = tmp_path / "model.onnx"
    assert run([RELEASE / "phasor-export", model]).returncode == 0
    disparity, depth, cloud = tmp_path / "D.pfm", tmp_path / "Z.pfm", tmp_path / "C.ply"
    o = run(
        [RELEASE / "phasor", "infer", "--model", model, left, right, "-o", disparity]
        + ["--calib", rect, "--calib-unit", "mm", "--depth", depth, "--ply", cloud]
    )
    assert o.returncode == 0, o.stderr
    p = read_storage(rect, ["P1", "P2"])
    f, cx = p["P1"][0, 0], p["P1"][0, 2]
    baseline_m = -p["P2"][0, 3] / p["P2"][0, 0] / 1000
    doffs = p["P2"][0, 2] - cx
    disp, z = read_pfm(disparity), read_pfm(depth)
    known = np.isfinite(z)
    assert known.mean() > 0.5, known.mean()
    # float32 files of a float64 product: a relative 1e-6
    np.testing.assert_allclose(z[known], f * baseline_m / (disp[known] + doffs), rtol=1e-6)
    with open(cloud, "rb") as fh:
        header = fh.read(400).split(b"end_header\n")[0].decode()
    assert f"element vertex {known.sum()}" in header, header
    # the geometry apart from the model: the board's corners, found in both rectified views,
    # put their own disparities in a map that is unknown elsewhere, and `phasor depth` of it with
    # the rectified calibration gives the points OpenCV triangulates from P1 and P2
    gl, gr = (cv2.imread(str(v), cv2.IMREAD_GRAYSCALE) for v in (left, right))
    cl, cr = corners(gl), corners(gr)
    # a precondition, not the check: rows left apart by the calibration's own residual (0.47 px
    # RMS a view, so about 0.66 px RMS between the two views; the rows test
    # above measured 0.34 to 0.78 px on all but one pair, and the figures are deterministic, not
    # the host's), where a failed rectification leaves them pixels apart (over 2 px before it)
    assert np.abs(cl[:, 1] - cr[:, 1]).max() < 1.0, "the rectified rows of the corners differ"
    px = np.round(cl).astype(int)
    order = np.lexsort((px[:, 0], px[:, 1]))  # the cloud runs row by row, as the pixels do
    px, shift = px[order], (cl[:, 0] - cr[:, 0])[order]
    corner_map = np.full(disp.shape, np.inf, np.float32)
    corner_map[px[:, 1], px[:, 0]] = shift
    write_pfm(tmp_path / "corners.pfm", corner_map)
    points = tmp_path / "corners.ply"
    o = run(
        [RELEASE / "phasor", "depth", tmp_path / "corners.pfm", "--calib", rect, "--calib-unit", "mm"]
        + ["--left", left, "--ply", points]
    )
    assert o.returncode == 0, o.stderr
    v = PlyData.read(str(points))["vertex"]
    ours = np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float64)
    seen_right = np.stack([px[:, 0] - shift, px[:, 1]]).astype(np.float64)
    h = cv2.triangulatePoints(p["P1"], p["P2"], px.T.astype(np.float64), seen_right)
    theirs = (h[:3] / h[3]).T / 1000
    # float32 coordinates of about 0.3 m: 3e-8 m a unit of their last place
    np.testing.assert_allclose(ours, theirs, rtol=1e-6, atol=1e-7)


def test_calibrate_refuses_what_it_cannot_calibrate_by_name(tmp_path, capsys):
    """tools/calibrate.py's refusals: each is one line naming the argument or file, exit 2, and
    nothing is written."""
    calibrate = tool("calibrate")
    board = ["--board", "9x6", "--square", "25", "--unit", "mm", "-o", str(tmp_path)]
    lefts, rights = str(CHESSBOARD / "left0[1-3].jpg"), str(CHESSBOARD / "right0[1-3].jpg")
    blank = tmp_path / "blank"
    blank.mkdir()
    for i in range(3):
        cv2.imwrite(str(blank / f"l{i}.png"), np.full((480, 640), 128, np.uint8))
    (tmp_path / "broken.jpg").write_bytes(b"not a jpeg")
    cases = [
        ([lefts, str(CHESSBOARD / "right0[1-2].jpg"), *board], "3 left images but 2 right ones"),
        ([str(tmp_path / "none*.png"), rights, *board], "none*.png': no such files"),
        (
            [str(blank / "l*.png"), rights, *board],
            "l2.png: no 9x6 board found; pair left out\n"
            "calibrate: the board was found in both views of 0 pair(s); calibration needs at least 3",
        ),
        ([str(tmp_path / "broken.jpg"), str(CHESSBOARD / "right01.jpg"), *board], "broken.jpg: not an image"),
        (
            [lefts, rights, *board[:-1], str(tmp_path / "missing")],
            "-o " + str(tmp_path / "missing") + ": no such folder",
        ),
    ]
    for args, message in cases:
        assert calibrate.main(args) == 2, args
        assert message in capsys.readouterr().err, (args, message)
    for args, message in [
        ([lefts, rights, "--board", "9", *board[2:]], "--board '9': expected HxW"),
        ([lefts, rights, "--board", "1x6", *board[2:]], "--board 1x6: H is 1, outside 2 to 1000"),
        ([lefts, rights, *board[:2], "--square", "nan", *board[4:]], "--square nan: must be a positive"),
        ([lefts, rights, *board[:2], "--square", "-1", *board[4:]], "--square -1.0: must be a positive"),
    ]:
        with pytest.raises(SystemExit) as e:
            calibrate.main(args)
        assert e.value.code == 2 and message in capsys.readouterr().err, (args, message)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blank", "broken.jpg"]


BAD = [
    ({"M1": K1, "D1": D1, "M2": K2, "D2": D2, "R": R}, "T: missing"),
    ({"M1": K1, "D1": D1, "M2": K2, "D2": D2, "R": R * 1.01, "T": T}, "R: not a rotation"),
    ({"M1": K1, "D1": np.zeros((1, 6)), "M2": K2, "D2": D2, "R": R, "T": T}, "D1: OpenCV has 4, 5, 8, 12 or 14"),
    ({"M1": K1, "D1": D1, "M2": K2, "D2": D2, "R": R, "T": np.array([[0.1], [-6.0], [0.0]])}, "vertical rig"),
    ({"M1": np.eye(3) * -1, "D1": D1, "M2": K2, "D2": D2, "R": R, "T": T}, "M1: not a camera matrix"),
]


@pytest.mark.parametrize("nodes,message", BAD, ids=[m.split(":")[0] for _, m in BAD])
def test_bad_rigs_name_the_field(rig, tmp_path, nodes, message):
    write_storage(tmp_path / "rig.yml", nodes)
    out = [tmp_path / "l.png", tmp_path / "r.png"]
    o = run([RELEASE / "phasor", "rectify", "--calib", tmp_path / "rig.yml", rig / "l.png", rig / "r.png", "-o", *out])
    assert o.returncode == 1 and message in o.stderr, o.stderr
    assert "panicked" not in o.stderr
    assert not any(p.exists() for p in out)


def test_bad_arguments(rig, tmp_path):
    calib = ["--calib", rig / "intrinsics.yml", "--calib", rig / "extrinsics.xml"]
    cases = [
        ([rig / "l.png", rig / "r.png", "-o", tmp_path / "a.jpg", tmp_path / "b.png"], "names ending in .png"),
        ([rig / "l.png", rig / "r.png", "-o", tmp_path / "a.png", tmp_path / "a.png"], "twice"),
        ([rig / "l.png", rig / "r.png", "-o", rig / "l.png", tmp_path / "b.png"], "l.png"),
        ([rig / "l.png", rig / "r.png", "-o", tmp_path / "a.png", tmp_path / "b.png", "--alpha", "2"], "--alpha"),
    ]
    for args, message in cases:
        o = run([RELEASE / "phasor", "rectify", *calib, *args])
        assert o.returncode != 0 and message in o.stderr, (args, o.stderr)
    o = run(
        [RELEASE / "phasor", "rectify", "--calib", ROOT / "README.md", rig / "l.png", rig / "r.png"]
        + ["-o", tmp_path / "a.png", tmp_path / "b.png"]
    )
    assert o.returncode == 1 and "README.md: rectification reads OpenCV" in o.stderr, o.stderr
    assert not any(tmp_path.iterdir())


def test_a_calibration_for_another_image_size_is_refused(rig, tmp_path):
    """Intrinsics hold at the size they were calibrated at: a file that records 2x the pair's
    size (image_width/image_height, as calibration scripts write them) is refused, not applied
    to the smaller pair; the matching size goes through."""
    for (w, h), ok in [((2 * W, 2 * H), False), ((W, H), True)]:
        write_storage(
            tmp_path / "sized.yml", {"M1": K1, "D1": D1, "M2": K2, "D2": D2, "image_width": w, "image_height": h}
        )
        out = [tmp_path / "l.png", tmp_path / "r.png"]
        calib = ["--calib", tmp_path / "sized.yml", "--calib", rig / "extrinsics.xml"]
        o = run([RELEASE / "phasor", "rectify", *calib, rig / "l.png", rig / "r.png", "-o", *out])
        if ok:
            assert o.returncode == 0, o.stderr
        else:
            assert (
                o.returncode == 1
                and f"the calibration is for {2 * W}x{2 * H} images, but the pair is {W}x{H}" in o.stderr
            )
            assert not any(p.exists() for p in out), o.stderr
