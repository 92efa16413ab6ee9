"""Coarse-to-fine cost-volume refinement (graphs/phasornet/src/c2f.rs): 1/4 -> 1/2 -> 1,
a disparity at each scale (the last stage at 1/2 with `refine_scale` 2)."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .config import Config
from .cost_volume import soft_argmin
from .layers import conv, lrelu


def deepen_volume(cv: torch.Tensor) -> torch.Tensor:
    """Twice the hypotheses: 2i is i, 2i+1 the mean of i and i+1, the last repeated."""
    following = torch.cat([cv[:, 1:], cv[:, -1:]], 1)
    return torch.stack([cv, (cv + following) / 2], 2).flatten(1, 2)


def upsample_volume(cv: torch.Tensor) -> torch.Tensor:
    """Twice the hypotheses and twice the size (bilinear, half-pixel: `align_corners=False`)."""
    return F.interpolate(deepen_volume(cv), scale_factor=2, mode="bilinear", align_corners=False)


class CostVolumeRefinement(nn.ModuleList):
    """cv + conv2(lrelu(conv1(lrelu(conv0(<cv, f_L>))))); conv0 and conv2 are 3x3, or 1x1 for
    the full-resolution bottleneck, conv1 is 3x3."""

    def __init__(self, hypotheses: int, feature_channels: int, hidden: int, bottleneck: bool):
        k = 1 if bottleneck else 3
        super().__init__(
            [
                conv(hypotheses + feature_channels, hidden, k),
                conv(hidden, hidden, 3),
                conv(hidden, hypotheses, k),
            ]
        )

    def forward(self, cv: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        y = lrelu(self[0](torch.cat([cv, feat], 1)))
        y = lrelu(self[1](y))
        return cv + self[2](y)


class C2F(nn.Module):
    """C2FCVR, the paper's coarse-to-fine cost-volume refinement (parameter scope `c2f`)."""

    def __init__(self, cfg: Config):
        super().__init__()
        d, c = cfg.max_disp // 4, cfg.feature_channels
        self.cvr4 = CostVolumeRefinement(d, 4 * c, cfg.cvr_channels, bottleneck=False)
        self.cvr2 = CostVolumeRefinement(2 * d, 2 * c, cfg.cvr_channels, bottleneck=False)
        self.cvr1 = CostVolumeRefinement(4 * d, c, cfg.cvr_full_channels, bottleneck=True)
        self.finest_upsample = upsample_volume if cfg.refine_scale == 1 else deepen_volume
        self.d_init_window = cfg.d_init_window

    def forward(self, cv4, feats, probes=None):
        """feats: left features at the finest scale (1, or 1/2 with `refine_scale` 2), 1/2 and
        1/4. Returns the finest volume and the disparities at 1/4, 1/2 and the finest scale."""
        cv4 = self.cvr4(cv4, feats[2])
        cv2 = self.cvr2(upsample_volume(cv4), feats[1])
        cv1 = self.cvr1(self.finest_upsample(cv2), feats[0])
        if probes is not None:
            probes.update({"c2f.cvr4": cv4, "c2f.cvr2": cv2, "c2f.cvr1": cv1})
        return cv1, (soft_argmin(cv4, 4.0), soft_argmin(cv2, 2.0), soft_argmin(cv1, 1.0, self.d_init_window))
