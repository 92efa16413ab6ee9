"""The training augmentation (phasornet/training/augment.py) on scenes whose truth is known in closed
form: a slanted plane seen by both views, so that every right pixel is the left view's texture at
x' + d. Scaling and cropping must keep the three tensors on one window and scale the disparity
with the width; the photometric jitter is one transform for both views unless drawn apart; the
eraser touches the right view alone, with boxes of its mean colour."""

import math

import numpy as np
import pytest
import torch
from phasornet.training import augment

H, W = 48, 96
A, B, C = 6.0, 0.05, 0.08  # d(x, y) = A + B x + C y in the left view


def texture(x, y):
    """Smooth, with distinct values along a row: a misplaced sample shows."""
    return 127 + 60 * np.sin(0.31 * x + 0.05 * y) + 40 * np.cos(0.07 * x * (1 + y / H))


def plane_pair():
    """left(x, y) = T(x, y); right(x', y) = T(x, y) at the left point x with x - d(x, y) = x'."""
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float64)
    left = texture(xs, ys)
    xl = (xs + A + C * ys) / (1 - B)
    right = texture(xl, ys)
    disp = A + B * xs + C * ys
    as_batch = lambda a: torch.from_numpy(np.repeat(a[None, None], 3, 1).astype(np.float32))  # noqa: E731
    return as_batch(left), as_batch(right), torch.from_numpy(disp[None, None].astype(np.float32))


def warp_error(left, right, disp):
    """Mean |left(x) - right(x - d(x))| over the pixels whose source lies inside the right view,
    the right view sampled linearly along its row; and how many pixels that is."""
    lv, rv, d = left[0, 0].double().numpy(), right[0, 0].double().numpy(), disp[0, 0].double().numpy()
    h, w = lv.shape
    xs = np.arange(w)[None, :] - d
    inside = (xs >= 0) & (xs <= w - 1)
    x0 = np.clip(np.floor(xs).astype(int), 0, w - 2)
    t = xs - x0
    rows = np.arange(h)[:, None].repeat(w, 1)
    sampled = (1 - t) * rv[rows, x0] + t * rv[rows, x0 + 1]
    return float(np.abs(sampled - lv)[inside].mean()), int(inside.sum())


def test_the_plane_pair_is_what_it_says():
    # the test's own scene: exact before any augmentation (linear sampling of a smooth texture)
    err, n = warp_error(*plane_pair())
    assert n > 0.8 * H * W and err < 0.5, err


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_a_scaled_crop_keeps_both_views_and_the_truth_on_one_window(seed):
    # a crop of each view and of the disparity from the same window, the disparity times the
    # width's factor: the right view warped by it is the left view again. A disparity not
    # scaled, scaled by the height's factor, or cropped from another window breaks the warp by
    # whole grey levels; bilinear resampling of this texture keeps it within about 2.
    left, right, disp = plane_pair()
    g = torch.Generator().manual_seed(seed)
    crop = (32, 64)
    lc, rc, d = augment.scale_and_crop(left, right, disp, crop, g, scale_range=(-0.3, 0.6))
    assert lc.shape == rc.shape == (1, 3, *crop) and d.shape == (1, 1, *crop)
    err, n = warp_error(lc, rc, d)
    assert n > 0.5 * crop[0] * crop[1] and err < 2.0, err
    # the disparity is the plane's, scaled: a plane again, with slopes B and C (x and y are
    # both scaled), and the offset grown by the width's factor
    ys, xs = np.mgrid[0 : crop[0], 0 : crop[1]].astype(np.float64)
    design = np.stack([np.ones(xs.size), xs.ravel(), ys.ravel()], 1)
    (a, b, c), *_ = np.linalg.lstsq(design, d[0, 0].double().numpy().ravel(), rcond=None)
    assert abs(b - B) < 0.02 and abs(c - C) < 0.03, (b, c)


def test_a_scaled_crop_scales_the_disparity_by_the_width_alone():
    # 37x96 scaled by 2^0.5 is 52x136: a constant 5 px becomes 5 x 136 / 96, not 5 x 52 / 37
    h, w = 37, 96
    views = [torch.rand(1, 3, h, w) * 255 for _ in range(2)]
    disp = torch.full((1, 1, h, w), 5.0)
    g = torch.Generator().manual_seed(0)
    _, _, d = augment.scale_and_crop(*views, disp, (h, w), g, scale_range=(0.5, 0.5))
    width = round(w * 2**0.5)
    assert round(h * 2**0.5) / h != width / w
    assert torch.allclose(d, torch.full_like(d, 5.0 * width / w))


def test_a_too_small_image_is_scaled_up_to_the_crop():
    left, right, disp = plane_pair()
    g = torch.Generator().manual_seed(0)
    lc, rc, d = augment.scale_and_crop(left, right, disp, (H + 20, W + 40), g, scale_range=(0.0, 0.0))
    assert lc.shape[-2:] == rc.shape[-2:] == d.shape[-2:] == (H + 20, W + 40)
    # the width grew by at least (W + 41) / W, and the disparity with it
    assert d.min() >= A * (W + 41) / W - 1e-3


def test_the_jitter_is_one_transform_for_both_views_unless_drawn_apart():
    left, _, _ = plane_pair()
    left = left.repeat(8, 1, 1, 1)
    g = torch.Generator().manual_seed(4)
    a, b = augment.photometric(left, left.clone(), g, asymmetric_prob=0.0)
    assert torch.equal(a, b)
    assert not torch.allclose(a, left, atol=1.0)  # it did change the views
    assert a.min() >= 0 and a.max() <= 255
    # drawn apart for every sample: each pair of views differs
    a, b = augment.photometric(left, left.clone(), g, asymmetric_prob=1.0)
    assert all(not torch.allclose(a[i], b[i], atol=1e-3) for i in range(8))


def test_the_eraser_pastes_boxes_of_the_mean_colour_into_the_right_view_alone():
    _, right, _ = plane_pair()
    # channels apart, so a mean over the wrong axes shows
    right = (right * torch.tensor([0.5, 1.0, 1.4]).view(1, 3, 1, 1)).clamp(0, 255).repeat(16, 1, 1, 1)
    g = torch.Generator().manual_seed(5)
    assert torch.equal(augment.eraser(right, g, prob=0.0), right)
    out = augment.eraser(right, g, prob=2.0, max_boxes=1)  # one box in every sample
    mean = right.mean((2, 3), keepdim=True)
    for i in range(16):
        changed = (out[i] != right[i]).any(0).numpy()
        assert changed.any(), i
        ys, xs = np.nonzero(changed)
        # within one box of 10-20% of each side, every pixel of which holds the mean colour
        assert ys.max() - ys.min() + 1 <= math.ceil(0.2 * H) and xs.max() - xs.min() + 1 <= math.ceil(0.2 * W)
        box = out[i][:, ys.min() : ys.max() + 1, xs.min() : xs.max() + 1]
        assert torch.allclose(box, mean[i].expand_as(box))
