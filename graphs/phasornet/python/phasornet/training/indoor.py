"""Indoor-camera scenes: what a consumer stereo camera sees in a room, rendered exactly by
render.py.

A room is a back wall, side walls meeting it at vertical creases, a floor and sometimes a ceiling,
all planes in disparity (a 3-D plane's disparity is affine in the image), with every mask full: a
ray from inside a convex room leaves it through the nearest plane, which is the one render.py
shows, so the creases fall where two planes meet. In front of it stand 2 to 6 objects: boxes
(with a side face across a crease), doors on the wall, a desk top, dark furniture (a black chair
or monitor), a window with blinds (over-exposed behind its slats), bars (a banister), a poster
(a training photo), and a hand with fingers near the camera.

Surfaces have little or no texture (a flat albedo with a grain of 0 to 3 grey levels), lit with
smooth shading from a light in the room and soft shadows under the objects: all of that is the
surface's own appearance, the same in both views. Specular highlights are not: each sits where
the light's mirror image lies, behind the surface, so it moves by less than the surface does.
The ground truth stays the surface's.

Disparities are a short-baseline camera's at VGA (f B of about 34 px m): a far wall at 5-10 px,
a hand at 80-150 px, times `scale` for a crop of another width. A near room (`near`) is the
camera a step from its walls, or a wider baseline: the back wall at 20-110 px and the objects in
front of it up to 190 px, as in a room the width of a desk. Camera effects on both views (a
grey sensor, gain, noise, vignetting, blur, JPEG, a rectification residual) are camera.py's
`pair`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PIL import Image, ImageFilter

from . import camera, photos
from .photo_scenes import MAX_SLOPE, photo_crop, run_writer, write_sets, writer_parser, writer_size
from .render import Layer, Views, render

VGA_WIDTH = 640
FAR_WALL = (5.0, 10.0)  # px at VGA: 3.4 to 6.8 m
HAND = (80.0, 150.0)  # px at VGA: 0.23 to 0.42 m
# a near room at VGA: the back wall at 0.3 to 1.7 m, the nearest object at 0.18 m
NEAR_WALL = (20.0, 110.0)
NEAR_TOP = 190.0
OBJECTS = ("box", "door", "desk", "dark", "window", "bars", "poster", "hand")
# low texture, measured: a 5x5 window of the left view's luma varying by under 2 grey levels (its
# standard deviation), where block matching has nothing to hold on to
LOW_TEXTURE_RADIUS = 2
LOW_TEXTURE_STD = 2.0


def plain(rng, h: int, cw: int, level=None, grain=None) -> np.ndarray:
    """A flat albedo (a slightly tinted grey) with a fine grain of 0 to 3 grey levels: a painted
    wall, a door, a box. [h, cw, 3] float32."""
    level = rng.uniform(120, 240) if level is None else level
    grain = rng.uniform(0, 3) if grain is None else grain
    tint = rng.uniform(0.93, 1.05, 3)
    tex = np.ones((h, cw, 3), np.float32) * (level * tint)
    if grain > 0:
        small = rng.normal(0, grain, (h // 2 + 1, cw // 2 + 1)).astype(np.float32)
        noise = np.asarray(Image.fromarray(small).resize((cw, h), Image.Resampling.BILINEAR))
        tex += noise[..., None]
    return tex


def shaded(rng, tex: np.ndarray, light: tuple[float, float, float]) -> np.ndarray:
    """Smooth lighting from a light at (x, y) in the view with reach r: ambient plus a falloff,
    and a per-surface brightness (walls facing the light differ): the surface's own look."""
    h, cw = tex.shape[:2]
    lx, ly, r = light
    ys, xs = np.mgrid[0:h, 0:cw].astype(np.float32)
    falloff = 1.0 / (1.0 + ((xs - lx) ** 2 + (ys - ly) ** 2) / r**2)
    k = rng.uniform(0.35, 0.6) + rng.uniform(0.4, 0.8) * falloff
    return tex * (k * rng.uniform(0.8, 1.15))[..., None]


def shadow(tex: np.ndarray, mask: np.ndarray, rng) -> np.ndarray:
    """A soft shadow of `mask` on the texture: the mask moved down and aside, blurred, darkening
    by up to 40%."""
    h, cw = mask.shape
    dy, dx = int(rng.integers(2, max(3, h // 10))), int(rng.integers(-cw // 40 - 1, cw // 40 + 2))
    moved = np.zeros_like(mask)
    ys, xs = slice(max(dy, 0), h), slice(max(dx, 0), cw + min(dx, 0))
    src_y, src_x = slice(0, h - max(dy, 0)), slice(max(-dx, 0), cw - max(dx, 0))
    moved[ys, xs] = mask[src_y, src_x]
    soft = Image.fromarray((moved * 255).astype(np.uint8)).filter(ImageFilter.GaussianBlur(rng.uniform(3, 10)))
    depth = rng.uniform(0.15, 0.4)
    return tex * (1 - depth * np.asarray(soft, np.float32)[..., None] / 255)


def _box(ys, xs, x0, y0, x1, y1):
    return (xs >= x0) & (xs < x1) & (ys >= y0) & (ys < y1)


def _hand(rng, ys, xs, w, h):
    """A palm (an ellipse) and 4 or 5 fingers (capsules 0.02-0.035 w wide) spread above it."""
    cx, cy = rng.uniform(0.15, 0.85) * w, rng.uniform(0.35, 0.9) * h
    pw, ph = rng.uniform(0.08, 0.14) * w, rng.uniform(0.08, 0.16) * h
    mask = ((xs - cx) / pw) ** 2 + ((ys - cy) / ph) ** 2 <= 1
    up = rng.uniform(-0.4, 0.4)
    for k in range(int(rng.integers(4, 6))):
        angle = up + (k - 2) * rng.uniform(0.2, 0.35) - math.pi / 2
        length = rng.uniform(1.2, 2.2) * ph
        bx, by = cx + 0.7 * pw * math.cos(angle), cy + 0.7 * ph * math.sin(angle)
        ex, ey = bx + length * math.cos(angle), by + length * math.sin(angle)
        # the distance to the segment from (bx, by) to (ex, ey)
        t = np.clip(((xs - bx) * (ex - bx) + (ys - by) * (ey - by)) / ((ex - bx) ** 2 + (ey - by) ** 2), 0, 1)
        dist = np.hypot(xs - (bx + t * (ex - bx)), ys - (by + t * (ey - by)))
        mask |= dist <= rng.uniform(0.01, 0.018) * w
    return mask


def room(
    rng, pool: list[photos.Photo], h: int, w: int, max_disp: float, scale: float = 1.0, near: bool = False
) -> Views:
    """One indoor scene, h x w, with VGA disparities times `scale`, none above `max_disp`: the
    layout rendered, then 0 to 2 specular highlights (`views.highlights`)."""
    layers, _ = layout(rng, pool, h, w, max_disp, scale, near)
    views = render(layers, w)
    assert not views.hole.any()  # the back wall covers every pixel
    views.highlights = [highlight(rng, views) for _ in range(int(rng.integers(0, 3)))]
    return views


def layout(rng, pool: list[photos.Photo], h: int, w: int, max_disp: float, scale: float = 1.0, near: bool = False):
    """The room's layers, nearest last, and how many of them are the room's own planes (back
    wall first, then side walls, floor, ceiling); the objects follow. A near room is scaled to
    stay under its `top` (`room_top`) everywhere; a far room keeps the layout the held-out set
    was written with, whose tall desk may end a little above it."""
    top = room_top(w, max_disp, scale, near)
    # a near room's wall stays 20% of the range behind its top, room for the objects
    far = min(rng.uniform(*(NEAR_WALL if near else FAR_WALL)) * scale, 0.8 * top)
    cw = w + int(math.ceil(top)) + 4
    ys, xs = np.mgrid[0:h, 0:cw].astype(np.float32)
    full = np.ones((h, cw), bool)
    light = (rng.uniform(-0.2, 1.2) * w, rng.uniform(-0.3, 0.6) * h, rng.uniform(0.3, 1.2) * w)
    layers: list[Layer] = []

    def surface(mask, tex, a, b=0.0, c=0.0):
        b = float(np.clip(b, -MAX_SLOPE, MAX_SLOPE))
        layer = Layer(mask, shaded(rng, tex, light).astype(np.float32), float(a), b, float(c))
        layers.append(layer)
        return layer

    # the room: back wall, side walls, floor, ceiling (full masks: the nearest plane shows)
    walls = [surface(full, plain(rng, h, cw), far, rng.uniform(-0.004, 0.004), rng.uniform(-0.004, 0.004))]
    # Each other wall meets the back wall along its crease. A near room's walls take the back
    # wall's tilt, so they meet it exactly. A far room's keep the untilted planes the held-out
    # set was written with: where the back wall leans towards the camera, a 2 px sliver of side
    # wall stands before it past the crease (measured: 15% of rooms, steps up to 0.83 px).
    bb, bc = (walls[0].b, walls[0].c) if near else (0.0, 0.0)
    # the floor's bottom and the objects reach this far: a near room's fill its range
    reach = (0.95 if near else 0.6) * top
    # each other wall's mask ends 2 px past its crease: beyond it the plane lies behind the back
    # wall (nearer planes show), and its disparity would fall below 0 at the canvas's far end
    if rng.random() < 0.6:  # a left wall from a crease at x0, nearer towards the left edge
        x0 = rng.uniform(0.0, 0.4) * w
        slope = rng.uniform(0.03, 0.3)
        walls.append(surface(xs < x0 + 2, plain(rng, h, cw), far + slope * x0, bb - slope, bc))
    if rng.random() < 0.6:
        x1 = rng.uniform(0.6, 1.0) * w
        slope = rng.uniform(0.03, 0.3)
        walls.append(surface(xs > x1 - 2, plain(rng, h, cw), far - slope * x1, bb + slope, bc))
    if rng.random() < 0.8:  # the floor from its horizon y0 down, at most 0.6 of the top at the bottom
        y0 = rng.uniform(0.45, 0.85) * h
        bottom = far + (reach - far) * rng.uniform(0.2, 1.0)
        c = max(bottom - far, 0.5) / (h - y0)
        tex = plain(rng, h, cw) if rng.random() < 0.5 else tiles(rng, h, cw)
        walls.append(surface(ys > y0 - 2, tex, far - c * y0, bb, bc + c))
    if rng.random() < 0.4:
        y1 = rng.uniform(0.0, 0.3) * h
        c = rng.uniform(0.05, 0.3)
        ceiling = plain(rng, h, cw, level=rng.uniform(180, 250))
        walls.append(surface(ys < y1 + 2, ceiling, far + c * y1, bb, bc - c))

    # objects, nearest last; their shadows darken the walls
    depths = np.sort(rng.uniform(far + 1.5, max(far + 2, reach), int(rng.integers(2, 7))))
    kinds = [OBJECTS[int(rng.integers(len(OBJECTS)))] for _ in depths]
    if kinds.count("hand") > 1:  # one hand, the nearest: the others become boxes
        kinds = ["box" if k == "hand" else k for k in kinds[:-1]] + ["hand"]
    for d, kind in zip(depths, kinds, strict=True):
        x0, y0 = rng.uniform(-0.1, 0.8) * w, rng.uniform(0.0, 0.7) * h
        x1, y1 = x0 + rng.uniform(0.1, 0.4) * w, y0 + rng.uniform(0.15, 0.5) * h
        if kind == "hand":
            mask, tex = _hand(rng, ys, xs, w, h), plain(rng, h, cw, level=rng.uniform(150, 220), grain=1.0)
            tex *= np.array([1.0, 0.8, 0.7], np.float32)
            surface(mask, tex, hand_at(rng, scale, far, top, near))
        elif kind == "door":  # on the back wall, a hair in front, with a frame
            mask = _box(ys, xs, x0, y0 * 0.3, x0 + 0.2 * w, h)
            tex = plain(rng, h, cw)
            edge = mask & ~_box(ys, xs, x0 + 3, y0 * 0.3 + 3, x0 + 0.2 * w - 3, h)
            tex[edge] *= 0.7
            surface(mask, tex, walls[0].a + rng.uniform(0.1, 0.5), walls[0].b, walls[0].c)
        elif kind == "desk":  # a horizontal top: disparity grows downwards
            mask = _box(ys, xs, x0, y0 + 0.3 * h, x1 + 0.2 * w, y0 + 0.3 * h + rng.uniform(0.1, 0.3) * h)
            c = rng.uniform(0.1, 0.6)
            tex = photo_crop(rng, pool[int(rng.integers(len(pool)))], h, cw)[0] if pool else plain(rng, h, cw)
            surface(mask, tex, d - c * (y0 + 0.3 * h), 0.0, c)
        elif kind == "window":  # over-exposed light behind blinds: a repeated structure
            pane = _box(ys, xs, x0, y0, x1, y1)
            surface(pane, plain(rng, h, cw, level=rng.uniform(260, 400), grain=0.0), walls[0].a + 0.05)
            period = rng.uniform(6, 14)
            slats = pane & (np.mod(ys - y0, period) < period * rng.uniform(0.4, 0.7))
            surface(slats, plain(rng, h, cw, level=rng.uniform(150, 230), grain=0.5), walls[0].a + 0.6)
        elif kind == "bars":  # a banister or railing: thin vertical bars in front of a plain wall
            period, width = rng.uniform(0.05, 0.15) * w, rng.uniform(2, 6)
            mask = _box(ys, xs, x0, y0, x1 + 0.3 * w, h) & (np.mod(xs - x0, period) < width)
            surface(mask, plain(rng, h, cw, level=rng.uniform(30, 200)), d)
        elif kind == "poster" and pool:
            mask = _box(ys, xs, x0, y0, x0 + 0.2 * w, y0 + 0.25 * h)
            tex = photo_crop(rng, pool[int(rng.integers(len(pool)))], h, cw)[0]
            surface(mask, tex, walls[0].a + 0.1, walls[0].b, walls[0].c)
        else:  # a box with a side face across a crease, or dark furniture
            level = rng.uniform(8, 35) if kind == "dark" else None
            front = _box(ys, xs, x0, y0, x1, y1)
            surface(front, plain(rng, h, cw, level=level), d, rng.uniform(-0.02, 0.02))
            if rng.random() < 0.6:  # a side face left of the front, receding from the crease
                side_w = rng.uniform(0.03, 0.12) * w
                slope = rng.uniform(0.05, 0.3)
                side = _box(ys, xs, x0 - side_w, y0, x0, y1)
                surface(side, plain(rng, h, cw, level=level), d - slope * x0, slope)
        for wall in walls:
            wall.texture = shadow(wall.texture, layers[-1].mask, rng).astype(np.float32)
    lift_to_zero(layers, h, cw)
    if near:
        fit_under(layers, h, cw, top)
    return layers, len(walls)


def hand_at(rng, scale: float, far: float, top: float, near: bool) -> float:
    """A hand's disparity: HAND x scale, at most `top`; in a near room also in front of the back
    wall at `far`, however near that is."""
    if not near:
        return min(rng.uniform(*HAND) * scale, top)
    low = max(HAND[0] * scale, far + 2)
    return min(rng.uniform(low, max(low, HAND[1] * scale)), top)


def room_top(w: int, max_disp: float, scale: float, near: bool) -> float:
    """A room's largest disparity: its nearest object's, at most `max_disp` and 0.75 w (a match
    within the view for most pixels)."""
    return min(max_disp, (NEAR_TOP if near else HAND[1]) * scale, 0.75 * w)


def tiles(rng, h: int, cw: int) -> np.ndarray:
    """A tiled floor or wall: a grid of grout lines every 12-40 px on a plain albedo."""
    tex = plain(rng, h, cw)
    period = rng.uniform(12, 40)
    ys, xs = np.mgrid[0:h, 0:cw].astype(np.float32)
    grout = (np.mod(xs, period) < 2) | (np.mod(ys, period * rng.uniform(0.5, 1.0)) < 2)
    tex[grout] *= rng.uniform(0.6, 0.85)
    return tex


def extent(layers: list[Layer], h: int, cw: int) -> tuple[float, float]:
    """The lowest and highest disparity of any layer where its mask is, on the h x cw canvas."""
    ys, xs = np.mgrid[0:h, 0:cw].astype(np.float64)
    ds = [layer.disparity(xs[layer.mask], ys[layer.mask]) for layer in layers]
    return min(float(d.min(initial=np.inf)) for d in ds), max(float(d.max(initial=0.0)) for d in ds)


def lift_to_zero(layers: list[Layer], h: int, cw: int) -> None:
    """Lifts every layer by one amount if any is below 1e-3 px where its mask is (a side face's
    far end): the scene stays the same room, a little nearer."""
    low, _ = extent(layers, h, cw)
    if low < 1e-3:
        for layer in layers:
            layer.a += 1e-3 - low


def fit_under(layers: list[Layer], h: int, cw: int, top: float) -> None:
    """Scales every layer's disparity by one factor if any exceeds `top` where its mask is (a
    near room's side wall or desk edge): the same room, farther, every slope gentler."""
    _, high = extent(layers, h, cw)
    if high > top:
        k = top / high
        for layer in layers:
            layer.a, layer.b, layer.c = layer.a * k, layer.b * k, layer.c * k


def highlight(rng, views: Views) -> tuple[int, int, int, float]:
    """A specular highlight on the surface a random left pixel shows: a bright blob where the
    light's mirror image lies, at k d of the surface's disparity d (k from 0.2 to 0.8, behind the
    surface), so it moves less than the surface between the views. Added in both views, on that
    surface only; the truth stays the surface's. Returns (y, x, layer, k)."""
    h, w = views.disparity.shape
    y, x = int(rng.integers(h)), int(rng.integers(w))
    i = int(views.left_layer[y, x])
    d = float(views.disparity[y, x])
    k = rng.uniform(0.2, 0.8)
    radius, peak = rng.uniform(3, 12), rng.uniform(40, 140)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    for view, ids, cx in ((views.left, views.left_layer, x), (views.right, views.right_layer, x - k * d)):
        blob = peak * np.exp(-((xs - cx) ** 2 + (ys - y) ** 2) / (2 * radius**2))
        view += np.where(ids == i, blob, 0)[..., None].astype(np.float32)
    return y, x, i, k


def scene(rng, pool: list[photos.Photo], h: int, w: int, max_disp: float, near: bool = False) -> Views:
    """A training scene: a room (a near one with `near`) at a random scale (0.5 to 1.2 of VGA's
    disparities, less for crops narrower than 256 px, whose hand would leave the view)."""
    return room(rng, pool, h, w, max_disp, rng.uniform(0.5, 1.2) * min(1.0, w / 256), near)


def low_texture(left: np.ndarray) -> np.ndarray:
    """Where a view [h, w, 3] is low texture (LOW_TEXTURE_STD over a window of radius
    LOW_TEXTURE_RADIUS, edges replicated): bool [h, w]."""
    r = LOW_TEXTURE_RADIUS
    grey = np.clip(left, 0, 255) @ camera.GREY
    win = np.lib.stride_tricks.sliding_window_view(np.pad(grey, r, mode="edge"), (2 * r + 1, 2 * r + 1))
    return win.std(axis=(-1, -2)) < LOW_TEXTURE_STD


def non_occluded(v: Views) -> np.ndarray:
    """Left pixels the right view sees: the right pixel at x - d shows the same layer (bool)."""
    h, w = v.disparity.shape
    xr = np.rint(np.arange(w)[None, :] - v.disparity).astype(np.int64)
    inside = xr >= 0
    rows = np.arange(h)[:, None].repeat(w, 1)
    return inside & (v.right_layer[rows, np.clip(xr, 0, w - 1)] == v.left_layer)


def write(
    out: Path, photo_root: Path, split: str, count: int, h: int, w: int, seed: int, effects: bool, near: bool = False
) -> None:
    """A held-out indoor set (the held-out photos and a seed no training run uses): `out` in
    `phasor eval --dataset middlebury`'s layout, `mask0nocc.png` the non-occluded pixels, and
    `out.lowtex` the same scenes whose mask keeps the non-occluded low-texture pixels alone
    (measured on the left view before the camera), for `--split noc`. `near`: near rooms."""
    pool = photos.load(photo_root, split)
    rng = np.random.default_rng(seed)

    def scenes():
        for _ in range(count):
            # a near room at scale 1.2 would pass the model's 192 hypotheses: NEAR_TOP caps it
            v = scene(rng, pool, h, w, min(0.75 * w, NEAR_TOP) if near else 0.75 * w, near)
            seen = non_occluded(v)
            masks = {"main": seen, "lowtex": seen & low_texture(v.left)}
            left, right = camera.pair(rng, v.left, v.right) if effects else (v.left, v.right)
            yield left, right, v.disparity, {k: (m * 255).astype(np.uint8) for k, m in masks.items()}

    label = {
        "made_by": "phasornet.training.indoor write",
        "photos": split,
        "size": [h, w],
        "seed": seed,
        "camera_effects": effects,
        "rooms": "near (back wall at 20-110 px at VGA)" if near else "far (back wall at 5-10 px at VGA)",
        "low_texture": f"5x5 luma std < {LOW_TEXTURE_STD:g} grey levels, non-occluded",
    }
    write_sets(out, label, scenes(), extra_sets=("lowtex",))


def main(argv=None) -> int:
    p, wr = writer_parser(
        "python -m phasornet.training.indoor",
        __doc__,
        "write a held-out indoor set, and its low-texture twin OUT.lowtex",
        "240x320",
        2028,
    )
    wr.add_argument("--near", action="store_true", help="near rooms: the back wall at 20-110 px at VGA, objects to 190")
    a = p.parse_args(argv)
    h, w = writer_size(p, a, (32, 64))
    effects = not a.no_camera_effects
    return run_writer(
        "indoor",
        lambda: write(a.out, a.photos, a.split, a.count, h, w, a.seed, effects, a.near),
        f"wrote {a.count} scenes to {a.out} and {a.out}.lowtex",
    )


if __name__ == "__main__":
    raise SystemExit(main())
