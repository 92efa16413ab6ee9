"""The gated coarse-to-fine refinement module (graphs/phasornet/src/refine.rs): Stream-1, a
full-resolution conv stream x_0..x_6, coupled with Stream-2, a WQA encoder-decoder from 1 to 1/8
with CDGA skips; the result is a residual on d_init (eq. 7). With `refine_scale` 2 both streams
run one level lower (1/2 to 1/16) and a convex upsampling brings the result to full size."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .cdga import CDGA
from .config import Config
from .layers import conv
from .wqa import WQABlock


class StreamOneStage(nn.ModuleList):
    """pi: three 3x3 convs, each followed by ReLU; the first reads <x_{k-1}, y_k>."""

    def __init__(self, cin: int, channels: int):
        super().__init__([conv(cin, channels, 3), conv(channels, channels, 3), conv(channels, channels, 3)])

    def forward(self, *parts):
        x = torch.cat(parts, 1)
        for layer in self:
            x = F.relu(layer(x))
        return x


def phi_down(cin: int, cout: int, level: int) -> nn.Conv2d:
    """Phi_down: a full-resolution Stream-1 map to 1/2^level, a conv with kernel = stride =
    2^level (1x1 at level 0)."""
    s = 1 << level
    return nn.Conv2d(cin, cout, s, stride=s)


class StreamTwoToOne(nn.Conv2d):
    """y_k: a Stream-2 map at 1/2^level, 1x1 to Stream-1's width, then bilinear (half-pixel) up."""

    def __init__(self, cin: int, cout: int, level: int):
        super().__init__(cin, cout, 1)
        self.scale = 1 << level

    def forward(self, y):
        y = super().forward(y)
        if self.scale == 1:
            return y
        return F.interpolate(y, scale_factor=self.scale, mode="bilinear", align_corners=False)


class StreamOne(nn.Module):
    def __init__(self, cfg: Config):
        super().__init__()
        cs, cg = cfg.stream1_channels, cfg.refine_channels
        self.input = conv(cfg.feature_channels + 1, cs, 1)
        self.stages = nn.ModuleList(StreamOneStage(cs if k == 0 else 2 * cs, cs) for k in range(7))
        levels = [0, 1, 2, 2, 1, 0]  # of blocks 1..6: encoder 0, 1, 2, decoder 2, 1, 0
        self.from_stream2 = nn.ModuleDict(
            {str(k + 1): StreamTwoToOne(cg << level, cs, level) for k, level in enumerate(levels)}
        )


class EncoderLevel(nn.Module):
    """X_{n+1}: fuse <X_n, Phi_down(x_n)> by a 1x1, a WQA block (its output is the CDGA skip and
    y_k), then a stride-2 3x3 doubling the channels, no activation."""

    def __init__(self, cfg: Config, level: int):
        super().__init__()
        c, cs = cfg.refine_channels << level, cfg.stream1_channels
        self.down_stream1 = phi_down(cs, cs, level)
        self.fuse = conv(c + cs, c, 1)
        self.block = WQABlock(c, cfg.refine_heads[level], cfg.ffn_hidden(c), cfg.wavelet, cfg.wqa)
        self.downsample = conv(c, 2 * c, 3, stride=2)


class DecoderLevel(nn.Module):
    """Z_n: fuse <Psi_up(Z_{n+1}), CDGA(X_n), Phi_down(x)> (2c + c + c channels) by a 1x1, then a
    WQA block. Psi_up is a 2x2 stride-2 transposed conv to 2c channels."""

    def __init__(self, cfg: Config, level: int):
        super().__init__()
        c = cfg.refine_channels << level
        self.up = nn.ConvTranspose2d(cfg.refine_channels << (level + 1), 2 * c, 2, stride=2)
        # without CDGA (an ablation) the skip joins the fusion ungated
        self.cdga = CDGA(c, cfg.odconv_kernels) if cfg.cdga else nn.Identity()
        self.down_stream1 = phi_down(cfg.stream1_channels, c, level)
        self.fuse = conv(4 * c, c, 1)
        self.block = WQABlock(c, cfg.refine_heads[level], cfg.ffn_hidden(c), cfg.wavelet, cfg.wqa)


class ConvexUpsample(nn.ModuleList):
    """RAFT-Stereo's convex upsampling by 2 of a half-resolution disparity (already in
    full-resolution pixels): each full-resolution pixel is a softmax-weighted mean of the 3x3
    half-resolution values around its parent; the weights come from two convs over <z, x>.
    Borders repeat their values (RAFT pads with zeros)."""

    def __init__(self, cin: int):
        super().__init__([conv(cin, cin, 3), conv(cin, 9 * 4, 1)])

    def forward(self, d, *parts):
        mask = 0.25 * self[1](F.relu(self[0](torch.cat(parts, 1))))  # RAFT's 0.25: soft at the start
        return convex_combination(d, mask)


def convex_combination(d: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """d [N, 1, h, w] and mask logits [N, 36, h, w] (channel 4 (3 ky + kx) + 2 i + j) ->
    [N, 1, 2h, 2w]: pixel (2y + i, 2x + j) is sum over taps of softmax(mask) times the
    edge-padded d at (y + ky - 1, x + kx - 1)."""
    n, _, h, w = d.shape
    weights = mask.view(n, 9, 4, h, w).softmax(1)
    taps = F.unfold(F.pad(d, (1, 1, 1, 1), mode="replicate"), 3).view(n, 9, 1, h, w)
    return F.pixel_shuffle((weights * taps).sum(1), 2)


class Refine(nn.Module):
    """GCFRM, the paper's gated coarse-to-fine refinement module (parameter scope `refine`)."""

    def __init__(self, cfg: Config):
        super().__init__()
        cg, cs = cfg.refine_channels, cfg.stream1_channels
        self.input = conv(cfg.max_disp + cfg.feature_channels + 1, cg, 1)
        self.stream1 = StreamOne(cfg)
        self.encoder = nn.ModuleList(EncoderLevel(cfg, level) for level in range(3))
        self.bottleneck = WQABlock(8 * cg, cfg.refine_heads[3], cfg.ffn_hidden(8 * cg), cfg.wavelet, cfg.wqa)
        self.decoder = nn.ModuleList(DecoderLevel(cfg, level) for level in range(3))
        self.output = conv(cg + cs, 1, 1)
        self.upsample = ConvexUpsample(cg + cs) if cfg.refine_scale == 2 else None

    def forward(self, cv1, f1, d_init, probes=None):
        """The finest volume, left features and d_init -> d_final = d_init + residual (upsampled
        to full size with `refine_scale` 2).
        The six Stream-2 blocks run in order (encoder 0, 1, 2, decoder 2, 1, 0); block k reads
        x_{k-1} and its output y_k joins x_k."""
        record = (lambda name, v: probes.__setitem__(name, v)) if probes is not None else (lambda name, v: None)
        s1 = self.stream1
        x = s1.stages[0](s1.input(torch.cat([f1, d_init], 1)))
        record("refine.stream1.0", x)
        cur = self.input(torch.cat([cv1, f1, d_init], 1))
        skips, stage = [], 1
        for level, enc in enumerate(self.encoder):
            e = enc.block(enc.fuse(torch.cat([cur, enc.down_stream1(x)], 1)))
            x = s1.stages[stage](x, s1.from_stream2[str(stage)](e))
            record(f"refine.stream1.{stage}", x)
            record(f"refine.encoder.{level}", e)
            skips.append(e)
            cur = enc.downsample(e)
            stage += 1
        z = self.bottleneck(cur)
        record("refine.bottleneck", z)
        for level in (2, 1, 0):
            dec = self.decoder[level]
            fused = dec.fuse(torch.cat([dec.up(z), dec.cdga(skips[level]), dec.down_stream1(x)], 1))
            z = dec.block(fused)
            record(f"refine.decoder.{level}", z)
            x = s1.stages[stage](x, s1.from_stream2[str(stage)](z))
            record(f"refine.stream1.{stage}", x)
            stage += 1
        d = d_init + self.output(torch.cat([z, x], 1))
        return d if self.upsample is None else self.upsample(d, z, x)
