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


def rooms(pool, count=12, seed=0, scale=0.8, near=False):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        layers, walls = indoor.layout(rng, pool, H, W, 160.0, scale, near)
        yield layers, walls, render(layers, W)


@pytest.mark.parametrize("near", [False, True])
def test_each_right_pixel_shows_the_nearest_surface_at_its_left_point(pool, near):
    # the right view at x' is the texture of the layer it names, sampled at the left point x with
    # x - d(x) = x', and no nearer layer covers that point: exact warps and z-order occlusions
    for layers, _, v in rooms(pool, count=6, near=near):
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
            a, b = layer.texture[y, x0], layer.texture[y, min(x0 + 1, layer.texture.shape[1] - 1)]
            want = (1 - t) * a + t * b
            # the source x is kept in float32, off by up to x 2^-24, which moves the blend by
            # that times the step between the two texels (a door's frame: 70 levels); 1e-3 is
            # the float32 views' own rounding with room to spare
            tol = 1e-3 + np.abs(b - a) * x * 2.0**-24
            assert (np.abs(v.right[y, xr] - want) <= tol).all(), (v.right[y, xr], want, tol)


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


def test_near_rooms_fill_the_range_of_a_camera_a_step_from_its_walls(pool):
    # the chessboard room's scale (#45): the back wall at 20-110 px at VGA, the objects in front
    # of it up to 190, nothing past the top anywhere on the canvas (fit_under), which the right
    # view reads beyond the left's width
    tops, fars, lifted = [], [], 0
    for scale in (0.5, 1.0):
        top = indoor.room_top(W, 160.0, scale, near=True)
        for layers, walls, v in rooms(pool, count=12, seed=7, scale=scale, near=True):
            ys, xs = np.mgrid[0:H, 0 : layers[0].mask.shape[1]].astype(np.float64)
            for layer in layers:
                d = layer.disparity(xs[layer.mask], ys[layer.mask])
                assert d.min(initial=0.0) >= 0 and d.max(initial=0.0) <= top + 1e-9
            back = layers[0].disparity(np.float64(W / 2), np.float64(H / 2))
            # drawn in NEAR_WALL x scale, at most 0.8 of the top; fit_under may scale it down
            assert back <= min(indoor.NEAR_WALL[1] * scale, 0.8 * top) + 1e-3
            lifted += back < indoor.NEAR_WALL[0] * scale - 1e-3
            # every object stands in front of the back wall where it shows
            obj = v.left_layer >= walls
            assert (v.disparity[obj] > back - 0.05 * W * indoor.MAX_SLOPE).all()
            tops.append(v.disparity.max() / top)
            fars.append(back / top)
    # the range is used: in most rooms a near object passes 0.6 of the top, the far rooms'
    # ceiling for everything but a hand, and the walls sit far above the far rooms' 5-10 px
    assert np.median(tops) > 0.6 and np.median(fars) > 2 * indoor.FAR_WALL[1] / indoor.HAND[1], (tops, fars)
    assert lifted <= len(fars) // 4  # fit_under is a guard, not the usual case


def test_a_hand_stands_before_a_near_room_s_wall_and_a_room_is_scaled_under_its_top():
    rng = np.random.default_rng(9)
    for far in (20.0, 90.0, 120.0):
        hands = [indoor.hand_at(rng, 0.8, far, 140.0, near=True) for _ in range(50)]
        assert min(hands) >= min(far + 2, 140.0) and max(hands) <= 140.0
    # a far room's hand keeps HAND x scale, wherever the wall is
    far_hands = [indoor.hand_at(rng, 0.8, 90.0, 140.0, near=False) for _ in range(50)]
    assert min(far_hands) >= indoor.HAND[0] * 0.8 and min(far_hands) < 90.0
    # fit_under: one factor for every layer, so the highest point lands on the top and the
    # planes keep their ratios; a room already under its top is left as it is
    from phasornet.training.render import Layer

    mask = np.ones((4, 10), bool)
    tex = np.zeros((4, 10, 3), np.float32)
    layers = [Layer(mask, tex, 10.0, 0.0, 0.0), Layer(mask, tex, 20.0, 3.0, 1.0)]  # 50 at (9, 3)
    indoor.fit_under(layers, 4, 10, 25.0)
    assert (layers[0].a, layers[1].a, layers[1].b, layers[1].c) == pytest.approx((5.0, 10.0, 1.5, 0.5))
    indoor.fit_under(layers, 4, 10, 25.0)
    assert layers[1].a == pytest.approx(10.0)


@pytest.mark.parametrize("near", [False, True])
def test_walls_meet_at_creases_without_a_step(pool, near):
    # along a row, between two neighbouring pixels that show the room's own planes, the
    # disparity moves by at most the steepest slope: the planes meet where they are equal
    checked = 0
    for layers, walls, v in rooms(pool, count=20, seed=2, near=near):
        room = v.left_layer < walls
        both = room[:, 1:] & room[:, :-1]
        crease = both & (v.left_layer[:, 1:] != v.left_layer[:, :-1])
        step = np.abs(np.diff(v.disparity, axis=1))
        assert (step[both] <= MAX_SLOPE + 0.05).all(), step[both].max()
        if near:
            # a near room's walls take the back wall's tilt and meet it exactly: along a row or
            # a column a step is at most the steeper of the two planes' slopes across one pixel,
            # plus the float32 rounding of two disparities under 190 (2^-16 each)
            ids = np.where(room, v.left_layer, walls)
            for axis, slope in ((1, "b"), (0, "c")):
                slopes = np.array([abs(getattr(layer, slope)) for layer in layers[:walls]] + [0.0])
                first, second = (ids[:, 1:], ids[:, :-1]) if axis else (ids[1:], ids[:-1])
                pair = room[:, 1:] & room[:, :-1] if axis else room[1:] & room[:-1]
                moved = np.abs(np.diff(v.disparity, axis=axis))
                bound = np.maximum(slopes[first], slopes[second]) + 2 * 2.0**-16
                assert (moved[pair] <= bound[pair]).all(), (slope, (moved - bound)[pair].max())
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
