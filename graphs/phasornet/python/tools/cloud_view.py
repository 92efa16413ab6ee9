"""A PLY point cloud (as `phasor infer --ply` writes it) seen from beside the camera, as a PNG:
for looking at a cloud without a 3-D viewer, and for the docs' pictures.

    .venv/bin/python graphs/phasornet/python/tools/cloud_view.py CLOUD.ply [CLOUD2.ply ...] -o VIEW.png
        [--yaw 30] [--pitch 15] [--width 480]

Each cloud is turned about the vertical axis through its median point by --yaw degrees and tipped
by --pitch, then drawn with a pinhole camera at its original distance, nearest point winning.
Several clouds are drawn side by side with the same view, so they compare.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from phasornet.training.files import atomic_write_png
from plyfile import PlyData


def read(path: Path) -> tuple[np.ndarray, np.ndarray]:
    v = PlyData.read(str(path))["vertex"]
    xyz = np.stack([v["x"], v["y"], v["z"]], 1).astype(np.float64)
    rgb = np.stack([v["red"], v["green"], v["blue"]], 1).astype(np.uint8)
    return xyz, rgb


def view(xyz, rgb, centre, yaw, pitch, width, height, focal):
    a, b = np.radians(yaw), np.radians(pitch)
    turn = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    tip = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    p = (xyz - centre) @ (tip @ turn).T + [0, 0, centre[2]]
    ok = p[:, 2] > 1e-3
    p, c = p[ok], rgb[ok]
    u = np.round(focal * p[:, 0] / p[:, 2] + width / 2).astype(int)
    v = np.round(focal * p[:, 1] / p[:, 2] + height / 2).astype(int)
    image = np.full((height, width, 3), 255, np.uint8)
    order = np.argsort(-p[:, 2])  # far first, so near points overwrite
    for du in (0, 1):
        for dv in (0, 1):
            uu, vv = u[order] + du, v[order] + dv
            inside = (uu >= 0) & (uu < width) & (vv >= 0) & (vv < height)
            image[vv[inside], uu[inside]] = c[order][inside]
    return image


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("clouds", nargs="+", type=Path)
    ap.add_argument("-o", "--output", type=Path, required=True)
    ap.add_argument("--yaw", type=float, default=30.0)
    ap.add_argument("--pitch", type=float, default=15.0)
    ap.add_argument("--width", type=int, default=480)
    a = ap.parse_args(argv)
    try:
        clouds = [read(p) for p in a.clouds]
    except (OSError, ValueError, KeyError) as e:
        print(f"cloud_view: {e}", file=sys.stderr)
        return 2
    if any(len(xyz) == 0 for xyz, _ in clouds):
        print("cloud_view: a cloud has no points", file=sys.stderr)
        return 2
    centre = np.median(clouds[0][0], 0)
    height = a.width * 3 // 4
    spread = np.percentile(np.abs(clouds[0][0][:, :2] - centre[:2]), 98)
    focal = 0.4 * a.width * centre[2] / max(spread, 1e-6)
    views = [view(x, c, centre, a.yaw, a.pitch, a.width, height, focal) for x, c in clouds]
    atomic_write_png(a.output, np.concatenate(views, 1))
    print(f"cloud_view: wrote {a.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
