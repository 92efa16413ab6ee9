"""Depth and point clouds (`phasor infer --calib ... --depth/--ply`, `phasor depth`): a slanted
plane at a known place, rendered exactly, must come back as that plane; each calibration format
(Middlebury, KITTI, OpenCV YAML and XML as OpenCV itself writes them) must give the same camera;
bad calibrations are refused by file and field; the PLY opens in plyfile, a reader we did not
write."""

import re
import subprocess

import cv2
import numpy as np
import pytest
from conftest import RELEASE, read_pfm
from phasornet.training.datasets import write_pfm
from PIL import Image
from plyfile import PlyData

H, W = 128, 256
# the plane's disparity d = A + B x + C y (px), and the rig at this size
A, B, C = 14.0, 0.04, 0.02
FOCAL, BASELINE_M, DOFFS, CX, CY = 500.0, 0.12, 3.0, 127.5, 63.5


def run(args):
    return subprocess.run([str(a) for a in args], capture_output=True, text=True)


def plane_disparity(h=H, w=W, scale=1.0):
    """The plane's disparity at the pixel centres of an image `scale` times this size (px of
    that image): a resized pixel centre x' sits at (x' + 0.5) / scale - 0.5 here."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    x0, y0 = (x + 0.5) / scale - 0.5, (y + 0.5) / scale - 0.5
    return (A + B * x0 + C * y0) * scale


def texture(x, y, seed=3):
    """A colour texture defined everywhere, so both views are sampled exactly: sinusoids with
    amplitudes falling as 1/sqrt(frequency), flatter than natural images' 1/f so that fine
    detail is there to match."""
    rng = np.random.default_rng(seed)
    out = np.zeros((*x.shape, 3))
    for _ in range(200):
        f = np.exp(rng.uniform(np.log(0.004), np.log(0.25)))
        angle = rng.uniform(0, np.pi)
        u, v = f * np.cos(angle), f * np.sin(angle)
        wave = np.sin(2 * np.pi * (u * x + v * y) + rng.uniform(0, 2 * np.pi))
        out += (rng.uniform(-1, 1, 3) / np.sqrt(f))[None, None] * wave[..., None]
    out -= out.min()
    return (out / out.max() * 235 + 10).round().astype(np.uint8)


def plane_pair():
    """The left view T(x, y) and the right view, where left pixel x lands at x - d(x, y): right
    pixel x' shows T((x' + A + C y) / (1 - B), y)."""
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    return texture(x, y), texture((x + A + C * y) / (1 - B), y)


def middlebury_calib(scale=1.0):
    """calib.txt of the rig for images `scale` times this size (the Middlebury layout)."""
    f, cx, cy, doffs = FOCAL * scale, (CX + 0.5) * scale - 0.5, (CY + 0.5) * scale - 0.5, DOFFS * scale
    return (
        f"cam0=[{f} 0 {cx}; 0 {f} {cy}; 0 0 1]\ncam1=[{f} 0 {cx + doffs}; 0 {f} {cy}; 0 0 1]\n"
        f"doffs={doffs}\nbaseline={BASELINE_M * 1000}\nwidth={round(W * scale)}\nheight={round(H * scale)}\n"
        "ndisp=64\n"
    )


def true_plane():
    """The plane n . P = FOCAL * BASELINE in the left camera's frame (metres), from
    (d + doffs) Z = f b with x = f X / Z + cx and y = f Y / Z + cy."""
    n = np.array([B * FOCAL, C * FOCAL, A + DOFFS + B * CX + C * CY])
    return n, FOCAL * BASELINE_M


def read_ply(path):
    v = PlyData.read(str(path))["vertex"]
    return np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float64), np.stack([v["red"], v["green"], v["blue"]], 1)


def ply_camera(path):
    """The camera the PLY's header comment records: full precision, unlike the stderr line."""
    comment = PlyData.read(str(path)).comments[0]
    return {k: float(v) for k, v in re.findall(r"(\w+) (-?[\d.e+-]+)", comment)}


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("plane")
    left, right = plane_pair()
    Image.fromarray(left).save(d / "im0.png")
    Image.fromarray(right).save(d / "im1.png")
    write_pfm(d / "truth.pfm", plane_disparity().astype(np.float32))
    (d / "calib.txt").write_text(middlebury_calib())
    return d


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "model.onnx"
    o = run([RELEASE / "phasor-export", path])
    assert o.returncode == 0, o.stderr
    return path


def test_the_true_disparity_gives_the_plane_exactly(scene, tmp_path):
    o = run(
        [RELEASE / "phasor", "depth", scene / "truth.pfm", "--left", scene / "im0.png", "--calib", scene / "calib.txt"]
        + ["--depth", tmp_path / "z.npy", "--ply", tmp_path / "p.ply"]
    )
    assert o.returncode == 0, o.stderr
    assert "Middlebury calib.txt, at its size" in o.stderr, o.stderr
    d = plane_disparity()
    z_true = FOCAL * BASELINE_M / (d + DOFFS)
    z = np.load(tmp_path / "z.npy")
    # float32 storage: 2^-24 relative, with room for the float32 disparity it was made from
    np.testing.assert_allclose(z, z_true, rtol=4e-7)
    points, colours = read_ply(tmp_path / "p.ply")
    assert len(points) == H * W
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    expected = np.stack([(x - CX) * z_true / FOCAL, (y - CY) * z_true / FOCAL, z_true], -1).reshape(-1, 3)
    np.testing.assert_allclose(points, expected, rtol=4e-7, atol=1e-7)
    n, offset = true_plane()
    np.testing.assert_allclose(points @ n, offset, rtol=2e-6)
    np.testing.assert_array_equal(colours, np.asarray(Image.open(scene / "im0.png")).reshape(-1, 3))
    assert ply_camera(tmp_path / "p.ply")["fx"] == FOCAL


@pytest.mark.parametrize("scale", [0.5, 2.0])
def test_a_resized_pair_keeps_its_depth(scene, tmp_path, scale):
    """The calibration is for the full-size pair; the pair and its disparity are resized. A
    resized pixel sees the point the full-size pixel at its centre saw, at the same depth."""
    h, w = round(H * scale), round(W * scale)
    write_pfm(tmp_path / "d.pfm", plane_disparity(h, w, scale).astype(np.float32))
    Image.new("RGB", (w, h), (90, 120, 150)).save(tmp_path / "left.png")
    o = run(
        [RELEASE / "phasor", "depth", tmp_path / "d.pfm", "--calib", scene / "calib.txt", "--depth", tmp_path / "z.pfm"]
        + ["--left", tmp_path / "left.png", "--ply", tmp_path / "p.ply"]
    )
    assert o.returncode == 0, o.stderr
    assert f"scaled from {W}x{H} to {w}x{h}" in o.stderr, o.stderr
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    x0, y0 = (x + 0.5) / scale - 0.5, (y + 0.5) / scale - 0.5
    z_true = FOCAL * BASELINE_M / (A + B * x0 + C * y0 + DOFFS)
    np.testing.assert_allclose(read_pfm(tmp_path / "z.pfm"), z_true, rtol=4e-7)
    # and the same point: the full-size pixel (x0, y0)'s
    expected = np.stack([(x0 - CX) * z_true / FOCAL, (y0 - CY) * z_true / FOCAL, z_true], -1).reshape(-1, 3)
    np.testing.assert_allclose(read_ply(tmp_path / "p.ply")[0], expected, rtol=4e-7, atol=1e-7)


def test_the_model_gives_back_the_plane(scene, model, tmp_path):
    """Through the shipped default on the rendered pair, with a calibration made for twice the
    size (so the scaling is on the path too)."""
    (tmp_path / "calib2x.txt").write_text(middlebury_calib(2.0))
    o = run(
        [RELEASE / "phasor", "infer", "--model", model, scene / "im0.png", scene / "im1.png", "-o", tmp_path / "d.pfm"]
        + ["--calib", tmp_path / "calib2x.txt", "--depth", tmp_path / "z.pfm", "--ply", tmp_path / "p.ply"]
        + ["--threads", "2"]
    )
    assert o.returncode == 0, o.stderr
    assert f"scaled from {2 * W}x{2 * H} to {W}x{H}" in o.stderr, o.stderr
    pred = read_pfm(tmp_path / "d.pfm")
    truth = plane_disparity()
    # the right view holds only left pixels with x >= d: score where both views see the plane
    seen = np.zeros((H, W), bool)
    seen[:, 32:] = True
    err = np.abs(pred - truth)[seen]
    # the disparity first, so that what follows is about a plane that was found: the shipped
    # default (phasornet-real-v6) measured a median of 0.19 px and a 95th percentile of 0.60 px
    # here (phasornet-real-v5: 0.18 and 0.59; phasornet-real-v4: 0.25 and 0.72; phasornet-real-v3:
    # 0.27 and 0.73; phasornet-real-v2: 0.26 and 0.79; phasornet-real-v1: 0.25 and 0.83; the
    # procedural checkpoint: 0.65 and 1.68);
    # the bounds leave room for another checkpoint, and a lost plane is off by many pixels
    assert np.median(err) < 1.0 and np.percentile(err, 95) < 2.5, (np.median(err), np.percentile(err, 95))
    # the depth file is the depth of the model's own disparity (float32 rounding), unknown where
    # d + doffs is below --min-disparity's 1 px. In the strip the right view does not see, a model
    # may guess below that (phasornet-real-v6: none, d + doffs at least 8.2 px; phasornet-real-v5:
    # none, 5.4 px; phasornet-real-v4: 2 pixels in the first 2 columns, d + doffs down to 0.12
    # px; phasornet-real-v3: 6 pixels in the first 4 columns)
    z = read_pfm(tmp_path / "z.pfm")
    kept = pred.astype(np.float64) + DOFFS >= 1.0
    assert kept[seen].all() and kept.sum() > 0.99 * H * W, kept.sum()
    np.testing.assert_allclose(
        z, np.where(kept, FOCAL * BASELINE_M / (pred.astype(np.float64) + DOFFS), np.inf), rtol=4e-7
    )
    # every point is as far from the true plane as its disparity error puts it: the point is
    # Z r with r = ((x - cx) / f, (y - cy) / f, 1), and n . r = d_true + doffs, so its distance
    # |n . Z r - f b| / |n| is exactly Z |d - d_true| / |n|. The PLY's float32 coordinates round
    # n . P (about f b = 60) by a few 1e-6, which is the absolute tolerance
    points, _ = read_ply(tmp_path / "p.ply")
    assert len(points) == kept.sum()  # one vertex per pixel with a depth, row by row
    n, offset = true_plane()
    distance = np.abs(points @ n - offset) / np.linalg.norm(n)
    expected = (z * np.abs(pred - truth))[kept] / np.linalg.norm(n)
    np.testing.assert_allclose(distance, expected, rtol=1e-5, atol=2e-6)
    # and as a whole the cloud is that plane: a median disparity error of 0.65 px (the
    # procedural checkpoint's) is 2.8% of the median d + doffs (23 px), which bounds how far a
    # point moves along its ray; measured here: a median distance of 0.76% of the median depth
    # (phasornet-real-v3: 0.81%; phasornet-real-v2: 0.77%; phasornet-real-v1: 0.76%; the
    # procedural checkpoint: 2.0%)
    relative = np.median(distance[seen[kept]]) / np.median(points[:, 2])
    assert relative < 0.035, relative


def opencv_rig(tmp_path):
    """A rig rectified by OpenCV's stereoRectify, saved by OpenCV's FileStorage in YAML and XML;
    translations in centimetres."""
    k = np.array([[520.0, 0, 130.0], [0, 522.0, 62.0], [0, 0, 1]])
    r = cv2.Rodrigues(np.array([0.01, -0.02, 0.005]))[0]
    t = np.array([-11.5, 0.2, 0.3])
    r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(k, np.zeros(5), k, np.zeros(5), (W, H), r, t.reshape(3, 1), alpha=0)
    files = {}
    for ext in ("yml", "xml"):
        path = tmp_path / f"extrinsics.{ext}"
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        for name, m in [("R", r), ("T", t.reshape(3, 1)), ("R1", r1), ("R2", r2), ("P1", p1), ("P2", p2), ("Q", q)]:
            fs.write(name, m)
        fs.release()
        files[ext] = path
    q_only = tmp_path / "q.yml"
    fs = cv2.FileStorage(str(q_only), cv2.FILE_STORAGE_WRITE)
    fs.write("Q", q)
    fs.release()
    files["q"] = q_only
    intrinsics = tmp_path / "intrinsics.yml"
    fs = cv2.FileStorage(str(intrinsics), cv2.FILE_STORAGE_WRITE)
    for name, m in [("M1", k), ("D1", np.zeros((1, 5))), ("M2", k), ("D2", np.zeros((1, 5)))]:
        fs.write(name, m)
    fs.release()
    files["intrinsics"] = intrinsics
    return p1, p2, files


def test_opencv_files_as_opencv_writes_them(scene, tmp_path):
    p1, p2, files = opencv_rig(tmp_path)
    want = {
        "fx": p1[0, 0],
        "cx": p1[0, 2],
        "cy": p1[1, 2],
        "baseline": -p2[0, 3] / p2[0, 0] * 0.01,
        "doffs": p2[0, 2] - p1[0, 2],
    }
    assert want["baseline"] > 0.11
    for case in (["yml"], ["xml"], ["q"], ["intrinsics", "yml"]):
        calib = [a for c in case for a in ("--calib", files[c])]
        ply = tmp_path / f"{'-'.join(case)}.ply"
        o = run(
            [RELEASE / "phasor", "depth", scene / "truth.pfm", "--left", scene / "im0.png", *calib]
            + ["--calib-unit", "cm", "--ply", ply]
        )
        assert o.returncode == 0, (case, o.stderr)
        got = ply_camera(ply)
        for k, v in want.items():
            # Q stores -1/Tx and (cx - cx')/Tx, which cost a rounding or two
            assert got[k] == pytest.approx(v, rel=1e-12, abs=1e-9), (case, k, got[k], v)
    # without the unit
    o = run([RELEASE / "phasor", "depth", scene / "truth.pfm", "--calib", files["yml"], "--depth", tmp_path / "z.pfm"])
    assert o.returncode == 1 and "--calib-unit" in o.stderr, o.stderr
    # the cameras before rectification are not enough
    o = run(
        [RELEASE / "phasor", "depth", scene / "truth.pfm", "--calib", files["intrinsics"], "--calib-unit", "cm"]
        + ["--depth", tmp_path / "z.pfm"]
    )
    assert o.returncode == 1 and "rectify the pair first" in o.stderr, o.stderr
    assert not (tmp_path / "z.pfm").exists()


def test_kitti_and_middlebury_agree(scene, tmp_path):
    """The same rig as KITTI's calib_cam_to_cam.txt: P_rect = K [I | t], t_x = -b for the right."""
    p2 = f"{FOCAL} 0 {CX} 0 0 {FOCAL} {CY} 0 0 0 1 0"
    p3 = f"{FOCAL} 0 {CX + DOFFS} {-FOCAL * BASELINE_M} 0 {FOCAL} {CY} 0 0 0 1 0"
    kitti = tmp_path / "calib_cam_to_cam.txt"
    kitti.write_text(
        f"calib_time: 09-Jan-2012 13:57:47\nS_rect_02: {W}.0 {H}.0\nP_rect_02: {p2}\n"
        f"S_rect_03: {W}.0 {H}.0\nP_rect_03: {p3}\n"
    )
    outs = {}
    for name, calib in [("kitti", kitti), ("middlebury", scene / "calib.txt")]:
        outs[name] = tmp_path / f"{name}.pfm"
        o = run([RELEASE / "phasor", "depth", scene / "truth.pfm", "--calib", calib, "--depth", outs[name]])
        assert o.returncode == 0, o.stderr
    np.testing.assert_array_equal(read_pfm(outs["kitti"]), read_pfm(outs["middlebury"]))
    o = run(
        [RELEASE / "phasor", "depth", scene / "truth.pfm", "--focal", FOCAL, "--baseline", BASELINE_M]
        + ["--doffs", DOFFS, "--depth", tmp_path / "plain.pfm"]
    )
    assert o.returncode == 0, o.stderr
    np.testing.assert_array_equal(read_pfm(tmp_path / "plain.pfm"), read_pfm(outs["middlebury"]))


def test_focal_and_baseline_give_the_cloud_of_the_same_camera_as_a_file(scene, tmp_path):
    """--focal/--baseline/--doffs/--principal with --ply: the same points and colours as the same
    camera written as Middlebury's calib.txt, with the principal point off the centre (so a
    swapped or defaulted one shows), and the centre when --principal is left out."""
    clouds = {}
    for name, (cx, cy) in [("off", (100.25, 40.75)), ("centre", ((W - 1) / 2, (H - 1) / 2))]:
        calib = tmp_path / f"{name}.txt"
        calib.write_text(
            f"cam0=[{FOCAL} 0 {cx}; 0 {FOCAL} {cy}; 0 0 1]\ncam1=[{FOCAL} 0 {cx + DOFFS}; 0 {FOCAL} {cy}; 0 0 1]\n"
            f"doffs={DOFFS}\nbaseline={BASELINE_M * 1000}\n"
        )
        flags = ["--focal", FOCAL, "--baseline", BASELINE_M, "--doffs", DOFFS]
        if name == "off":
            flags += ["--principal", f"{cx},{cy}"]
        for how, camera in [("file", ["--calib", calib]), ("flags", flags)]:
            out = tmp_path / f"{name}-{how}.ply"
            o = run([RELEASE / "phasor", "depth", scene / "truth.pfm", "--left", scene / "im0.png", *camera])
            assert o.returncode != 0 and "--depth or --ply" in o.stderr, o.stderr
            o = run(
                [RELEASE / "phasor", "depth", scene / "truth.pfm", "--left", scene / "im0.png", *camera, "--ply", out]
            )
            assert o.returncode == 0, o.stderr
            clouds[name, how] = read_ply(out)
        for k in (0, 1):
            np.testing.assert_array_equal(clouds[name, "flags"][k], clouds[name, "file"][k])
        # and the file's points are where the camera puts them: pixel (x, y) at Z = f b / (d + doffs)
        points, colours = clouds[name, "file"]
        y, x = np.mgrid[0:H, 0:W].astype(np.float64)
        z = FOCAL * BASELINE_M / (plane_disparity() + DOFFS)
        want = np.stack([(x - cx) * z / FOCAL, (y - cy) * z / FOCAL, z], -1).reshape(-1, 3)
        # float32 coordinates of a few metres: 2^-24 relative
        np.testing.assert_allclose(points, want, rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(colours, np.asarray(Image.open(scene / "im0.png")).reshape(-1, 3))
    assert not np.array_equal(clouds["off", "file"][0], clouds["centre", "file"][0])


def test_depth_png_and_range_limits(scene, tmp_path):
    o = run(
        [
            RELEASE / "phasor",
            "depth",
            scene / "truth.pfm",
            "--calib",
            scene / "calib.txt",
            "--depth",
            tmp_path / "z.png",
        ]
        + ["--left", scene / "im0.png", "--ply", tmp_path / "p.ply", "--max-depth", "3.0"]
    )
    assert o.returncode == 0, o.stderr
    z_true = FOCAL * BASELINE_M / (plane_disparity() + DOFFS)
    mm = np.asarray(Image.open(tmp_path / "z.png")).astype(np.int64)
    near = z_true <= 3.0
    assert 0 < near.sum() < H * W
    # the summary counts the pixels kept and their range
    kept = z_true[near]
    assert f"{100 * near.mean():.1f}% of pixels have a depth, {kept.min():.3f} m to {kept.max():.3f} m" in o.stderr, (
        o.stderr
    )
    np.testing.assert_array_equal(mm[near], np.round(z_true[near] * 1000))
    assert np.all(mm[~near] == 0)
    points, _ = read_ply(tmp_path / "p.ply")
    assert len(points) == near.sum() and points[:, 2].max() <= 3.0


BAD_CALIBRATIONS = [
    ("calib.txt", "cam0=[500 0 127.5; 0 500 63.5; 0 0 1]\n", "calib.txt: baseline: missing"),
    ("calib.txt", "cam0=[500 0 127.5; 0 500 63.5]\nbaseline=120\n", "calib.txt: cam0: expected 3 rows"),
    (
        "calib.txt",
        "cam0=[500 0 127.5; 0 500 63.5; 0 0 1]\nbaseline=-120\n",
        "calib.txt: baseline: the baseline must be positive",
    ),
    (
        "calib.txt",
        "cam0=[500 0 127.5; 0 500 63.5; 0 0 1]\nbaseline=120\nwidth=300\nheight=128\n",
        "calib.txt: size: the calibration is for 300x128 images but the pair is 256x128",
    ),
    (
        "calib_cam_to_cam.txt",
        "P_rect_02: 500 0 127.5 0 0 500 63.5 0 0 0 1\n",
        "calib_cam_to_cam.txt: P_rect_02: expected 12 numbers",
    ),
    (
        "e.yml",
        "%YAML:1.0\nP1: !!opencv-matrix\n   rows: 3\n   cols: 4\n   dt: d\n   data: [ 1, 2 ]\n",
        "e.yml: P1: expected a 3x4 matrix",
    ),
    ("e.xml", '<?xml version="1.0"?>\n<opencv_storage>\n<P1 type_id="opencv-matrix">', "e.xml: not valid XML"),
    ("notes.txt", "focal 500, baseline 12 cm\n", "notes.txt: not a calibration this tool reads"),
]


@pytest.mark.parametrize("name,text,message", BAD_CALIBRATIONS, ids=[m.split(": ")[1] for _, _, m in BAD_CALIBRATIONS])
def test_bad_calibrations_name_the_file_and_field(scene, tmp_path, name, text, message):
    calib = tmp_path / name
    calib.write_text(text)
    out = tmp_path / "z.pfm"
    o = run(
        [RELEASE / "phasor", "depth", scene / "truth.pfm", "--calib", calib, "--depth", out]
        + (["--calib-unit", "m"] if name.endswith(("yml", "xml")) else [])
    )
    assert o.returncode == 1, o.stderr
    assert f"{calib}: {message.split(': ', 1)[1]}" in o.stderr, o.stderr
    assert "panicked" not in o.stderr and "Traceback" not in o.stderr
    assert not out.exists()


def test_arguments_are_checked_before_any_work(scene, tmp_path):
    cases = [
        (["--depth", tmp_path / "z.pfm"], "need the camera"),
        (["--calib", scene / "calib.txt"], "no --depth or --ply"),
        (["--calib", scene / "calib.txt", "--ply", tmp_path / "p.txt"], "name ending in .ply"),
        (["--calib", scene / "calib.txt", "--depth", tmp_path / "z.tif"], "--depth writes .pfm or .npy"),
        (["--calib", scene / "calib.txt", "--depth", tmp_path / "z.pfm", "--max-depth", "-1"], "--max-depth must be"),
        (["--calib", scene / "calib.txt", "--ply", tmp_path / "p.ply"], "--ply needs --left"),
        (["--calib", scene / "calib.txt", "--depth", scene / "truth.pfm"], "truth.pfm"),
        (["--calib", scene / "calib.txt", "--depth", scene / "calib.txt"], "calib.txt"),
        (["--calib", scene / "calib.txt", "--calib-size", "12", "--depth", tmp_path / "z.pfm"], "is not WxH"),
    ]
    before = sorted(p.name for p in scene.iterdir())
    truth = (scene / "truth.pfm").read_bytes()
    for args, message in cases:
        o = run([RELEASE / "phasor", "depth", scene / "truth.pfm", *args])
        assert o.returncode != 0 and message in o.stderr, (args, o.stderr)
        assert "panicked" not in o.stderr
    assert sorted(p.name for p in scene.iterdir()) == before
    assert (scene / "truth.pfm").read_bytes() == truth
    assert not any(tmp_path.iterdir())


def test_a_map_smaller_than_the_model_takes_still_gets_its_cloud(tmp_path):
    """No model runs in `phasor depth`: a 32x32 map and its left image (a crop, a thumbnail)
    give their 1024 points, with the image's colours, where the model's 64-px minimum does not
    apply; a left image of another size is refused by both sizes."""
    d = tmp_path / "small.pfm"
    write_pfm(d, np.full((32, 32), 10.0, np.float32))
    rgb = np.random.default_rng(0).integers(0, 256, (32, 32, 3), dtype=np.uint8)
    Image.fromarray(rgb).save(tmp_path / "small.png")
    ply = tmp_path / "small.ply"
    camera = ["--focal", "100", "--baseline", "0.1"]
    o = run([RELEASE / "phasor", "depth", d, "--left", tmp_path / "small.png", *camera, "--ply", ply])
    assert o.returncode == 0, o.stderr
    xyz, colours = read_ply(ply)
    assert len(xyz) == 32 * 32
    # Z = f B / d = 100 * 0.1 / 10 everywhere, and the points run row by row as the pixels do
    assert np.allclose(xyz[:, 2], 1.0, rtol=1e-6)
    assert (colours == rgb.reshape(-1, 3)).all()
    Image.fromarray(np.zeros((64, 64, 3), np.uint8)).save(tmp_path / "other.png")
    o = run([RELEASE / "phasor", "depth", d, "--left", tmp_path / "other.png", *camera, "--ply", tmp_path / "o.ply"])
    assert o.returncode == 1 and "other.png is 64x64 but the disparity" in o.stderr and "32x32" in o.stderr, o.stderr
    assert "model" not in o.stderr, o.stderr


def test_infer_refuses_a_calibration_that_cannot_fit_the_pair_before_the_model_loads(scene, tmp_path):
    """The scene's calib.txt is for 256x128; a 256x160 pair (another aspect, a crop) is refused by
    its header, before the model is read: the model named here does not exist, and the error is
    the calibration's, not the model's. A uniform half size passes that check and reaches the
    model."""
    Image.new("RGB", (256, 160)).save(tmp_path / "l.png")
    Image.new("RGB", (256, 160)).save(tmp_path / "r.png")
    missing = tmp_path / "no-such-model.onnx"
    args = ["--calib", scene / "calib.txt", "--depth", tmp_path / "z.pfm", "--model", missing]
    o = run([RELEASE / "phasor", "infer", tmp_path / "l.png", tmp_path / "r.png", "-o", tmp_path / "d.pfm", *args])
    assert o.returncode == 1, o.stderr
    assert "l.png: " in o.stderr and "not a uniform resize" in o.stderr and "no-such-model" not in o.stderr, o.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l.png", "r.png"]
    Image.new("RGB", (128, 64)).save(tmp_path / "l.png")
    Image.new("RGB", (128, 64)).save(tmp_path / "r.png")
    o = run([RELEASE / "phasor", "infer", tmp_path / "l.png", tmp_path / "r.png", "-o", tmp_path / "d.pfm", *args])
    assert o.returncode != 0 and "no-such-model" in o.stderr, o.stderr


@pytest.mark.parametrize("kind", ["pfm", "npy"])
def test_an_empty_disparity_is_refused_without_a_panic(scene, tmp_path, kind):
    """A zero-width PFM (`Pf 0 64`) or an npy of shape (64, 0), with --max-jump (whose neighbour
    scan divides by the width), is a clean refusal that writes nothing."""
    d = tmp_path / f"empty.{kind}"
    if kind == "pfm":
        d.write_bytes(b"Pf\n0 64\n-1\n")
    else:
        np.save(d, np.zeros((64, 0), np.float32))
    depth = tmp_path / "z.pfm"
    o = run([RELEASE / "phasor", "depth", d, "--calib", scene / "calib.txt", "--depth", depth, "--max-jump", "1"])
    assert o.returncode == 1, o.stderr
    assert "panicked" not in o.stderr and str(d) in o.stderr, o.stderr
    assert "empty" in o.stderr, o.stderr
    assert not depth.exists()


@pytest.mark.parametrize(
    "focal,baseline,what",
    [
        ("1e41", "1", "the depth at pixel"),
        ("1e300", "1e300", "the depth at pixel"),
        ("1e-300", "1", "the depth at pixel (0, 0) is 7.1"),
    ],
)
def test_depth_outside_float32_is_refused_not_written(scene, tmp_path, focal, baseline, what):
    """A camera whose depths overflow float32 would write inf into the files (the depth files'
    "unknown", and a PLY coordinate), and one whose depths underflow would write 0 m: a refusal
    that names the camera instead."""
    depth, ply = tmp_path / "z.pfm", tmp_path / "c.ply"
    args = [RELEASE / "phasor", "depth", scene / "truth.pfm", "--left", scene / "im0.png"]
    o = run([*args, "--focal", focal, "--baseline", baseline, "--depth", depth, "--ply", ply])
    assert o.returncode == 1 and what in o.stderr and "outside float32's range" in o.stderr, o.stderr
    assert not depth.exists() and not ply.exists()
