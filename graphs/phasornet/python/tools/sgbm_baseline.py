"""OpenCV StereoSGBM on every scene of a Middlebury/ETH3D-layout folder (what `phasor synth`
writes), as PFM predictions that `phasor eval --pred-dir` scores like a model's output.

    .venv/bin/python graphs/phasornet/python/tools/sgbm_baseline.py ROOT PRED_DIR [--num-disp 64]

Settings (OpenCV's documented 3-way SGBM set-up for colour images): minDisparity 0,
numDisparities --num-disp, blockSize 5, P1 = 8 * 3 * 5^2, P2 = 32 * 3 * 5^2, disp12MaxDiff 1,
uniquenessRatio 10, speckleWindowSize 100, speckleRange 32, MODE_SGBM_3WAY. SGBM marks pixels it
cannot match (occlusions, the left border, failed checks) as invalid; they are filled as the KITTI
devkit fills sparse results: along the row, with the smaller of the nearest valid values to the
left and right (the background), so every pixel is scored. `--confidence DIR` also writes which
pixels SGBM itself found, as the confidence maps `phasor eval --sparsification --confidence-dir`
reads (16-bit PNG: 65535 found, 0 filled), so that its D1 over its own pixels and their share can
be set beside a model's.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np
from phasornet.training.datasets import write_pfm
from phasornet.training.files import atomic_write_bytes

BLOCK = 5


def sgbm(num_disp: int):
    return cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=num_disp,
        blockSize=BLOCK,
        P1=8 * 3 * BLOCK**2,
        P2=32 * 3 * BLOCK**2,
        disp12MaxDiff=1,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=32,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )


def fill_background(d: np.ndarray) -> np.ndarray:
    """Invalid (< 0) pixels take min(nearest valid left, nearest valid right) in their row."""
    out = d.copy()
    h, w = d.shape
    for y in range(h):
        row = d[y]
        valid = row >= 0
        if not valid.any():
            out[y] = 0
            continue
        idx = np.arange(w)
        left = np.where(valid, idx, -1)
        left = np.maximum.accumulate(left)
        right = np.where(valid, idx, w)
        right = np.minimum.accumulate(right[::-1])[::-1]
        lv = np.where(left >= 0, row[np.clip(left, 0, w - 1)], np.inf)
        rv = np.where(right < w, row[np.clip(right, 0, w - 1)], np.inf)
        out[y] = np.where(valid, row, np.minimum(lv, rv))
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("root", type=Path)
    p.add_argument("out", type=Path)
    p.add_argument("--num-disp", type=int, default=64, help="a multiple of 16 above the largest disparity")
    p.add_argument("--confidence", type=Path, help="also write <scene>.png: 1 where SGBM found a match, 0 where filled")
    a = p.parse_args()
    if a.num_disp <= 0 or a.num_disp % 16:
        p.error(f"--num-disp {a.num_disp}: a positive multiple of 16")
    scenes = sorted(d for d in a.root.iterdir() if (d / "im0.png").exists()) if a.root.is_dir() else []
    if not scenes:
        p.error(f"{a.root}: no <scene>/im0.png")
    a.out.mkdir(parents=True, exist_ok=True)
    if a.confidence:
        a.confidence.mkdir(parents=True, exist_ok=True)
    matcher = sgbm(a.num_disp)
    for s in scenes:
        left, right = cv2.imread(str(s / "im0.png")), cv2.imread(str(s / "im1.png"))
        if left is None or right is None:
            p.error(f"{s}: cannot read im0.png / im1.png")
        d = matcher.compute(left, right).astype(np.float32) / 16.0  # fixed point, 4 fraction bits
        write_pfm(a.out / f"{s.name}.pfm", fill_background(d))
        if a.confidence:
            ok, png = cv2.imencode(".png", np.where(d >= 0, 65535, 0).astype(np.uint16))
            if not ok:
                p.error(f"{s.name}: cannot encode its confidence PNG")
            atomic_write_bytes(a.confidence / f"{s.name}.png", png.tobytes())
    print(f"wrote {len(scenes)} SGBM disparities to {a.out}")


if __name__ == "__main__":
    main()
