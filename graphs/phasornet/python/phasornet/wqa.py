"""Wavelet query attention (graphs/phasornet/src/wqa.rs, eqs. 8-10) and its transformer block."""

from __future__ import annotations

import torch
import torch.nn as nn

from .layers import FeedForward, LayerNorm, apply_attention, attention_weights, conv
from .ops import dwt2, idwt2

BANDS = ("ll", "lh", "hl", "hh")


class DepthwiseSeparable(nn.Module):
    def __init__(self, channels: int):
        super().__init__()
        self.depthwise = conv(channels, channels, 3, groups=channels, bias=False)
        self.pointwise = conv(channels, channels, 1, bias=False)

    def forward(self, x):
        return self.pointwise(self.depthwise(x))


class WaveletQueryAttention(nn.Module):
    """Q = IDWT(psi(LL), psi(LH), psi(HL), psi(HH)) cropped to X's size, a depthwise-separable
    3x3 per subband of a one-level zero-mode DWT; K and V the halves of a 1x1 + 3x3 depthwise
    projection of X (k first); out = project_out(softmax(Q K^T T) V).

    form "symmetric" (an ablation) takes K and V from wavelet branches of their own too; "none"
    (the "w/o WQA" ablation) takes Q, K and V from one 1x1 + 3x3 depthwise `qkv` projection."""

    def __init__(self, channels: int, heads: int, wavelet: str, form: str = "asymmetric"):
        super().__init__()
        self.heads, self.wavelet, self.form = heads, wavelet, form
        if form == "none":
            self.qkv = conv(channels, 3 * channels, 1, bias=False)
            self.qkv_dwconv = conv(3 * channels, 3 * channels, 3, groups=3 * channels, bias=False)
        else:
            for branch in ("q", "k", "v") if form == "symmetric" else ("q",):
                for band in BANDS:
                    self.add_module(f"{branch}_{band}", DepthwiseSeparable(channels))
            if form == "asymmetric":
                self.kv = conv(channels, 2 * channels, 1, bias=False)
                self.kv_dwconv = conv(2 * channels, 2 * channels, 3, groups=2 * channels, bias=False)
        self.temperature = nn.Parameter(torch.ones(heads, 1, 1))
        self.project_out = conv(channels, channels, 1, bias=False)

    def wavelet_branch(self, name: str, x: torch.Tensor, bands) -> torch.Tensor:
        processed = tuple(getattr(self, f"{name}_{band}")(b) for band, b in zip(BANDS, bands, strict=True))
        return idwt2(processed, self.wavelet)[..., : x.shape[2], : x.shape[3]]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.form == "none":
            q, k, v = self.qkv_dwconv(self.qkv(x)).chunk(3, 1)
        else:
            bands = dwt2(x, self.wavelet)
            q = self.wavelet_branch("q", x, bands)
            if self.form == "symmetric":
                k, v = self.wavelet_branch("k", x, bands), self.wavelet_branch("v", x, bands)
            else:
                k, v = self.kv_dwconv(self.kv(x)).chunk(2, 1)
        a = attention_weights(q, k, self.heads, self.temperature)
        return self.project_out(apply_attention(a, v, self.heads))


class WQABlock(nn.Module):
    """x + WQA(norm1(x)), then x + FFN(norm2(x))."""

    def __init__(self, channels: int, heads: int, ffn_hidden: int, wavelet: str, form: str = "asymmetric"):
        super().__init__()
        self.norm1 = LayerNorm(channels)
        self.attn = WaveletQueryAttention(channels, heads, wavelet, form)
        self.norm2 = LayerNorm(channels)
        self.ffn = FeedForward(channels, ffn_hidden)

    def forward(self, x):
        x = x + self.attn(self.norm1(x))
        return x + self.ffn(self.norm2(x))
