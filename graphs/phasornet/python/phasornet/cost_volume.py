"""The correlation volume (eq. 1) and the soft-argmin (graphs/phasornet/src/cost_volume.rs)."""

from __future__ import annotations

import torch


def cost_volume(fl: torch.Tensor, fr: torch.Tensor, hypotheses: int) -> torch.Tensor:
    """CV(d, h, w) = mean_c f_L(c, h, w) f_R(c, h, w - d) for d in 0..hypotheses, zero where
    w - d < 0. [N, C, H, W] x 2 -> [N, hypotheses, H, W]."""
    n, _, h, w = fl.shape
    planes = [(fl * fr).mean(1)]
    for d in range(1, hypotheses):
        plane = fl.new_zeros(n, h, w)
        if d < w:
            plane[..., d:] = (fl[..., d:] * fr[..., :-d]).mean(1)
        planes.append(plane)
    return torch.stack(planes, 1)


def soft_argmin(cv: torch.Tensor, step: float, window: int = 0) -> torch.Tensor:
    """step * sum_d softmax_d(cv) d: the expected hypothesis, in input pixels. [N, 1, H, W].
    With `window` r > 0, the softmax is over the hypotheses within r of the first largest."""
    index = torch.arange(cv.shape[1], dtype=cv.dtype, device=cv.device).view(1, -1, 1, 1)
    if window > 0:
        peak = cv.argmax(1, keepdim=True).to(cv.dtype)
        cv = cv.masked_fill((index - peak).abs() > window, float("-inf"))
    return (cv.softmax(1) * (index * step)).sum(1, keepdim=True)
