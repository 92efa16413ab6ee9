"""Exact two-view rendering of layered surfaces, the machinery behind the photo scenes.

Everything lives on a canvas in left-view coordinates: h rows, and wider than the left view by
a margin above the largest disparity, because the right view's pixel x' sees the surface point
at left x = x' + d. A layer is a mask and a texture on that canvas, plus an analytic disparity
d(x, y) = a + b x + c y + q ((x - x0)^2 + (y - y0)^2): a plane, gently curved when q != 0.

- The left view at pixel (x, y) shows the nearest layer (the largest d) whose mask covers it, and
  its texture there, sampled exactly at the pixel.
- The right view at (x', y) shows the nearest layer whose surface reaches x'. The left point of
  layer i is the root of x - d_i(x, y) = x' (closed form for a plane, then Newton for the
  curvature), and the layer reaches x' when its mask covers that point (nearest canvas pixel).
  The texture is sampled there by linear interpolation along the row: rows are rectified, so y
  stays an integer.
- Right pixels that no layer reaches are holes (disocclusions): the caller fills them.

So the ground truth, the left view's d of the visible layer, is exact at every pixel, and the
right view is exact wherever a surface is seen. Occlusions follow the z-order, in both views.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NEWTON_STEPS = 4  # |dd/dx| <= 0.5 on the canvas: four steps reach float32 precision


@dataclass(eq=False)  # layers are told apart by identity, not by their arrays
class Layer:
    mask: np.ndarray  # bool [h, cw]
    texture: np.ndarray  # float32 [h, cw, 3], 0..255
    a: float
    b: float = 0.0
    c: float = 0.0
    q: float = 0.0
    x0: float = 0.0
    y0: float = 0.0

    def disparity(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        d = self.a + self.b * x + self.c * y
        if self.q:
            d = d + self.q * ((x - self.x0) ** 2 + (y - self.y0) ** 2)
        return d

    def rows(self) -> tuple[int, int]:
        """The rows the mask touches, [first, last + 1)."""
        any_row = self.mask.any(1)
        if not any_row.any():
            return 0, 0
        idx = np.flatnonzero(any_row)
        return int(idx[0]), int(idx[-1]) + 1

    def left_point(self, xr: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The left-view x of this layer seen at right-view x' (the root of x - d(x, y) = x')."""
        x = (xr + self.a + self.c * y) / (1.0 - self.b)
        if self.q:
            for _ in range(NEWTON_STEPS):
                f = x - self.disparity(x, y) - xr
                slope = 1.0 - self.b - 2.0 * self.q * (x - self.x0)
                x = x - f / slope
        return x


@dataclass
class Views:
    left: np.ndarray  # float32 [h, w, 3]
    right: np.ndarray  # float32 [h, w, 3]
    disparity: np.ndarray  # float32 [h, w]: the left view's, exact everywhere
    hole: np.ndarray  # bool [h, w]: right pixels that no surface reaches
    left_layer: np.ndarray  # int16 [h, w]: which layer each view shows (-1: none)
    right_layer: np.ndarray
    right_source_x: np.ndarray  # float32 [h, w]: the left-view x each right pixel shows


def render(layers: list[Layer], w: int) -> Views:
    """The two views, w wide, of layers on a canvas of at least w + max disparity + 2 columns."""
    h, cw = layers[0].mask.shape
    ys = np.arange(h, dtype=np.float64)[:, None]
    xs = np.arange(w, dtype=np.float64)[None, :]
    left = np.zeros((h, w, 3), np.float32)
    right = np.zeros((h, w, 3), np.float32)
    disp = np.zeros((h, w), np.float32)
    best_l = np.full((h, w), -np.inf)
    best_r = np.full((h, w), -np.inf)
    layer_l = np.full((h, w), -1, np.int16)
    layer_r = np.full((h, w), -1, np.int16)
    source_x = np.zeros((h, w), np.float32)
    for i, layer in enumerate(layers):
        r0, r1 = layer.rows()
        if r0 == r1:
            continue
        y = ys[r0:r1]
        # left view: the canvas itself
        d_l = layer.disparity(xs, y)
        vis = layer.mask[r0:r1, :w] & (d_l > best_l[r0:r1])
        best_l[r0:r1] = np.where(vis, d_l, best_l[r0:r1])
        disp[r0:r1] = np.where(vis, d_l, disp[r0:r1])
        left[r0:r1] = np.where(vis[..., None], layer.texture[r0:r1, :w], left[r0:r1])
        layer_l[r0:r1][vis] = i
        # right view: the point of this layer that each right pixel would see
        xl = layer.left_point(xs, y)
        col = np.rint(xl).astype(np.int64)
        inside = (col >= 0) & (col < cw) & (xl >= 0) & (xl <= cw - 1)
        rows = np.broadcast_to(np.arange(r0, r1)[:, None], col.shape)
        colc = np.clip(col, 0, cw - 1)
        covered = inside & layer.mask[rows, colc]
        d_r = layer.disparity(xl, y)
        vis = covered & (d_r > best_r[r0:r1])
        best_r[r0:r1] = np.where(vis, d_r, best_r[r0:r1])
        x0 = np.clip(np.floor(xl).astype(np.int64), 0, cw - 2)
        t = np.clip(xl - x0, 0.0, 1.0)[..., None]
        sample = (1 - t) * layer.texture[rows, x0] + t * layer.texture[rows, x0 + 1]
        right[r0:r1] = np.where(vis[..., None], sample, right[r0:r1])
        layer_r[r0:r1][vis] = i
        source_x[r0:r1] = np.where(vis, xl, source_x[r0:r1])
    return Views(left, right, disp, layer_r < 0, layer_l, layer_r, source_x)
