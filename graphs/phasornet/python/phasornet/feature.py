"""The phase-augmented transformer (graphs/phasornet/src/feature.rs): features at 1, 1/2, 1/4 with
C, 2C, 4C channels, each level's PAC blocks attending across the views (eqs. 2-6)."""

from __future__ import annotations

import torch
import torch.nn as nn

from .config import Config
from .layers import FeedForward, LayerNorm, apply_attention, attention_weights, conv, lrelu
from .ops import phase_only

PHASE_EPS = 1e-5


class PhaseAugmentedCrossAttention(nn.Module):
    """A = softmax(Q_L' K_R'^T T), Q_L' = Q_L + P(phi(X_L)), K_R' = K_R + P(phi(X_R)); each
    view's output is X + project_out(A V). q, k and v are the thirds of one 1x1 + 3x3 depthwise
    projection of the normed view, in that order; phi is taken from the block input X."""

    def __init__(self, channels: int, heads: int, phase: bool = True):
        super().__init__()
        self.heads, self.phase = heads, phase
        self.norm = LayerNorm(channels)
        self.qkv = conv(channels, 3 * channels, 1, bias=False)
        self.qkv_dwconv = conv(3 * channels, 3 * channels, 3, groups=3 * channels, bias=False)
        if phase:  # without: the "w/o PAC" ablation, plain cross-attention
            self.phase_proj = conv(channels, channels, 1, bias=False)
        self.temperature = nn.Parameter(torch.ones(heads, 1, 1))
        self.project_out = conv(channels, channels, 1, bias=False)

    def forward(self, xl: torch.Tensor, xr: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        q_l, _, v_l = self.qkv_dwconv(self.qkv(self.norm(xl))).chunk(3, 1)
        _, k_r, v_r = self.qkv_dwconv(self.qkv(self.norm(xr))).chunk(3, 1)
        if self.phase:
            q_l = q_l + self.phase_proj(phase_only(xl, PHASE_EPS))
            k_r = k_r + self.phase_proj(phase_only(xr, PHASE_EPS))
        a = attention_weights(q_l, k_r, self.heads, self.temperature)
        out_l = xl + self.project_out(apply_attention(a, v_l, self.heads))
        out_r = xr + self.project_out(apply_attention(a, v_r, self.heads))
        return out_l, out_r


class PACBlock(nn.Module):
    def __init__(self, channels: int, heads: int, ffn_hidden: int, phase: bool = True):
        super().__init__()
        self.attn = PhaseAugmentedCrossAttention(channels, heads, phase)
        self.norm2 = LayerNorm(channels)
        self.ffn = FeedForward(channels, ffn_hidden)

    def forward(self, xl, xr):
        xl, xr = self.attn(xl, xr)
        return xl + self.ffn(self.norm2(xl)), xr + self.ffn(self.norm2(xr))


class Feature(nn.Module):
    """PAT, the paper's phase-augmented transformer, under the parameter scope `feature`:
    stem 3x3 + LeakyReLU; before levels 1 and 2 a stride-2 3x3 + LeakyReLU doubling the
    channels; then the level's PAC blocks. Both views share every weight."""

    def __init__(self, cfg: Config):
        super().__init__()
        c = cfg.feature_channels
        self.stem = conv(3, c, 3)
        self.down = nn.ModuleDict({str(level): conv(c << (level - 1), c << level, 3, stride=2) for level in (1, 2)})
        self.stages = nn.ModuleList(
            nn.ModuleList(
                PACBlock(c << level, cfg.feature_heads[level], cfg.ffn_hidden(c << level), cfg.phase)
                for _ in range(cfg.feature_blocks[level])
            )
            for level in range(3)
        )

    def forward(self, left, right, probes=None):
        xl, xr = lrelu(self.stem(left)), lrelu(self.stem(right))
        levels = []
        for level, blocks in enumerate(self.stages):
            if level > 0:
                down = self.down[str(level)]
                xl, xr = lrelu(down(xl)), lrelu(down(xr))
            for block in blocks:
                xl, xr = block(xl, xr)
            if probes is not None:
                probes[f"feature.{level}.left"], probes[f"feature.{level}.right"] = xl, xr
            levels.append((xl, xr))
        return levels
