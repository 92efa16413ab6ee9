"""PhasorNet (graphs/phasornet/src/lib.rs): the export's inputs and outputs, over the blocks."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .c2f import C2F
from .config import Config
from .cost_volume import cost_volume
from .feature import Feature
from .refine import Refine

PAD_MULTIPLE = 32
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
OUTPUTS = ("disparity", "disparity_init", "disparity_half", "disparity_quarter")


def normalise(x: torch.Tensor) -> torch.Tensor:
    """0..255 RGB to (x / 255 - mean) / std."""
    mean = x.new_tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = x.new_tensor(IMAGENET_STD).view(1, 3, 1, 1)
    return (x / 255 - mean) / std


def pad_to_multiple(x: torch.Tensor) -> torch.Tensor:
    """Edge-pads the bottom and right to the next multiple of 32."""
    h, w = x.shape[-2:]
    return F.pad(x, (0, -w % PAD_MULTIPLE, 0, -h % PAD_MULTIPLE), mode="replicate")


class PhasorNet(nn.Module):
    """left, right: float32 [N, 3, H, W], RGB 0..255. Returns a dict of the export's outputs:
    `disparity` [N, 1, H, W] in pixels, then `disparity_init` (before GCFRM, at 1/`refine_scale`),
    `disparity_half` and `disparity_quarter`, each [N, 1, ceil(H/s), ceil(W/s)] in input pixels.
    With `probes`, also the internal tensors the export's `--probes` outputs, at the padded size."""

    def __init__(self, cfg: Config | None = None):
        super().__init__()
        self.cfg = cfg or Config()
        self.feature = Feature(self.cfg)
        self.c2f = C2F(self.cfg)
        self.refine = Refine(self.cfg)

    def forward(self, left: torch.Tensor, right: torch.Tensor, probes: bool = False) -> dict[str, torch.Tensor]:
        h, w = left.shape[-2:]
        recorded = {} if probes else None
        feats = self.feature(pad_to_multiple(normalise(left)), pad_to_multiple(normalise(right)), recorded)
        cv4 = cost_volume(feats[2][0], feats[2][1], self.cfg.max_disp // 4)
        if probes:
            recorded["cost_volume"] = cv4
        left_feats = [f[0] for f in feats]
        scale = self.cfg.refine_scale
        if scale == 2:  # the finest stages at 1/2 read the full-resolution features averaged
            left_feats[0] = F.avg_pool2d(left_feats[0], 2)
        cv1, (d4, d2, d1) = self.c2f(cv4, left_feats, recorded)
        d = self.refine(cv1, left_feats[0], d1, recorded)
        out = {}
        for name, v, s in zip(OUTPUTS, (d, d1, d2, d4), (1, scale, 2, 4), strict=True):
            out[name] = v[..., : -(-h // s), : -(-w // s)]
        if probes:
            out.update({f"probe.{k}": v for k, v in recorded.items()})
        return out
