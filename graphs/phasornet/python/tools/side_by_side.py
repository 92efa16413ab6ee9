"""A left image and disparity maps side by side in one PNG, each map coloured by `phasor color`
over one shared range with its colour bar, each panel titled: for comparing methods on one pair.

    .venv/bin/python graphs/phasornet/python/tools/side_by_side.py LEFT MAP.pfm [MAP2.pfm ...] \\
        --titles "left,PhasorNet,SGBM" --range LO:HI -o OUT.png

Maps are .pfm, KITTI .png or .npy, the left image's size. Unknown pixels are black, as `phasor
color` draws them.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from phasornet.training.files import atomic_write_png
from PIL import Image, ImageDraw

ROOT = Path(__file__).resolve().parents[4]
PHASOR = ROOT / "target" / "release" / "phasor"
GAP = 8
TITLE = 18


def coloured(disparity: Path, lo: float, hi: float) -> Image.Image:
    """`phasor color`'s view of a map over LO:HI, with its colour bar below."""
    with tempfile.TemporaryDirectory() as t:
        out = Path(t) / "c.png"
        run = subprocess.run(
            [str(PHASOR), "color", str(disparity), str(out), "--range", f"{lo}:{hi}"], capture_output=True, text=True
        )
        if run.returncode != 0:
            raise SystemExit(f"side_by_side: phasor color {disparity}: {run.stderr.strip()}")
        return Image.open(out).convert("RGB")


def compose(left: Image.Image, maps: list[Image.Image], titles: list[str]) -> Image.Image:
    """The panels in a row under their titles; the left image on black at the maps' height."""
    w, h = left.size
    for m in maps:
        if m.size[0] != w:
            raise SystemExit(f"side_by_side: a map is {m.size[0]} px wide, the left image {w}")
    height = max([h] + [m.size[1] for m in maps])
    panels = [left.convert("RGB")] + maps
    canvas = Image.new("RGB", (len(panels) * w + (len(panels) - 1) * GAP, height + TITLE), "white")
    draw = ImageDraw.Draw(canvas)
    for i, (panel, title) in enumerate(zip(panels, titles, strict=True)):
        x = i * (w + GAP)
        canvas.paste(panel, (x, TITLE))
        draw.text((x + 2, 3), title, fill="black")
    return canvas


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("left", type=Path)
    p.add_argument("maps", type=Path, nargs="+")
    p.add_argument("--titles", required=True, help="comma-separated: the left image's, then each map's")
    p.add_argument("--range", required=True, help="LO:HI, the disparities blue to red")
    p.add_argument("-o", "--output", type=Path, required=True)
    a = p.parse_args(argv)
    titles = a.titles.split(",")
    if len(titles) != len(a.maps) + 1:
        p.error(f"--titles: {len(titles)} titles for {len(a.maps) + 1} panels")
    try:
        lo, hi = (float(v) for v in a.range.split(":"))
    except ValueError:
        p.error(f"--range {a.range}: expected LO:HI")
    if not (np.isfinite([lo, hi]).all() and lo < hi):
        p.error(f"--range {a.range}: LO must be below HI")
    try:
        left = Image.open(a.left)
    except OSError as e:
        print(f"side_by_side: {a.left}: {e}", file=sys.stderr)
        return 1
    image = compose(left, [coloured(m, lo, hi) for m in a.maps], titles)
    atomic_write_png(a.output, image)
    print(f"side_by_side: wrote {a.output} ({image.size[0]}x{image.size[1]})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
