"""The two operators the ONNX export carries as `ai.phasornet` custom ops, in plain PyTorch.

Their contracts are in custom_ops/kernels/src (phase_only.rs, wavelet.rs); these are the same
maths, differentiable.
"""

from __future__ import annotations

import functools

import pywt
import torch
import torch.nn.functional as F


def phase_only(x: torch.Tensor, eps: float = 1e-5) -> torch.Tensor:
    """phi(x) = Re(IFFT2(F / (|F| + eps))), F = FFT2(x) over the last two axes (eq. 2)."""
    f = torch.fft.fft2(x)
    return torch.fft.ifft2(f / (f.abs() + eps)).real


@functools.cache
def _filters(wavelet: str) -> tuple[list[float], list[float], list[float], list[float]]:
    w = pywt.Wavelet(wavelet)
    return w.dec_lo, w.dec_hi, w.rec_lo, w.rec_hi


def _bank(pairs, like: torch.Tensor) -> torch.Tensor:
    """[4, L, L] outer products of (along H, along W) filter pairs."""
    return torch.stack([torch.outer(torch.tensor(a), torch.tensor(b)) for a, b in pairs]).to(like)


def dwt2(x: torch.Tensor, wavelet: str = "db3") -> tuple[torch.Tensor, ...]:
    """One level of `pywt.dwt2(x, wavelet, mode="zero", axes=(-2, -1))` as (LL, LH, HL, HH).

    Per axis `y[k] = sum_j dec[j] x[2k+1-j]`, x zero outside: a stride-2 correlation with the
    reversed filter over x padded by L-2 before and L-1 after, giving floor((n+L-1)/2) values.
    LH is high-pass along H and low-pass along W (PyWavelets' cH).
    """
    lo, hi, _, _ = _filters(wavelet)
    lo, hi = lo[::-1], hi[::-1]
    n, c, h, w = x.shape
    size = len(lo)
    bank = _bank([(lo, lo), (hi, lo), (lo, hi), (hi, hi)], x)
    weight = bank.repeat(c, 1, 1).unsqueeze(1)  # [4C, 1, L, L]: channel-major, band-minor
    padded = F.pad(x, (size - 2, size - 1, size - 2, size - 1))
    y = F.conv2d(padded, weight, stride=2, groups=c)
    return y.view(n, c, 4, *y.shape[-2:]).unbind(2)


def idwt2(bands: tuple[torch.Tensor, ...], wavelet: str = "db3") -> torch.Tensor:
    """`pywt.idwt2((LL, (LH, HL, HH)), wavelet, mode="zero", axes=(-2, -1))`.

    Per axis `x[i] = sum_k c[k] rec[i+L-2-2k]`: a stride-2 transposed conv with the rec filter,
    cropped by L-2 on each side, giving 2n-L+2 values.
    """
    _, _, lo, hi = _filters(wavelet)
    ll = bands[0]
    n, c, h, w = ll.shape
    size = len(lo)
    bank = _bank([(lo, lo), (hi, lo), (lo, hi), (hi, hi)], ll)
    weight = bank.repeat(c, 1, 1).unsqueeze(1)  # [4C, 1, L, L], 4 inputs per output channel
    stacked = torch.stack(bands, 2).reshape(n, 4 * c, h, w)
    return F.conv_transpose2d(stacked, weight, stride=2, padding=size - 2, groups=c)
