"""Procedural stereo scenes drawn on the fly, for machines with no dataset.

A scene is a background slanted plane and a few layered objects (ellipses, rectangles and
triangles, each on its own slanted plane, nearer than what is behind it), each carrying a
texture with natural-image statistics: 1/f^a noise (a in [1.5, 2.5], the power law of natural
images) with a random colour mix, plus a few hard-edged strokes. Every surface is Lambertian, so
a surface point has one colour in both views.

Disparity of object i is the plane d_i(x, y) = a_i + b_i x + c_i y in the left view. The left
image at (x, y) shows the nearest object (largest disparity) covering (x, y). The right image at
(x', y) shows the nearest object whose surface reaches x': the left point x_i = (x' + a_i +
c_i y) / (1 - b_i) solves x_i - d_i(x_i, y) = x', and the object covers x' when it covers
(x_i, y). Both are exact, so occlusions come out right; the ground truth is the left disparity
of the visible surface, defined at every pixel.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F


def pink_noise(n: int, h: int, w: int, generator: torch.Generator, device) -> torch.Tensor:
    """[n, 3, h, w] in [0, 1]: 1/f^a noise per channel, mixed by a random colour matrix."""
    fy = torch.fft.fftfreq(h, device=device).view(-1, 1)
    fx = torch.fft.rfftfreq(w, device=device).view(1, -1)
    f = torch.sqrt(fx**2 + fy**2).clamp_min(1.0 / max(h, w))
    alpha = 1.5 + torch.rand(n, 1, 1, 1, generator=generator, device=device)
    amp = f.pow(-alpha / 2)
    phase = torch.rand(n, 3, h, w // 2 + 1, generator=generator, device=device) * 2 * math.pi
    spec = amp * torch.polar(torch.ones_like(phase), phase)
    x = torch.fft.irfft2(spec, s=(h, w))
    x = (x - x.mean((2, 3), keepdim=True)) / x.std((2, 3), keepdim=True).clamp_min(1e-6)
    mix = torch.rand(n, 3, 3, generator=generator, device=device) * 2 - 1
    mix = mix + torch.eye(3, device=device) * 2
    x = torch.einsum("nij,njhw->nihw", mix / mix.abs().sum(2, keepdim=True), x)
    base = torch.rand(n, 3, 1, 1, generator=generator, device=device)
    contrast = 0.08 + 0.25 * torch.rand(n, 1, 1, 1, generator=generator, device=device)
    return (base + contrast * x).clamp(0, 1)


def add_strokes(tex: torch.Tensor, generator: torch.Generator, count: int = 3) -> torch.Tensor:
    """Hard-edged bands of a random colour: the step edges natural images have."""
    n, _, h, w = tex.shape
    dev = tex.device
    ys = torch.arange(h, device=dev).view(1, h, 1).float()
    xs = torch.arange(w, device=dev).view(1, 1, w).float()
    for _ in range(count):
        theta = torch.rand(n, 1, 1, generator=generator, device=dev) * math.pi
        offset = torch.rand(n, 1, 1, generator=generator, device=dev) * (h + w)
        width = 1 + torch.rand(n, 1, 1, generator=generator, device=dev) * 6
        dist = (xs * torch.cos(theta) + ys * torch.sin(theta) - offset + h).abs()
        band = (dist % (h + w) < width).unsqueeze(1).float()
        colour = torch.rand(n, 3, 1, 1, generator=generator, device=dev)
        tex = tex * (1 - band) + colour * band
    return tex


def _uniform(shape, lo, hi, g, dev):
    return lo + (hi - lo) * torch.rand(shape, generator=g, device=dev)


def scenes(
    n: int, h: int, w: int, max_disp: float, generator: torch.Generator, device="cpu", objects: int = 5
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """n scenes of h x w: left and right [n, 3, h, w] in 0..255, left disparity [n, 1, h, w]
    covering about [0, max_disp]."""
    dev, g = device, generator
    margin = int(math.ceil(max_disp)) + 8
    tw = w + 2 * margin  # textures extend beyond the view so slanted surfaces never run out
    ys = torch.arange(h, device=dev, dtype=torch.float32).view(1, h, 1)
    xs = torch.arange(w, device=dev, dtype=torch.float32).view(1, 1, w)
    layers = objects + 1
    # planes: the background spans the low disparities, objects are nearer (higher) in layer order
    near = torch.sort(_uniform((n, layers), 0.0, 1.0, g, dev), dim=1).values
    centre = near * max_disp * 0.9
    slope_x = _uniform((n, layers), -0.15, 0.15, g, dev) * (max_disp / w)
    slope_y = _uniform((n, layers), -0.3, 0.3, g, dev) * (max_disp / h)
    a = centre - slope_x * (w / 2) - slope_y * (h / 2)
    textures = add_strokes(pink_noise(n * layers, h, tw, g, dev), g).view(n, layers, 3, h, tw)
    # shapes in left-view coordinates: kind 0 ellipse, 1 rectangle, 2 triangle (half-plane cut)
    kind = torch.randint(0, 3, (n, layers), generator=g, device=dev)
    cx, cy = _uniform((n, layers), 0, w, g, dev), _uniform((n, layers), 0, h, g, dev)
    rx = _uniform((n, layers), 0.08, 0.35, g, dev) * w
    ry = _uniform((n, layers), 0.1, 0.45, g, dev) * h
    cut = _uniform((n, layers), 0, 2 * math.pi, g, dev)

    def covers(i, x):  # x: [n, h, w] left-view x of layer i; y is the row
        if i == 0:
            return torch.ones_like(x, dtype=torch.bool)
        dx = (x - cx[:, i, None, None]) / rx[:, i, None, None]
        dy = (ys - cy[:, i, None, None]) / ry[:, i, None, None]
        ellipse = dx**2 + dy**2 <= 1
        rect = (dx.abs() <= 1) & (dy.abs() <= 1)
        tri = rect & (dx * torch.cos(cut[:, i, None, None]) + dy * torch.sin(cut[:, i, None, None]) <= 0.3)
        k = kind[:, i, None, None]
        return torch.where(k == 0, ellipse, torch.where(k == 1, rect, tri))

    def plane(i, x):
        return a[:, i, None, None] + slope_x[:, i, None, None] * x + slope_y[:, i, None, None] * ys

    def sample(i, x):  # texture of layer i at left-view (x, y)
        gx = (x + margin + 0.5) / tw * 2 - 1
        gy = (ys.expand_as(x) + 0.5) / h * 2 - 1
        grid = torch.stack([gx, gy], -1)
        return F.grid_sample(textures[:, i], grid, mode="bilinear", padding_mode="border", align_corners=False)

    left = torch.zeros(n, 3, h, w, device=dev)
    right = torch.zeros_like(left)
    disp = torch.zeros(n, 1, h, w, device=dev)
    best_l = torch.full((n, h, w), -1e9, device=dev)
    best_r = torch.full((n, h, w), -1e9, device=dev)
    xl = xs.expand(n, h, w)
    for i in range(layers):
        d_l = plane(i, xl)
        vis_l = covers(i, xl) & (d_l > best_l)
        best_l = torch.where(vis_l, d_l, best_l)
        left = torch.where(vis_l.unsqueeze(1), sample(i, xl), left)
        disp = torch.where(vis_l.unsqueeze(1), d_l.unsqueeze(1), disp)
        # the left x of layer i seen at right x'
        xi = (xs + a[:, i, None, None] + slope_y[:, i, None, None] * ys) / (1 - slope_x[:, i, None, None])
        d_r = plane(i, xi)
        vis_r = covers(i, xi) & (d_r > best_r)
        best_r = torch.where(vis_r, d_r, best_r)
        right = torch.where(vis_r.unsqueeze(1), sample(i, xi), right)
    return left * 255, right * 255, disp.clamp_min(0)
