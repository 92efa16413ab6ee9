"""Cross-dimensional gated attention (graphs/phasornet/src/cdga.rs, eq. 11) and ODConv (CDC3,
eq. 12)."""

from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from .layers import conv


class ODConv(nn.Module):
    """A 3x3 omni-dimensional dynamic conv: from the pooled input, fc -> BatchNorm -> ReLU gives
    kernel (softmax over the K candidates), filter, channel and spatial (sigmoid) attention. The
    per-sample weight sum_k a_k * spatial * W_k convolves the channel-attended input (a grouped
    conv with one group per sample); the output is scaled by the filter attention."""

    def __init__(self, cin: int, cout: int, kernels: int):
        super().__init__()
        hidden = max(int(cin * 0.0625), 16)
        self.kernels = kernels
        self.fc = conv(cin, hidden, 1, bias=False)
        self.bn = nn.BatchNorm2d(hidden)
        self.channel_fc = conv(hidden, cin, 1)
        self.filter_fc = conv(hidden, cout, 1)
        self.spatial_fc = conv(hidden, 9, 1)
        self.kernel_fc = conv(hidden, kernels, 1)
        self.weight = nn.Parameter(torch.empty(kernels, cout, cin, 3, 3))
        for w in self.weight:
            nn.init.kaiming_uniform_(w, a=math.sqrt(5))  # nn.Conv2d's default, per candidate

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, cin, h, w = x.shape
        a = F.relu(self.bn(self.fc(x.mean((2, 3), keepdim=True))))
        channel = torch.sigmoid(self.channel_fc(a))
        filt = torch.sigmoid(self.filter_fc(a))
        spatial = torch.sigmoid(self.spatial_fc(a)).view(n, 1, 1, 1, 3, 3)
        kernel = self.kernel_fc(a).view(n, self.kernels, 1, 1, 1, 1).softmax(1)
        weight = (kernel * spatial * self.weight.unsqueeze(0)).sum(1)  # [N, Cout, Cin, 3, 3]
        y = F.conv2d((x * channel).reshape(1, n * cin, h, w), weight.flatten(0, 1), padding=1, groups=n)
        return y.view(n, -1, h, w) * filt


class CDGA(nn.Module):
    """Z = C3(a) * GELU(CDC3(a)), gating the encoder output of the same resolution."""

    def __init__(self, channels: int, kernels: int):
        super().__init__()
        self.conv = conv(channels, channels, 3)
        self.odconv = ODConv(channels, channels, kernels)

    def forward(self, a):
        return self.conv(a) * F.gelu(self.odconv(a))
