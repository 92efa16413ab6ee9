"""What a camera does to its views. `effects`: what a second camera does to its view that the
first does not: another gain and gamma, sensor noise, defocus blur, JPEG compression, and a
rectification that is slightly off (a vertical offset of up to 1 px, a rotation of up to 0.1
degrees), applied to the right view only. `pair`: a consumer stereo camera's two views of a room
(indoor.py), grey or colour, auto-exposed, with vignetting and the noise of a dim room. The
ground truth stays the left view's, so the network learns to tolerate these, as it must on real
pairs. Each effect is drawn independently with its own probability."""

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


def blur(img01: np.ndarray, radius: float) -> np.ndarray:
    """Defocus: a Gaussian blur of `radius` px on a view in 0..1."""
    pil = Image.fromarray(np.clip(img01 * 255, 0, 255).astype(np.uint8)).filter(ImageFilter.GaussianBlur(radius))
    return np.asarray(pil, np.float32) / 255.0


def noise(rng, img01: np.ndarray, sigma_read: float, k_shot: float) -> np.ndarray:
    """Sensor noise on a view in 0..1: shot noise grows with the signal, read noise does not."""
    var = sigma_read**2 + k_shot * np.clip(img01, 0, 1) / 10
    return img01 + (rng.normal(0, 1, img01.shape) * np.sqrt(var)).astype(np.float32)


def jpeg(img01: np.ndarray, quality: int) -> np.ndarray:
    """A JPEG round trip at `quality` of a view in 0..1."""
    buf = io.BytesIO()
    Image.fromarray((np.clip(img01, 0, 1) * 255 + 0.5).astype(np.uint8)).save(buf, "JPEG", quality=quality)
    return np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB"), np.float32) / 255.0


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
        out = blur(out, rng.uniform(0.3, 1.2))
    if rng.random() < 0.6:
        out = noise(rng, out, rng.uniform(0, 0.02), rng.uniform(0, 0.02))
    out = np.clip(out, 0, 1)
    if rng.random() < 0.4:
        out = jpeg(out, int(rng.integers(30, 96)))
    return out * 255.0


GREY = np.array([0.299, 0.587, 0.114], np.float32)  # ITU-R BT.601 luma, as `phasor infer` reads grey


def vignetting(h: int, w: int, strength: float) -> np.ndarray:
    """1 - strength r^2, r the distance from the centre over the half-diagonal: [h, w, 1]."""
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xs - (w - 1) / 2) ** 2 + (ys - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2)
    return (1 - strength * r2)[..., None]


def pair(rng: np.random.Generator, left: np.ndarray, right: np.ndarray, grey_prob: float = 0.5, light=None):
    """A stereo camera's two views of a scene's radiance [h, w, 3] (0..255, brighter where a lamp
    or a window is). Auto-exposure brings the left view's mean to 70-150 grey levels, the same
    exposure for both views; the room's light (log-uniform 0.1 to 1 unless `light` is given) sets
    the sensor's gain 1 / light, which amplifies read noise (0.5-2 levels at gain 1) and shot noise:
    a dim room is noisy, not dark. Then per view a gain within 5%, a white balance within 3% per
    channel and vignetting up to 40% in the corners, clipping at white (lamps, windows), a grey
    sensor (BT.601 luma in all three channels) for both views with probability `grey_prob`,
    defocus, JPEG, and for the right view a rectification residual of up to 0.5 px and 0.05
    degrees. Returns both views in 0..255."""
    h, w = left.shape[:2]
    light = math.exp(rng.uniform(math.log(0.15), 0.0)) if light is None else light
    gain = 1.0 / light
    exposure = rng.uniform(70, 150) / max(float(np.mean(left)), 1.0)
    grey = rng.random() < grey_prob
    radius = rng.uniform(0.3, 1.0) if rng.random() < 0.3 else 0.0
    sigma_read = rng.uniform(0.002, 0.008) * gain
    k_shot = rng.uniform(0.0005, 0.0025) * gain
    quality = int(rng.integers(40, 96)) if rng.random() < 0.4 else 0
    out = []
    for k, view in enumerate((left, right)):
        v = view.astype(np.float32) * (exposure / 255.0) * rng.uniform(0.95, 1.05)
        v = v * rng.uniform(0.97, 1.03, 3).astype(np.float32) * vignetting(h, w, rng.uniform(0, 0.4))
        v = np.clip(v, 0, 1)
        if grey:
            v = np.repeat((v @ GREY)[..., None], 3, axis=2)
        if k == 1 and rng.random() < 0.5:
            v = shift_and_rotate(v, rng.uniform(-0.5, 0.5), rng.uniform(-0.05, 0.05))
        if radius:
            v = blur(v, radius)
        v = np.clip(noise(rng, v, sigma_read, k_shot), 0, 1)
        if grey:  # one sensor value per pixel, noise included
            v = np.repeat(v[..., :1], 3, axis=2)
        if quality:
            v = jpeg(v, quality)
        out.append(v * 255.0)
    return out[0], out[1]
