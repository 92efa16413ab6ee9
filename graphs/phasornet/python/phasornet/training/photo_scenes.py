"""Stereo scenes made from photographs, rendered exactly by render.py.

Two kinds, each drawn on a canvas in left-view coordinates:

- `layered`: a back wall and, half the time, a ground plane whose disparity grows strongly toward
  the bottom; then 3 to 8 objects in front, each on its own plane (a third of them gently
  curved). An object is a region cut from a photo along the photo's own segments (with its
  texture), a random shape (ellipse, rectangle, triangle) carrying a photo, or a thin structure:
  bars, wires, or a cluster of leaves.
- `warp`: one photo is the left view. Its segments (Felzenszwalb's) each get a plane, on top of a
  global slant, so depth edges fall on image edges (after Watson et al., "Learning Stereo from
  Single Images", ECCV 2020, with planes standing in for a monocular depth network). The right
  view is the photo warped with a z-buffer; the disocclusions are filled from another photo,
  colour-matched to the pixels around them.

Disparities have a long tail: each scene's largest disparity is log-uniform in
[MIN_SCENE_DISP, max_disp], so a model trained on them sees large disparities in every range.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from ..sizes import parse_size
from . import camera, photos
from .datasets import write_pfm
from .files import atomic_write_bytes, atomic_write_png
from .render import Layer, Views, render

MIN_SCENE_DISP = 4.0
KINDS = ("layered", "warp")
MAX_SLOPE = 0.35  # |dd/dx| of any surface stays below this: render.py's Newton steps need < 1


def _loguniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def photo_crop(rng: np.random.Generator, photo: photos.Photo, h: int, cw: int, scale=(0.5, 1.3)):
    """A random h x cw crop of the photo, scaled by a random factor (more where the photo is too
    small), maybe mirrored: the texture [h, cw, 3] and its segments [h, cw]."""
    ph, pw = photo.image.shape[:2]
    s = max(rng.uniform(*scale), (h + 1) / ph, (cw + 1) / pw)
    size = (max(cw, int(math.ceil(pw * s))), max(h, int(math.ceil(ph * s))))
    img = np.asarray(Image.fromarray(photo.image.astype(np.uint8)).resize(size, Image.Resampling.BILINEAR), np.float32)
    seg = np.asarray(Image.fromarray(photo.segments.astype(np.int32)).resize(size, Image.Resampling.NEAREST))
    y0 = int(rng.integers(0, size[1] - h + 1))
    x0 = int(rng.integers(0, size[0] - cw + 1))
    img, seg = img[y0 : y0 + h, x0 : x0 + cw], seg[y0 : y0 + h, x0 : x0 + cw]
    if rng.random() < 0.5:
        img, seg = img[:, ::-1], seg[:, ::-1]
    return np.ascontiguousarray(img), np.ascontiguousarray(seg)


def _plane(rng, h, w, centre, slope_scale):
    """a, b, c of a plane with disparity `centre` at the view's centre and random slants."""
    b = float(np.clip(rng.uniform(-1, 1) * slope_scale / w, -MAX_SLOPE, MAX_SLOPE))
    c = rng.uniform(-1, 1) * slope_scale / h
    return centre - b * w / 2 - c * h / 2, b, c


def _curve(rng, layer: Layer, h: int, w: int, centre: float) -> None:
    """Gives the layer a gentle bowl or dome: at most 15% of its centre disparity at the view's
    corners, with the slope bound kept."""
    layer.x0, layer.y0 = rng.uniform(0, w), rng.uniform(0, h)
    reach = (w**2 + h**2) / 4
    q = rng.uniform(-0.15, 0.15) * max(centre, 1.0) / reach
    # the slope b + 2q(x - x0) over x in [0, canvas] stays under MAX_SLOPE
    q_max = max(MAX_SLOPE - abs(layer.b), 0.0) / (2 * 2 * w)
    layer.q = float(np.clip(q, -q_max, q_max))


def _not_below_zero(layer: Layer, h: int, cw: int) -> Layer:
    """Lifts the layer so its disparity is at least 0 on the canvas (the extremes of a plane with
    curvature are at the corners or the curvature's centre)."""
    xs = np.array([0.0, cw - 1.0, 0.0, cw - 1.0, np.clip(layer.x0, 0, cw - 1)])
    ys = np.array([0.0, 0.0, h - 1.0, h - 1.0, np.clip(layer.y0, 0, h - 1)])
    low = float(layer.disparity(xs, ys).min())
    if low < 1e-3:  # 1e-3, not 0: rounding must not push a pixel below 0
        layer.a += 1e-3 - low
    return layer


def _shape_mask(rng, h, cw, w) -> np.ndarray:
    ys, xs = np.mgrid[0:h, 0:cw].astype(np.float32)
    cx, cy = rng.uniform(0, w), rng.uniform(0, h)
    rx, ry = rng.uniform(0.06, 0.3) * w, rng.uniform(0.08, 0.4) * h
    dx, dy = (xs - cx) / rx, (ys - cy) / ry
    kind = rng.integers(0, 3)
    if kind == 0:
        return dx**2 + dy**2 <= 1
    rect = (np.abs(dx) <= 1) & (np.abs(dy) <= 1)
    if kind == 1:
        return rect
    t = rng.uniform(0, 2 * math.pi)
    return rect & (dx * math.cos(t) + dy * math.sin(t) <= 0.3)


def _thin_mask(rng, h, cw, w) -> np.ndarray:
    """Bars, wires or leaves: the thin structures matching networks blur away."""
    ys, xs = np.mgrid[0:h, 0:cw].astype(np.float32)
    kind = rng.integers(0, 3)
    mask = np.zeros((h, cw), bool)
    if kind == 0:  # straight bars, 2 to 10 px wide, parallel-ish like a fence or railing
        theta = rng.uniform(0, math.pi)
        for _ in range(int(rng.integers(1, 5))):
            t = theta + rng.normal(0, 0.05)
            off = rng.uniform(-0.5, 0.5) * (h + w) + (w * math.cos(t) + h * math.sin(t)) / 2
            mask |= np.abs(xs * math.cos(t) + ys * math.sin(t) - off) < rng.uniform(1, 5)
    elif kind == 1:  # wires: 1 to 3 px, sagging curves across the view
        for _ in range(int(rng.integers(1, 4))):
            y_mid, sag = rng.uniform(0, h), rng.uniform(-0.3, 0.3) * h
            curve = y_mid + sag * ((xs - w / 2) / (w / 2)) ** 2
            mask |= np.abs(ys - curve) < rng.uniform(0.5, 1.5)
    else:  # leaves: a cluster of small rotated ellipses
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        spread = rng.uniform(0.05, 0.2) * min(h, w) + 4
        for _ in range(int(rng.integers(5, 25))):
            lx, ly = cx + rng.normal(0, spread), cy + rng.normal(0, spread)
            a, b = rng.uniform(3, 12), rng.uniform(1.5, 5)
            t = rng.uniform(0, math.pi)
            u = (xs - lx) * math.cos(t) + (ys - ly) * math.sin(t)
            v = -(xs - lx) * math.sin(t) + (ys - ly) * math.cos(t)
            mask |= (u / a) ** 2 + (v / b) ** 2 <= 1
    return mask


def _grow(mask: np.ndarray) -> np.ndarray:
    """The mask and its 4-neighbours."""
    out = mask.copy()
    out[1:] |= mask[:-1]
    out[:-1] |= mask[1:]
    out[:, 1:] |= mask[:, :-1]
    out[:, :-1] |= mask[:, 1:]
    return out


def _segment_mask(rng, seg: np.ndarray, w: int) -> np.ndarray:
    """A photo region along the photo's own segments: one segment that lies in the view, grown
    by up to three that touch it."""
    h = seg.shape[0]
    labels, counts = np.unique(seg[:, :w], return_counts=True)
    fit = labels[(counts > 0.005 * h * w) & (counts < 0.3 * h * w)]
    if fit.size == 0:
        fit = labels
    chosen = {int(rng.choice(fit))}
    for _ in range(int(rng.integers(0, 4))):
        region = np.isin(seg, list(chosen))
        touching = np.unique(seg[_grow(region) & ~region])
        if touching.size == 0:
            break
        chosen.add(int(rng.choice(touching)))
    return np.isin(seg, list(chosen))


def layered(rng, pool: list[photos.Photo], h: int, w: int, max_disp: float) -> Views:
    top = _loguniform(rng, MIN_SCENE_DISP, max_disp)
    cw = w + int(math.ceil(top)) + 4
    far = top * rng.uniform(0.0, 0.4)
    pick = lambda: pool[int(rng.integers(len(pool)))]  # noqa: E731
    tex, _ = photo_crop(rng, pick(), h, cw)
    a, b, c = _plane(rng, h, w, far, 0.1 * top)
    layers = [_not_below_zero(Layer(np.ones((h, cw), bool), tex, a, b, c), h, cw)]
    if rng.random() < 0.5:  # a ground plane: disparity from the horizon's down to near the top
        horizon = rng.uniform(0.2, 0.7) * h
        near = far + (top - far) * rng.uniform(0.5, 1.0)
        ground_c = (near - far) / (h - horizon)
        ys = np.arange(h)[:, None]
        mask = np.broadcast_to(ys > horizon, (h, cw)).copy()
        tex, _ = photo_crop(rng, pick(), h, cw)
        layers.append(Layer(mask, tex, far - ground_c * horizon + 1e-3, 0.0, ground_c))
    depths = np.sort(rng.uniform(far, top, int(rng.integers(3, 9))))
    for centre in depths:
        kind = rng.random()
        tex, seg = photo_crop(rng, pick(), h, cw)
        if kind < 0.35:
            mask = _segment_mask(rng, seg, w)
        elif kind < 0.7:
            mask = _shape_mask(rng, h, cw, w)
        else:
            mask = _thin_mask(rng, h, cw, w)
        layer = Layer(mask, tex, *_plane(rng, h, w, centre, 0.15 * centre))
        if rng.random() < 0.33:
            _curve(rng, layer, h, w, centre)
        layers.append(_not_below_zero(layer, h, cw))
    views = render(layers, w)
    # every layer starts with a wall behind it, so no right pixel is a hole; keep it so
    assert not views.hole.any()
    return views


def warp(rng, pool: list[photos.Photo], h: int, w: int, max_disp: float) -> Views:
    top = _loguniform(rng, MIN_SCENE_DISP, max_disp)
    cw = w + int(math.ceil(top)) + 4
    photo = pool[int(rng.integers(len(pool)))]
    tex, seg = photo_crop(rng, photo, h, cw)
    # the global surface: a ground-like vertical gradient or a tilt, plus low-frequency waves
    far = top * rng.uniform(0.0, 0.5)
    span = top - far
    ys, xs = np.mgrid[0:h, 0:cw].astype(np.float64)
    if rng.random() < 0.6:
        field = span * rng.uniform(0.2, 0.8) * ys / h + span * rng.uniform(-0.1, 0.1) * xs / w
    else:
        field = span * (rng.uniform(-0.3, 0.3) * ys / h + rng.uniform(-0.3, 0.3) * xs / w)
    for _ in range(3):
        k = rng.uniform(0.5, 2.5, 2) * 2 * math.pi / np.array([h, w])
        field += span * rng.uniform(0, 0.15) * np.cos(k[0] * ys + k[1] * xs + rng.uniform(0, 2 * math.pi))
    field = far + (field - field.min()) / max(np.ptp(field), 1e-6) * span  # spans [far, top] exactly
    layers = []
    for label in np.unique(seg):
        mask = seg == label
        # each segment is the least-squares plane of the surface over its pixels, so depth steps
        # only where the surface bends at a segment's edge; a quarter of them stand out nearer
        py, px = ys[mask], xs[mask]
        design = np.stack([np.ones_like(px), px, py], 1)
        (a, b, c), *_ = np.linalg.lstsq(design, field[mask], rcond=None)
        b = float(np.clip(b, -MAX_SLOPE, MAX_SLOPE))
        if rng.random() < 0.25:
            a += span * rng.uniform(0, 0.6) ** 2
        layers.append(Layer(mask, tex, float(a), b, float(c)))
    views = render(layers, w)
    lo, hi = float(views.disparity.min()), float(views.disparity.max())
    if lo < 0 or hi > top:  # slants and lifts may leave [0, top]: map the range back in
        new_lo = max(lo, 1e-3)  # not 0: rounding must not push a pixel below it
        k = (min(hi, top) - new_lo) / max(hi - lo, 1e-6)  # <= 1: slopes only shrink
        for layer in layers:  # an affine map of every plane: the scene stays exact
            layer.a, layer.b, layer.c = k * layer.a + new_lo - k * lo, k * layer.b, k * layer.c
        views = render(layers, w)
    fill_holes(rng, views, pool)
    return views


def fill_holes(rng, views: Views, pool: list[photos.Photo]) -> None:
    """Disocclusions take another photo's texture, matched per channel in mean and spread to
    the right-view pixels within 8 px of the holes."""
    hole = views.hole
    if not hole.any():
        return
    h, w = hole.shape
    other, _ = photo_crop(rng, pool[int(rng.integers(len(pool)))], h, w)
    near = hole
    for _ in range(8):
        near = _grow(near)
    ring = near & ~hole
    if ring.sum() < 16:
        ring = ~hole
    ref, src = views.right[ring], other[hole]
    matched = (src - src.mean(0)) / (src.std(0) + 1e-3) * ref.std(0) + ref.mean(0)
    views.right[hole] = np.clip(matched, 0, 255)


def scene(rng, pool, h, w, max_disp, kind=None) -> Views:
    kind = kind or KINDS[int(rng.integers(len(KINDS)))]
    return (layered if kind == "layered" else warp)(rng, pool, h, w, max_disp)


def write_sets(out: Path, label: dict, scenes, extra_sets: tuple[str, ...] = ()) -> None:
    """Scenes in `phasor eval --dataset middlebury`'s layout, all or nothing: each item of
    `scenes` is (left, right, disparity, masks), masks a dict from a set's name to its uint8
    `mask0nocc.png` (255 kept). The first set, `out`, holds every scene; each name in
    `extra_sets` is a sibling folder `out.NAME` with the same views and truth and that set's mask.
    The finished folders replace old ones of the same names, and a failed run leaves none."""
    final = Path(out)
    final.parent.mkdir(parents=True, exist_ok=True)
    names = ("",) + tuple(f".{n}" for n in extra_sets)
    staging = Path(tempfile.mkdtemp(prefix=f".{final.name}-", dir=final.parent))
    try:
        folders = {n: staging / (n or "main") for n in names}
        count = 0
        for i, (left, right, disparity, masks) in enumerate(scenes):
            for n, root in folders.items():
                d = root / f"scene_{i:03d}"
                d.mkdir(parents=True, exist_ok=True)
                for name, img in (("im0.png", left), ("im1.png", right)):
                    atomic_write_png(d / name, np.clip(np.rint(img), 0, 255).astype(np.uint8))
                write_pfm(d / "disp0GT.pfm", disparity)
                mask = masks.get(n.lstrip(".") or "main")
                if mask is not None:
                    atomic_write_png(d / "mask0nocc.png", mask)
            count += 1
        for n, root in folders.items():
            tagged = dict(label, count=count, set=n.lstrip(".") or "all")
            atomic_write_bytes(root / "scenes.json", (json.dumps(tagged, indent=1) + "\n").encode())
        for n, root in folders.items():
            dest = final.with_name(final.name + n)
            if dest.exists():
                shutil.rmtree(dest)
            root.rename(dest)
    except BaseException:  # a failed or interrupted run leaves nothing behind
        shutil.rmtree(staging, ignore_errors=True)
        raise
    shutil.rmtree(staging, ignore_errors=True)


def write(
    out: Path, photo_root: Path, split: str, count: int, h: int, w: int, max_disp: float, seed: int, effects: bool
) -> None:
    """count scenes in `phasor eval --dataset middlebury`'s layout: scene_NNN/{im0,im1}.png and
    disp0GT.pfm, half of each kind, with camera effects on the right view when asked."""
    pool = photos.load(photo_root, split)
    rng = np.random.default_rng(seed)

    def scenes():
        for i in range(count):
            v = scene(rng, pool, h, w, max_disp, KINDS[i % len(KINDS)])
            yield v.left, camera.effects(rng, v.right) if effects else v.right, v.disparity, {}

    label = {
        "made_by": "phasornet.training.photo_scenes write",
        "photos": split,
        "size": [h, w],
        "max_disp": max_disp,
        "seed": seed,
        "camera_effects": effects,
    }
    write_sets(out, label, scenes())


def writer_parser(prog: str, doc: str, help: str, size: str, seed: int):
    """The `write` command line that photo_scenes and indoor share: the parser and its subcommand."""
    p = argparse.ArgumentParser(prog=prog, description=doc.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    wr = sub.add_parser("write", help=help)
    wr.add_argument("out", type=Path)
    wr.add_argument("--photos", type=Path, required=True, help="a folder from scripts/fetch_data.sh")
    wr.add_argument("--split", choices=photos.SPLITS, default="heldout")
    wr.add_argument("--count", type=int, default=40)
    wr.add_argument("--size", default=size, help="HxW")
    wr.add_argument("--seed", type=int, default=seed)
    wr.add_argument("--no-camera-effects", action="store_true")
    return p, wr


def writer_size(p, a, least: tuple[int, int]) -> tuple[int, int]:
    """--size as (h, w), each side from `least` to 4096, and --count from 1 to 10000; else the
    parser's usage error."""
    try:
        h, w = parse_size(a.size, least, (4096, 4096))
    except ValueError as e:
        p.error(f"--size {e}")
    if not 1 <= a.count <= 10000:
        p.error(f"--count {a.count}: 1 to 10000")
    return h, w


def run_writer(name: str, write_all, done: str) -> int:
    """Runs a writer: a one-line error naming the file on failure (exit 1), else `done`."""
    try:
        write_all()
    except (photos.PhotoError, OSError) as e:
        print(f"{name}: {e}", file=sys.stderr)
        return 1
    print(f"{name}: {done}")
    return 0


def main(argv=None) -> int:
    p, wr = writer_parser(
        "python -m phasornet.training.photo_scenes",
        __doc__,
        "write scenes in the middlebury layout (a validation set)",
        "256x512",
        2027,
    )
    wr.add_argument("--max-disp", type=float, default=120.0)
    a = p.parse_args(argv)
    h, w = writer_size(p, a, (16, 16))
    if not (MIN_SCENE_DISP < a.max_disp < w):
        p.error(f"--max-disp {a.max_disp}: above {MIN_SCENE_DISP} and below the width {w}")
    effects = not a.no_camera_effects
    return run_writer(
        "photo_scenes",
        lambda: write(a.out, a.photos, a.split, a.count, h, w, a.max_disp, a.seed, effects),
        f"wrote {a.count} scenes to {a.out}",
    )


if __name__ == "__main__":
    raise SystemExit(main())
