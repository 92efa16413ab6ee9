"""The photo scenes (phasornet/training/render.py, photo_scenes.py, camera.py, photos.py): the
warp is exact where it is defined, occlusions and holes follow the z-order, the generators keep
their stated ranges, the camera effects are what they say, the photo list keeps every stereo
pair with ground truth out, and the trainer trains on them and resumes exactly."""

import json
import subprocess

import numpy as np
import pytest
import torch
from phasornet.training import camera, photo_scenes, photos
from phasornet.training.render import NEWTON_STEPS, Layer, render
from PIL import Image
from safetensors.torch import load_file
from test_train import TINY, TRAIN

H, W, CW = 24, 64, 100


def smooth_texture(rng, h=H, w=CW):
    """A texture with distinct values along each row (so a wrong sample position shows)."""
    xs = np.arange(w)[None, :, None]
    ys = np.arange(h)[:, None, None]
    phase = rng.uniform(0, 6, 3)
    return (127 + 60 * np.sin(0.37 * xs + phase) + 40 * np.cos(0.11 * xs * (1 + ys / h) + phase) + 0 * ys).astype(
        np.float32
    )


def interpolate_row(img, y, x):
    x0 = int(np.floor(x))
    t = x - x0
    return (1 - t) * img[y, x0] + t * img[y, min(x0 + 1, img.shape[1] - 1)]


def test_the_right_view_is_the_left_view_warped_where_both_see_a_surface():
    rng = np.random.default_rng(0)
    tex_back, tex_front = smooth_texture(rng), smooth_texture(rng)
    back = Layer(np.ones((H, CW), bool), tex_back, 6.0, 0.05, 0.1)
    ys, xs = np.mgrid[0:H, 0:CW]
    disc = (xs - 35) ** 2 / 15**2 + (ys - 12) ** 2 / 9**2 <= 1
    front = Layer(disc, tex_front, 20.0, -0.1, 0.05, q=0.004, x0=35, y0=12)  # curved: Newton's path
    v = render([back, front], W)
    checked = 0
    for y in range(H):
        for xr in range(W):
            i = v.right_layer[y, xr]
            if i < 0:
                continue
            layer = (back, front)[i]
            xs_ = float(v.right_source_x[y, xr])
            # the source point solves x - d(x, y) = x': Newton reaches float64 precision, and the
            # position is stored as float32, which rounds x < 128 by at most 128 * 2^-24 = 7.6e-6
            assert abs(xs_ - layer.disparity(np.array(xs_), np.array(float(y))) - xr) < 1e-5
            x0 = int(np.floor(xs_))
            if x0 + 1 < W and v.left_layer[y, x0] == i and v.left_layer[y, x0 + 1] == i:
                # the left view shows this surface on both sides of the point: the right pixel is
                # the left view interpolated there (float32 texture: 1e-3 of the 0..255 scale)
                assert abs(v.right[y, xr] - interpolate_row(v.left, y, xs_)).max() < 1e-3, (y, xr)
                checked += 1
    assert checked > 0.6 * H * W, checked
    # the truth is the visible layer's analytic disparity at every left pixel
    for y, x in [(12, 35), (2, 2), (20, 60)]:
        layer = (back, front)[v.left_layer[y, x]]
        assert v.disparity[y, x] == pytest.approx(
            float(layer.disparity(np.array(float(x)), np.array(float(y)))), abs=1e-4
        )
    assert NEWTON_STEPS >= 3


def test_the_nearer_surface_hides_the_farther_in_both_views():
    rng = np.random.default_rng(1)
    wall = Layer(np.ones((H, CW), bool), smooth_texture(rng), 3.0)
    square = np.zeros((H, CW), bool)
    square[5:15, 30:40] = True
    near = Layer(square, smooth_texture(rng), 12.0)
    far_square = Layer(square.copy(), smooth_texture(rng), 8.0)  # same footprint, farther: never seen
    for order in ([wall, near, far_square], [wall, far_square, near]):
        v = render(order, W)
        near_index = order.index(near)
        left_expected = np.zeros((H, W), bool)
        left_expected[5:15, 30:40] = True
        assert np.array_equal(v.left_layer == near_index, left_expected)
        right_expected = np.zeros((H, W), bool)
        right_expected[5:15, 18:28] = True  # shifted by the near disparity, 12 px
        assert np.array_equal(v.right_layer == near_index, right_expected)
        # the farther square, hidden in the left view, moves only 8 px: its last 4 columns come
        # out from behind the near one in the right view
        assert not (v.left_layer == order.index(far_square)).any()
        far_expected = np.zeros((H, W), bool)
        far_expected[5:15, 28:32] = True
        assert np.array_equal(v.right_layer == order.index(far_square), far_expected)
        assert not v.hole.any()


def test_disocclusions_are_exactly_the_holes():
    # left half at 10 px, right half at 2 px: right-view columns 22..29 see neither
    rng = np.random.default_rng(2)
    tex = smooth_texture(rng)
    left_half = np.zeros((H, CW), bool)
    left_half[:, :32] = True
    v = render([Layer(left_half, tex, 10.0), Layer(~left_half, tex, 2.0)], W)
    expected = np.zeros((H, W), bool)
    expected[:, 22:30] = True
    assert np.array_equal(v.hole, expected)


def fake_photos(root, count=6, size=(96, 160), seed=0):
    """A photo folder in fetch's layout, from random blocky images, for tests without packages."""
    rng = np.random.default_rng(seed)
    entries = []
    for split in photos.SPLITS:
        (root / split).mkdir(parents=True, exist_ok=True)
    for i in range(count):
        split = "heldout" if i == 0 else "train"
        small = rng.uniform(0, 255, (size[0] // 8, size[1] // 8, 3))
        img = np.asarray(Image.fromarray(small.astype(np.uint8)).resize(size[::-1], Image.Resampling.BILINEAR))
        name = f"fake-{i}"
        Image.fromarray(img).save(root / split / f"{name}.png")
        labels, _ = photos.segment(img.astype(np.float32))
        Image.fromarray(labels.astype(np.uint16)).save(root / split / f"{name}.segments.png")
        entries.append({"name": name, "split": split, "size": list(size)})
    (root / "manifest.json").write_text(json.dumps({"photos": entries}))
    return root


@pytest.fixture(scope="module")
def pool(tmp_path_factory):
    return photos.load(fake_photos(tmp_path_factory.mktemp("photos")), "train")


@pytest.mark.parametrize("kind", photo_scenes.KINDS)
def test_scenes_keep_their_ranges_and_fill_every_hole(pool, kind):
    rng = np.random.default_rng(3)
    tops = []
    for _ in range(30):
        v = photo_scenes.scene(rng, pool, 64, 128, 90.0, kind)
        assert v.left.shape == v.right.shape == (64, 128, 3)
        assert v.disparity.min() >= 0 and v.disparity.max() <= 90.0 + 1e-3
        assert np.isfinite(v.right).all() and 0 <= v.right.min() and v.right.max() <= 255
        if kind == "layered":
            assert not v.hole.any()  # a wall stands behind everything
        elif v.hole.any():
            # filled from another photo, matched in colour to the pixels around the holes
            assert v.right[v.hole].std() > 0
        tops.append(v.disparity.max())
    tops = np.array(tops)
    # each scene's top is log-uniform in [4, 90]: some scenes near the top, some far below it
    assert (tops > 45).sum() >= 3 and (tops < 15).sum() >= 3, tops


def test_warp_depth_edges_fall_on_segment_edges(pool):
    rng = np.random.default_rng(4)
    for _ in range(5):
        photo = pool[0]
        h, w = 64, 128
        v = photo_scenes.warp(np.random.default_rng(rng.integers(1 << 30)), [photo], h, w, 60.0)
        # within one left-view layer (one segment) the disparity is a plane: its second
        # differences along a row vanish wherever three neighbours share the layer
        same = (v.left_layer[:, :-2] == v.left_layer[:, 1:-1]) & (v.left_layer[:, 1:-1] == v.left_layer[:, 2:])
        second = v.disparity[:, :-2] - 2 * v.disparity[:, 1:-1] + v.disparity[:, 2:]
        assert np.abs(second[same]).max() < 1e-3
        # and the left view is the photo crop itself: no pixel was drawn
        assert v.left.min() >= 0


def test_a_vertical_offset_and_a_rotation_are_what_they_say():
    rng = np.random.default_rng(5)
    img = rng.uniform(0, 1, (40, 60, 3)).astype(np.float32)
    shifted = camera.shift_and_rotate(img, 1.0, 0.0)
    assert np.allclose(shifted[1:], img[:-1], atol=1e-6)  # content moves down by one row
    half = camera.shift_and_rotate(img, 0.5, 0.0)
    assert np.allclose(half[1:], (img[1:] + img[:-1]) / 2, atol=1e-6)
    # a rotation about the centre moves a corner pixel by r * angle and the centre not at all
    ys, xs = np.mgrid[0:41, 0:61].astype(np.float32)
    ramp = np.stack([xs, ys, xs + ys], -1)
    rot = camera.shift_and_rotate(ramp, 0.0, 0.1)
    assert np.allclose(rot[20, 30], ramp[20, 30], atol=1e-4)
    t = np.radians(0.1)
    want_x = 30 + (0 - 30) * np.cos(t) - (0 - 20) * np.sin(t)
    assert rot[0, 0, 0] == pytest.approx(want_x, abs=1e-4)
    assert camera.MAX_OFFSET_PX == 1.0 and camera.MAX_ROTATION_DEG == 0.1


def test_camera_effects_change_the_view_within_range():
    rng = np.random.default_rng(6)
    img = np.asarray(
        Image.fromarray(np.random.default_rng(0).uniform(0, 255, (8, 12, 3)).astype(np.uint8)).resize((96, 64)),
        np.float32,
    )
    changed = 0
    for _ in range(20):
        out = camera.effects(rng, img)
        assert out.shape == img.shape and out.min() >= 0 and out.max() <= 255
        changed += np.abs(out - img).mean() > 0.5
    assert changed >= 15


def test_the_photo_list_keeps_test_pairs_out_and_splits_by_group():
    listed = photos.photo_list()
    names = " ".join(e["file"].lower() for e in listed)
    for test_pair in ("aloe", "motorcycle", "rubberwhale", "left0", "right0", "tsukuba"):
        assert test_pair not in names, test_pair
    groups = {}
    for e in listed:
        groups.setdefault(e["group"], set()).add(e["split"])
        assert len(e["sha256"]) == 64 and e["split"] in photos.SPLITS
    assert all(len(s) == 1 for s in groups.values()), groups
    heldout = sum(e["split"] == "heldout" for e in listed)
    assert 0.15 <= heldout / len(listed) <= 0.3, heldout
    assert len({e["name"] for e in listed}) == len(listed)


def test_a_missing_photo_folder_is_named(tmp_path):
    with pytest.raises(photos.PhotoError, match=str(tmp_path)):
        photos.load(tmp_path, "train")
    with pytest.raises(photos.PhotoError, match="split 'test'"):
        photos.load(tmp_path, "test")


def photo_train(out, config, photo_root, *extra):
    args = [
        str(TRAIN),
        str(out),
        "--config",
        str(config),
        "--crop",
        "64x96",
        "--batch",
        "2",
        "--data",
        f"photo-layered:{photo_root},photo-warp:{photo_root},indoor:{photo_root},indoor-near:{photo_root}",
        "--photo-max-disp",
        "24",
        "--data-max-disp",
        "16",
        "--camera-effects",
        "1",
        "--threads",
        "1",
        "--no-progress",
        "--checkpoint-every",
        "1",
        *extra,
    ]
    return subprocess.run(args, capture_output=True, text=True)


def test_training_on_photo_scenes_resumes_exactly(tmp_path):
    config = tmp_path / "tiny.json"
    config.write_text(json.dumps(TINY))
    root = fake_photos(tmp_path / "photos")
    whole, split = tmp_path / "whole", tmp_path / "split"
    fast = ("--channels-last",)  # a memory layout: the same steps, resumed as exactly
    r = photo_train(whole, config, root, "--steps", "3", *fast)
    assert r.returncode == 0, r.stderr
    assert photo_train(split, config, root, "--steps", "3", "--until", "1", *fast).returncode == 0
    r = photo_train(split, config, root, "--steps", "3", *fast)
    assert r.returncode == 0 and "resuming" in r.stderr, r.stderr
    a, b = load_file(whole / "weights.safetensors"), load_file(split / "weights.safetensors")
    for k in a:
        assert torch.equal(a[k], b[k]), k  # the scene generator's state is in the checkpoint
    label = json.loads((whole / "weights.json").read_text())
    assert label["photo_max_disp"] == 24 and label["camera_effects"] == 1 and label["channels_last"]


@pytest.mark.parametrize(
    "args,message",
    [
        (["--photo-max-disp", "100"], "below both the crop width 96 and the model's max_disp 32"),
        (["--camera-effects", "1.5"], "argument --camera-effects: 1.5: must be at least 0 and at most 1"),
    ],
)
def test_bad_photo_arguments_are_clear_errors(tmp_path, args, message):
    config = tmp_path / "tiny.json"
    config.write_text(json.dumps(TINY))
    r = photo_train(tmp_path / "out", config, tmp_path, "--steps", "1", *args)
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_a_photo_folder_without_a_manifest_is_a_clear_error(tmp_path):
    config = tmp_path / "tiny.json"
    config.write_text(json.dumps(TINY))
    r = photo_train(tmp_path / "out", config, tmp_path / "nowhere", "--steps", "1", "--photo-max-disp", "20")
    assert r.returncode == 2 and "no manifest.json" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_the_writer_makes_a_middlebury_folder_or_nothing(tmp_path):
    import sys

    from conftest import RELEASE

    root = fake_photos(tmp_path / "photos")
    cmd = [sys.executable, "-m", "phasornet.training.photo_scenes", "write"]
    out = tmp_path / "val"
    r = subprocess.run(
        [
            *cmd,
            str(out),
            "--photos",
            str(root),
            "--split",
            "train",
            "--count",
            "2",
            "--size",
            "64x128",
            "--max-disp",
            "40",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "scenes.json").read_text())["count"] == 2
    r = subprocess.run(
        [str(RELEASE / "phasor"), "eval", "--pred-dir", str(tmp_path), "--dataset", "middlebury", "--root", str(out)],
        capture_output=True,
        text=True,
    )
    assert "scene_000" in r.stderr + r.stdout  # the layout is read: the predictions are what is missing
    # a folder without photos: a one-line error naming it, and no output folder at all
    bad = tmp_path / "bad"
    r = subprocess.run([*cmd, str(bad), "--photos", str(tmp_path / "none")], capture_output=True, text=True)
    assert r.returncode == 1 and "no manifest.json" in r.stderr and "Traceback" not in r.stderr
    assert not bad.exists()
    r = subprocess.run([*cmd, str(bad), "--photos", str(root), "--count", "0"], capture_output=True, text=True)
    assert r.returncode == 2 and "--count 0" in r.stderr
    r = subprocess.run([*cmd, str(bad), "--photos", str(root), "--size", "64x4097"], capture_output=True, text=True)
    assert r.returncode == 2 and "--size 64x4097: W is 4097, outside 16 to 4096" in r.stderr, r.stderr
    assert not bad.exists()


def test_the_writer_names_each_view_and_its_truth(tmp_path):
    # im0 is the left view and disp0GT its disparity: im1 sampled at x - d gives im0 back on most
    # pixels (the rest are occluded). A swapped pair, a right-view truth or a truth written with
    # another scene's draws misses that by tens of grey levels.
    from conftest import read_pfm

    out = tmp_path / "val"
    photo_scenes.write(out, fake_photos(tmp_path / "photos"), "train", 2, 64, 128, 30.0, seed=3, effects=False)
    for scene in ("scene_000", "scene_001"):
        im0 = np.asarray(Image.open(out / scene / "im0.png"), np.float64).mean(2)
        im1 = np.asarray(Image.open(out / scene / "im1.png"), np.float64).mean(2)
        d = read_pfm(out / scene / "disp0GT.pfm").astype(np.float64)
        assert d.shape == im0.shape == (64, 128) and d.min() >= 0
        xs = np.arange(128)[None, :] - d
        inside = xs >= 0
        x0 = np.clip(np.floor(xs).astype(int), 0, 126)
        t = np.clip(xs - x0, 0, 1)
        rows = np.arange(64)[:, None].repeat(128, 1)
        back = (1 - t) * im1[rows, x0] + t * im1[rows, x0 + 1]
        close = np.abs(back - im0)[inside] < 3  # the PNGs round each view to whole levels
        assert close.mean() > 0.8, f"{scene}: {close.mean():.2f} of the pixels warp back"
        assert np.abs(im0 - im1)[d > 2].mean() > 3  # the views differ where d moves the texture


def test_two_slanted_layers_that_cross_show_the_nearer_at_each_pixel():
    # two full-canvas planes slanted against each other: they cross along x = 48.5 - 0.2 y (never
    # on a pixel), so each view switches layer there, and the right view at a different x
    rng = np.random.default_rng(7)
    a = Layer(np.ones((H, CW), bool), smooth_texture(rng), 5.3, 0.1, 0.02)
    b = Layer(np.ones((H, CW), bool), smooth_texture(rng), 15.0, -0.1, -0.02)
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float64)
    for order in ([a, b], [b, a]):
        v = render(order, W)
        # left: the larger disparity of the two at the pixel itself
        da, db = a.disparity(xs, ys), b.disparity(xs, ys)
        want_b = db > da
        assert 0.3 < want_b.mean() < 0.9
        assert np.array_equal(v.left_layer == order.index(b), want_b)
        np.testing.assert_allclose(v.disparity, np.maximum(da, db), atol=1e-5)
        want_left = np.where(want_b[..., None], b.texture[:, :W], a.texture[:, :W])
        np.testing.assert_array_equal(v.left, want_left)
        # right: each layer's source point solves x - d(x, y) = x' in closed form; the nearer
        # surface there is the one seen, sampled between the source's two neighbours
        src_a, src_b = ((xs + p.a + p.c * ys) / (1 - p.b) for p in (a, b))
        right_b = b.disparity(src_b, ys) > a.disparity(src_a, ys)
        assert np.array_equal(v.right_layer == order.index(b), right_b)
        assert not np.array_equal(right_b, want_b)  # the switch moves between the views
        source = np.where(right_b, src_b, src_a)
        # float32 storage of x < 128: at most 7.6e-6 off (see the warp test above)
        np.testing.assert_allclose(v.right_source_x, source, atol=1e-5)
        for y, x in [(0, 0), (5, 30), (12, 40), (23, 63), (17, 51)]:
            layer = b if right_b[y, x] else a
            want = interpolate_row(layer.texture, y, source[y, x])
            assert np.abs(v.right[y, x] - want).max() < 1e-3, (y, x)
        assert not v.hole.any()


def block_photo(bh=16, bw=16, rows=6, cols=8, seed=0):
    """A photo of flat blocks, each its own segment and its own colour, for tests of where
    segments and colours fall after a crop."""
    rng = np.random.default_rng(seed)
    code = rng.choice(1 << 24, rows * cols, replace=False)  # distinct colours
    colours = np.stack([code >> 16, (code >> 8) & 255, code & 255], 1)
    labels = np.arange(rows * cols).reshape(rows, cols).repeat(bh, 0).repeat(bw, 1).astype(np.int32)
    return photos.Photo("blocks", colours[labels].astype(np.float32), labels, rows * cols), colours


def interior(labels, r):
    """Pixels whose (2r+1)^2 neighbourhood holds one label."""
    h, w = labels.shape
    same = np.zeros((h, w), bool)
    core = labels[r : h - r, r : w - r]
    ok = np.ones_like(core, bool)
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            ok &= labels[r + dy : h - r + dy, r + dx : w - r + dx] == core
    same[r : h - r, r : w - r] = ok
    return same


def test_a_scaled_mirrored_crop_keeps_its_segments_on_its_colours():
    # scaled by non-integer factors, cropped and maybe mirrored: the segment of each pixel must
    # name the block whose colour the pixel has (PIL's downscaling filter reaches 1/s px, so only
    # pixels 2 px inside a block are exact)
    photo, colours = block_photo()
    mirrored = []
    for seed in range(16):
        tex, seg = photo_scenes.photo_crop(np.random.default_rng(seed), photo, 30, 50, scale=(0.7, 1.3))
        assert tex.shape == (30, 50, 3) and seg.shape == (30, 50)
        inner = interior(seg, 2)
        assert inner.mean() > 0.2, seed
        np.testing.assert_array_equal(tex[inner], colours[seg[inner]].astype(np.float32), err_msg=str(seed))
        # blocks are numbered left to right: a mirrored crop numbers them right to left
        steps = np.sign(np.diff(seg, axis=1))
        mirrored.append(bool((steps < 0).any()))
        assert not ((steps < 0).any() and (steps > 0).any()), seed
        # rows go down in both
        assert (np.diff(seg, axis=0) >= 0).all(), seed
    # a fair coin over 16 seeded crops: both kinds occur (outside 3..13 has odds of 0.4%)
    assert 3 <= sum(mirrored) <= 13, mirrored


def test_warp_layers_follow_the_photo_s_edges():
    # on a photo of flat blocks, every change of layer in the left view lies on a change of
    # colour: a segment map shifted, flipped or scaled apart from its texture puts layer edges
    # inside flat blocks
    photo, _ = block_photo(seed=1)
    for seed in range(6):
        v = photo_scenes.warp(np.random.default_rng(seed), [photo], 40, 64, 30.0)
        for axis in (0, 1):
            layer = np.moveaxis(v.left_layer, axis, 1)
            colour = np.moveaxis(v.left, axis, 1)
            edge = layer[:, 1:-2] != layer[:, 2:-1]  # between pixels k+1 and k+2
            # the resize blends the two blocks over at most a pixel each side of the edge
            moved = np.abs(colour[:, :-3] - colour[:, 3:]).max(-1) > 0
            assert edge.any(), (seed, axis)
            assert moved[edge].all(), (seed, axis, int((~moved[edge]).sum()))
