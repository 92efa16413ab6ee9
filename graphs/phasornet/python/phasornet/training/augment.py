"""RAFT-Stereo-style augmentation on batches [N, 3, H, W] in 0..255: photometric jitter (the
same for both views, or with probability 0.2 different per view), an occluding eraser in the right
view, and, for dataset samples, spatial scaling with a random crop."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def _u(shape, lo, hi, g, dev):
    return lo + (hi - lo) * torch.rand(shape, generator=g, device=dev)


def _jitter(x, params):
    brightness, contrast, saturation, gamma = params
    x = x / 255
    x = x * brightness
    mean = x.mean((1, 2, 3), keepdim=True)
    x = (x - mean) * contrast + mean
    gray = x.mean(1, keepdim=True)
    x = (x - gray) * saturation + gray
    return x.clamp(0, 1).pow(gamma) * 255


def photometric(left, right, g, asymmetric_prob=0.2):
    n, dev = left.shape[0], left.device

    def draw():
        return (
            _u((n, 1, 1, 1), 0.6, 1.4, g, dev),
            _u((n, 1, 1, 1), 0.6, 1.4, g, dev),
            _u((n, 1, 1, 1), 0.0, 1.4, g, dev),
            _u((n, 1, 1, 1), 0.8, 1.2, g, dev),
        )

    p_left = draw()
    p_other = draw()
    asym = (torch.rand(n, 1, 1, 1, generator=g, device=dev) < asymmetric_prob).float()
    p_right = tuple(a * asym + b * (1 - asym) for a, b in zip(p_other, p_left, strict=True))
    return _jitter(left, p_left), _jitter(right, p_right)


def eraser(right, g, prob=0.5, max_boxes=2):
    """Rectangles of the image's mean colour (50..100 px a side at RAFT's crops, scaled to this
    crop) pasted into the right view: matching has to cope with occlusion."""
    n, _, h, w = right.shape
    dev = right.device
    out = right.clone()
    mean = right.mean((2, 3), keepdim=True)
    ys = torch.arange(h, device=dev).view(1, 1, h, 1)
    xs = torch.arange(w, device=dev).view(1, 1, 1, w)
    for _ in range(max_boxes):
        use = torch.rand(n, 1, 1, 1, generator=g, device=dev) < prob / max_boxes
        bw = _u((n, 1, 1, 1), 0.1, 0.2, g, dev) * w
        bh = _u((n, 1, 1, 1), 0.1, 0.2, g, dev) * h
        x0 = _u((n, 1, 1, 1), 0, 1, g, dev) * (w - bw)
        y0 = _u((n, 1, 1, 1), 0, 1, g, dev) * (h - bh)
        box = use & (xs >= x0) & (xs < x0 + bw) & (ys >= y0) & (ys < y0 + bh)
        out = torch.where(box, mean.expand_as(out), out)
    return out


def scale_and_crop(left, right, disp, crop, g, scale_range=(-0.2, 0.4)):
    """One sample [1, C, H, W]: rescaled by 2^s (s uniform in scale_range; the disparity scales
    with the width) and randomly cropped to crop=(h, w). Too small images are scaled up to fit."""
    h, w = left.shape[-2:]
    ch, cw = crop
    s = 2 ** float(_u((), *scale_range, g, "cpu"))
    s = max(s, (ch + 1) / h, (cw + 1) / w)
    size = (int(round(h * s)), int(round(w * s)))
    fx = size[1] / w
    left = F.interpolate(left, size=size, mode="bilinear", align_corners=False)
    right = F.interpolate(right, size=size, mode="bilinear", align_corners=False)
    disp = F.interpolate(disp, size=size, mode="nearest") * fx  # nearest: no mixed edges
    y0 = int(torch.randint(0, size[0] - ch + 1, (), generator=g))
    x0 = int(torch.randint(0, size[1] - cw + 1, (), generator=g))
    sl = (..., slice(y0, y0 + ch), slice(x0, x0 + cw))
    return left[sl], right[sl], disp[sl]
