"""What a second camera does to its view that the first does not: another gain and gamma,
sensor noise, defocus blur, JPEG compression, and a rectification that is slightly off (a
vertical offset of up to 1 px, a rotation of up to 0.1 degrees). Applied to the right view only;
the ground truth stays the left view's, so the network learns to tolerate these, as it must on
real pairs. Each effect is drawn independently with its own probability."""

from __future__ import annotations

import io
import math

import numpy as np
from PIL import Image, ImageFilter

MAX_OFFSET_PX = 1.0
MAX_ROTATION_DEG = 0.1


def shift_and_rotate(img: np.ndarray, dy: float, degrees: float) -> np.ndarray:
    """img [h, w, 3] resampled bilinearly at a vertical offset of dy px and rotated by `degrees`
    about its centre (positive: counter-clockwise); edges are extended."""
    h, w = img.shape[:2]
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    t = math.radians(degrees)
    cx, cy = (w - 1) / 2, (h - 1) / 2
    sx = cx + (xs - cx) * math.cos(t) - (ys - cy) * math.sin(t)
    sy = cy + (xs - cx) * math.sin(t) + (ys - cy) * math.cos(t) - dy
    sx, sy = np.clip(sx, 0, w - 1), np.clip(sy, 0, h - 1)
    x0, y0 = np.minimum(np.floor(sx).astype(int), w - 2), np.minimum(np.floor(sy).astype(int), h - 2)
    fx, fy = (sx - x0)[..., None], (sy - y0)[..., None]
    top = img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx
    bottom = img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
    return (top * (1 - fy) + bottom * fy).astype(np.float32)


def effects(rng: np.random.Generator, img: np.ndarray) -> np.ndarray:
    """One camera's view [h, w, 3] in 0..255 with a random draw of the effects."""
    out = img.astype(np.float32) / 255.0
    if rng.random() < 0.8:  # gain and gamma, per channel a little (white balance)
        gain = rng.uniform(0.7, 1.3) * rng.uniform(0.95, 1.05, 3)
        out = np.clip(out * gain, 0, 1) ** rng.uniform(0.75, 1.33)
    if rng.random() < 0.5:
        dy = rng.uniform(-MAX_OFFSET_PX, MAX_OFFSET_PX)
        rot = rng.uniform(-MAX_ROTATION_DEG, MAX_ROTATION_DEG)
        out = shift_and_rotate(out, dy, rot)
    if rng.random() < 0.3:
        radius = rng.uniform(0.3, 1.2)
        pil = Image.fromarray(np.clip(out * 255, 0, 255).astype(np.uint8)).filter(ImageFilter.GaussianBlur(radius))
        out = np.asarray(pil, np.float32) / 255.0
    if rng.random() < 0.6:  # shot noise grows with the signal, read noise does not
        sigma_read, k_shot = rng.uniform(0, 0.02), rng.uniform(0, 0.02)
        noise = rng.normal(0, 1, out.shape) * np.sqrt(sigma_read**2 + k_shot * np.clip(out, 0, 1) / 10)
        out = out + noise.astype(np.float32)
    out = np.clip(out, 0, 1)
    if rng.random() < 0.4:
        buf = io.BytesIO()
        Image.fromarray((out * 255 + 0.5).astype(np.uint8)).save(buf, "JPEG", quality=int(rng.integers(30, 96)))
        out = np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB"), np.float32) / 255.0
    return out * 255.0
