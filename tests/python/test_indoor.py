"""The indoor scenes (phasornet/training/indoor.py) and a stereo camera's effects on both views
(camera.pair): each right pixel shows the surface its left point lies on, rooms keep a short
baseline's disparities, walls meet at creases without a step, most of a room is low texture
(measured), highlights move by less than their surface, and the camera does what it says."""

import numpy as np
import pytest
from phasornet.training import camera, indoor
from phasornet.training.photo_scenes import MAX_SLOPE
from phasornet.training.render import render
from test_photo_scenes import fake_photos

H, W = 96, 192


@pytest.fixture(scope="module")
def pool(tmp_path_factory):
    from phasornet.training import photos

    return photos.load(fake_photos(tmp_path_factory.mktemp("photos")), "train")


def rooms(pool, count=12, seed=0, scale=0.8):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        layers, walls = indoor.layout(rng, pool, H, W, 160.0, scale)
        yield layers, walls, render(layers, W)


def test_each_right_pixel_shows_the_nearest_surface_at_its_left_point(pool):
    # the right view at x' is the texture of the layer it names, sampled at the left point x with
    # x - d(x) = x', and no nearer layer covers that point: exact warps and z-order occlusions
    for layers, _, v in rooms(pool, count=6):
        ys, xs = np.nonzero(~v.hole)
        for y, xr in list(zip(ys, xs, strict=True))[:: max(1, len(ys) // 400)]:
            i = v.right_layer[y, xr]
            x = v.right_source_x[y, xr]
            layer = layers[i]
            assert abs(x - layer.disparity(np.float64(x), np.float64(y)) - xr) < 1e-3
            d = layer.disparity(np.float64(x), np.float64(y))
            for other in layers:
                # every other layer whose surface reaches x' there lies behind (or it would show)
                xo = other.left_point(np.array([float(xr)]), np.array([float(y)]))[0]
                cw = other.mask.shape[1]
                if other is not layer and 0 <= xo <= cw - 1 and other.mask[y, int(np.rint(xo))]:
                    assert other.disparity(np.float64(xo), np.float64(y)) <= d + 1e-6
            x0 = int(np.floor(x))
            t = x - x0
            want = (1 - t) * layer.texture[y, x0] + t * layer.texture[y, min(x0 + 1, layer.texture.shape[1] - 1)]
            np.testing.assert_allclose(v.right[y, xr], want, atol=1e-3)


def test_rooms_keep_a_short_baseline_s_disparities(pool):
    for scale in (0.5, 1.0):
        for layers, _, v in rooms(pool, seed=1, scale=scale):
            d = v.disparity
            top = min(160.0, indoor.HAND[1] * scale, 0.75 * W)
            assert d.min() >= 0 and d.max() <= top + 1e-3
            # the back wall is the room's farthest plane, at 5-10 px times the scale
            back = layers[0]
            assert indoor.FAR_WALL[0] * scale - 1e-6 <= back.a + back.b * W / 2 + back.c * H / 2
            assert back.a <= indoor.FAR_WALL[1] * scale + 2.0
            assert all(abs(layer.b) <= MAX_SLOPE for layer in layers)


def test_walls_meet_at_creases_without_a_step(pool):
    # along a row, between two neighbouring pixels that show the room's own planes, the
    # disparity moves by at most the steepest slope: the planes meet where they are equal
    checked = 0
    for _, walls, v in rooms(pool, count=20, seed=2):
        room = v.left_layer < walls
        both = room[:, 1:] & room[:, :-1]
        crease = both & (v.left_layer[:, 1:] != v.left_layer[:, :-1])
        step = np.abs(np.diff(v.disparity, axis=1))
        assert (step[both] <= MAX_SLOPE + 0.05).all(), step[both].max()
        checked += int(crease.sum())
    assert checked > 0, "no crease in 20 rooms"


def test_most_of_a_room_is_low_texture(pool):
    # the figure #45 trains and selects by: the share of pixels whose 5x5 window varies by under
    # 2 grey levels, measured on the left view before any camera effect
    shares = [indoor.low_texture(v.left).mean() for _, _, v in rooms(pool, count=12, seed=3)]
    assert np.mean(shares) > 0.4, shares
    # the measure itself: a flat view is all low texture, a noisy one none of it
    flat = np.full((20, 30, 3), 100.0)
    assert indoor.low_texture(flat).all()
    noisy = flat + np.random.default_rng(0).normal(0, 20, flat.shape)
    assert not indoor.low_texture(noisy).any()


def test_a_highlight_moves_by_less_than_its_surface(pool):
    rng = np.random.default_rng(4)
    seen = placed = 0
    while seen < 8:
        layers, _ = indoor.layout(rng, pool, H, W, 160.0, 1.0)
        plain = render(layers, W)
        lit = render(layers, W)
        y, x, i, k = indoor.highlight(rng, lit)
        d = plain.disparity[y, x]
        if d < 4:
            continue
        seen += 1
        gain_l = (lit.left - plain.left).sum(2)
        gain_r = (lit.right - plain.right).sum(2)
        assert gain_l[y, x] > 0 and gain_l.argmax() == y * W + x
        assert ((gain_l > 0) <= (plain.left_layer == i)).all()  # on its surface only
        # the right view's blob peaks at x - k d, not at x - d where the surface went
        row = gain_r[y]
        at = int(np.rint(x - k * d))
        if 0 <= at < W and plain.right_layer[y, at] == i:
            assert abs(int(row.argmax()) - (x - k * d)) <= 0.5 + 1e-6, (row.argmax(), x - k * d, x - d)
            placed += 1
    assert placed >= 3, f"only {placed} highlights had their right-view place on their surface"


def test_a_grey_camera_gives_one_value_a_pixel_and_both_views_one_exposure(pool):
    # over several draws (a JPEG at low quality drops small colour differences by itself)
    rng = np.random.default_rng(5)
    _, _, v = next(rooms(pool, count=1, seed=5))
    ratios = []
    for grey in [1.0] * 6 + [0.0] * 6:
        left, right = camera.pair(rng, v.left, v.right, grey_prob=grey)
        for view in (left, right):
            assert view.shape == (H, W, 3) and view.min() >= 0 and view.max() <= 255
            spread = (view.max(2) - view.min(2)).max()
            assert (spread == 0) if grey else (spread > 1), (grey, spread)
        ratios.append(left.mean() / max(right.mean(), 1e-6))
    # one exposure for both views: their means agree to the per-view gain (5%) and vignetting
    assert all(0.75 < r < 1.33 for r in ratios), ratios


def test_a_dim_room_is_noisy_not_dark():
    # auto-exposure: a flat radiance comes out at 70-150 grey levels, dim or bright; the gain of a
    # room at 0.1 of the light amplifies read noise 10x and shot noise about 3x
    flat = np.full((64, 64, 3), 40.0, np.float32)
    noise = {}
    for light in (0.1, 1.0):
        stds = []
        for seed in range(12):
            left, _ = camera.pair(np.random.default_rng(seed), flat, flat, grey_prob=1.0, light=light)
            centre = left[24:40, 24:40, 0]  # away from the vignetting's slope
            assert 60 < centre.mean() < 160, (light, centre.mean())
            stds.append(centre.std())
        noise[light] = np.mean(stds)
    assert noise[0.1] > 3 * noise[1.0], noise


def test_vignetting_darkens_the_corners_by_its_strength():
    v = camera.vignetting(41, 81, 0.3)
    assert v[20, 40, 0] == pytest.approx(1.0) and v[0, 0, 0] == pytest.approx(0.7)
    # halfway along the half-diagonal: r^2 = 1/4
    assert v[10, 20, 0] == pytest.approx(1 - 0.3 * 0.25, abs=1e-6)


def test_the_held_out_writer_makes_an_all_pixels_set_and_its_low_texture_twin(tmp_path):
    import json
    import subprocess
    import sys

    from conftest import read_pfm
    from PIL import Image

    out = tmp_path / "indoor"
    cmd = [sys.executable, "-m", "phasornet.training.indoor", "write", str(out), "--photos"]
    r = subprocess.run([*cmd, str(fake_photos(tmp_path / "photos")), "--count", "2", "--size", "64x128"],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0, r.stderr
    low = out.with_name("indoor.lowtex")
    assert json.loads((out / "scenes.json").read_text())["set"] == "all"
    assert json.loads((low / "scenes.json").read_text())["set"] == "lowtex"
    for scene in ("scene_000", "scene_001"):
        seen = np.asarray(Image.open(out / scene / "mask0nocc.png")) == 255
        flat = np.asarray(Image.open(low / scene / "mask0nocc.png")) == 255
        assert (flat <= seen).all() and 0.05 < flat.mean() < seen.mean() <= 1.0
        np.testing.assert_array_equal(read_pfm(out / scene / "disp0GT.pfm"), read_pfm(low / scene / "disp0GT.pfm"))
        for view in ("im0.png", "im1.png"):
            assert (out / scene / view).read_bytes() == (low / scene / view).read_bytes()
    r = subprocess.run([*cmd, str(tmp_path / "none")], capture_output=True, text=True)
    assert r.returncode == 1 and "no manifest.json" in r.stderr and "Traceback" not in r.stderr


def test_a_pixel_is_non_occluded_where_the_right_view_shows_its_surface(pool):
    hidden_inside = 0
    for _, _, v in rooms(pool, count=8, seed=6):
        seen = indoor.non_occluded(v)
        xr = np.arange(W)[None, :] - v.disparity
        assert not seen[xr < -0.5].any()  # matches left of the right view are never seen
        ys, xs = np.nonzero(seen)
        cols = np.rint(xr[ys, xs]).astype(int)
        assert (v.right_layer[ys, cols] == v.left_layer[ys, xs]).all()
        hidden_inside += int((~seen & (xr >= 0.5)).sum())  # behind a nearer surface
    assert hidden_inside > 0
