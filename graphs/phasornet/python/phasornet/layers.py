"""The layers every block is made of (graphs/phasornet/src/layers.rs): PyTorch convs with
`padding=k//2`, Restormer's WithBias LayerNorm, transposed attention and the gated-Dconv FFN."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

LEAKY_SLOPE = 0.1  # every LeakyReLU: the stem, the stride-2 feature convs, the CVR convs


def conv(cin: int, cout: int, k: int, stride: int = 1, groups: int = 1, bias: bool = True) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, k, stride=stride, padding=k // 2, groups=groups, bias=bias)


def lrelu(x: torch.Tensor) -> torch.Tensor:
    return F.leaky_relu(x, LEAKY_SLOPE)


class LayerNorm(nn.Module):
    """Over the channels at each pixel: (x - mean) / sqrt(var + 1e-5) * weight + bias, with the
    biased variance."""

    def __init__(self, channels: int):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(channels))
        self.bias = nn.Parameter(torch.zeros(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        mean = x.mean(1, keepdim=True)
        var = ((x - mean) ** 2).mean(1, keepdim=True)
        y = (x - mean) / torch.sqrt(var + 1e-5)
        return y * self.weight.view(1, -1, 1, 1) + self.bias.view(1, -1, 1, 1)


def attention_weights(q: torch.Tensor, k: torch.Tensor, heads: int, temperature: torch.Tensor) -> torch.Tensor:
    """Restormer's transposed attention: per head a (C/h x C/h) map from q and k L2-normalised
    along H*W (`F.normalize`, eps 1e-12), times a learnable temperature [heads, 1, 1]."""
    n, c, h, w = q.shape
    q = F.normalize(q.reshape(n, heads, c // heads, h * w), dim=-1)
    k = F.normalize(k.reshape(n, heads, c // heads, h * w), dim=-1)
    return (q @ k.transpose(-2, -1) * temperature).softmax(-1)


def apply_attention(a: torch.Tensor, v: torch.Tensor, heads: int) -> torch.Tensor:
    n, c, h, w = v.shape
    return (a @ v.reshape(n, heads, c // heads, h * w)).reshape(n, c, h, w)


class FeedForward(nn.Module):
    """Restormer's gated-Dconv FFN: project_out(GELU(x1) * x2), x1 and x2 the halves of a 1x1
    then 3x3 depthwise projection to 2 * hidden channels (exact, erf GELU)."""

    def __init__(self, channels: int, hidden: int):
        super().__init__()
        self.project_in = conv(channels, 2 * hidden, 1, bias=False)
        self.dwconv = conv(2 * hidden, 2 * hidden, 3, groups=2 * hidden, bias=False)
        self.project_out = conv(hidden, channels, 1, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x1, x2 = self.dwconv(self.project_in(x)).chunk(2, 1)
        return self.project_out(F.gelu(x1) * x2)
