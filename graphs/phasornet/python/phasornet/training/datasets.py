"""Training samples from the benchmark layouts `phasor eval` reads (docs/eval.md), with their
training parts: Scene Flow's TRAIN (finalpass), KITTI 2012/2015 `training`, and Middlebury or
ETH3D scene folders. `--data NAME:ROOT` in phasor-train; several sources may be given, comma-separated
(`procedural` among them), and each batch pair draws its source uniformly, then a sample of it
uniformly."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from .files import atomic_write_bytes

NAMES = ("sceneflow", "kitti2015", "kitti2012", "middlebury", "eth3d")
# scenes made on the fly from a photo folder (photo_scenes.py), not read from a layout
PHOTO_SOURCES = ("photo-layered", "photo-warp", "indoor", "indoor-near")


class LayoutError(ValueError):
    pass


@dataclass(frozen=True)
class Sample:
    left: Path
    right: Path
    gt: Path


# The largest training disparity or image read: 2^26 pixels (8192 x 8192), far above any
# stereo dataset's frames, so a corrupt header cannot ask for gigabytes.
MAX_PIXELS = 1 << 26


def _regular(path: Path) -> None:
    """A FIFO or device would block or stream forever; only regular files are read."""
    if not Path(path).is_file():
        raise LayoutError(f"{path}: missing or not a regular file")


def read_pfm(path: Path) -> np.ndarray:
    """A one-channel PFM as float32 [H, W], top row first; unknown values stay inf."""
    _regular(path)
    with open(path, "rb") as f:
        kind = f.readline().strip()
        if kind != b"Pf":
            raise LayoutError(f"{path}: not a one-channel PFM (header {kind!r})")
        try:
            dims = f.readline().split()
            scale = float(f.readline())
            w, h = int(dims[0]), int(dims[1])
        except (ValueError, IndexError):
            raise LayoutError(f"{path}: not a PFM file (its size or scale line is unreadable)") from None
        if not (0 < w and 0 < h and w * h <= MAX_PIXELS and np.isfinite(scale) and scale != 0):
            raise LayoutError(f"{path}: a PFM of {w}x{h} with scale {scale} is not a disparity this reads")
        buf = f.read(4 * w * h + 4)  # one value more than the header declares shows a longer file
    if len(buf) != 4 * w * h:
        raise LayoutError(f"{path}: {len(buf) // 4} values for {w}x{h}")
    data = np.frombuffer(buf, dtype="<f4" if scale < 0 else ">f4")
    return np.flipud(data.reshape(h, w)).astype(np.float32)


def write_pfm(path: Path, d: np.ndarray) -> None:
    """[H, W] float32 as a little-endian PFM (rows bottom to top), atomically."""
    h, w = d.shape
    atomic_write_bytes(path, b"Pf\n%d %d\n-1.0\n" % (w, h) + np.flipud(d).astype("<f4").tobytes())


def _open_image(path: Path) -> Image.Image:
    _regular(path)
    try:
        img = Image.open(path)
    except (OSError, Image.DecompressionBombError) as e:
        raise LayoutError(f"{path}: not a readable image ({e})") from None
    if img.width * img.height > MAX_PIXELS:
        raise LayoutError(f"{path}: {img.width}x{img.height} is over the {MAX_PIXELS} pixels this reads")
    return img


def read_kitti_png(path: Path) -> np.ndarray:
    """KITTI's 16-bit PNG: value / 256, 0 unknown (inf here)."""
    img = _open_image(path)
    if img.mode not in ("I;16", "I;16B", "I"):
        raise LayoutError(
            f"{path}: a KITTI disparity is a 16-bit grayscale PNG (disparity x 256); this one is {img.mode}"
        )
    raw = np.asarray(img, dtype=np.float32)
    return np.where(raw > 0, raw / 256.0, np.inf).astype(np.float32)


def read_image(path: Path) -> np.ndarray:
    """RGB float32 [3, H, W] in 0..255 from any PNG or JPEG (16-bit scaled down, gray repeated)."""
    img = _open_image(path)
    if img.mode in ("I;16", "I;16B", "I"):
        a = np.asarray(img, dtype=np.float32) / 257.0
        a = np.repeat(a[..., None], 3, axis=2)
    else:
        a = np.asarray(img.convert("RGB"), dtype=np.float32)
    return a.transpose(2, 0, 1).copy()


def _need(path: Path, name: str) -> Path:
    if not path.is_dir():
        raise LayoutError(f"{name}: {path} is missing (see docs/eval.md for the layout)")
    return path


def samples(name: str, root: Path) -> list[Sample]:
    if name not in NAMES:
        raise LayoutError(f"unknown dataset {name!r}; known: {', '.join(NAMES)}, procedural")
    root = Path(root)
    if not root.is_dir():
        raise LayoutError(f"{name}: {root} is not a folder")
    out: list[Sample] = []
    if name in ("kitti2015", "kitti2012"):
        left, right, truth = (
            ("image_2", "image_3", "disp_occ_0") if name == "kitti2015" else ("colored_0", "colored_1", "disp_occ")
        )
        t = _need(root / "training", name)
        ld, rd, gd = _need(t / left, name), _need(t / right, name), _need(t / truth, name)
        for p in sorted(ld.glob("*_10.png")):
            out.append(Sample(p, rd / p.name, gd / p.name))
    elif name in ("middlebury", "eth3d"):
        for d in sorted(p for p in root.iterdir() if (p / "im0.png").exists()):
            out.append(Sample(d / "im0.png", d / "im1.png", d / "disp0GT.pfm"))
    else:
        frames = _need(root / "frames_finalpass" / "TRAIN", name)
        disp = _need(root / "disparity" / "TRAIN", name)
        for left in sorted(frames.glob("*/*/left/*.png")):
            rel = left.relative_to(frames)
            out.append(Sample(left, left.parent.parent / "right" / left.name, disp / rel.parent / (left.stem + ".pfm")))
    if not out:
        raise LayoutError(f"{name}: no samples under {root} (see docs/eval.md for the layout)")
    for s in out:
        for p in (s.right, s.gt):
            if not p.exists():
                raise LayoutError(f"{name}: {p} is missing (the pair of {s.left})")
    return out


def load(sample: Sample) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """left, right [3, H, W] in 0..255 and the disparity [1, H, W] (inf where unknown)."""
    left, right = read_image(sample.left), read_image(sample.right)
    gt = read_kitti_png(sample.gt) if sample.gt.suffix == ".png" else read_pfm(sample.gt)
    if left.shape != right.shape or left.shape[1:] != gt.shape:
        raise LayoutError(
            f"{sample.left}: sizes differ: left {left.shape[1:]}, right {right.shape[1:]}, disparity {gt.shape}"
        )
    return left, right, gt[None]


def parse_sources(text: str) -> list[tuple[str, Path | None]]:
    """`procedural` or `NAME:ROOT`, comma-separated."""
    out = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        if part == "procedural":
            out.append(("procedural", None))
            continue
        m = re.fullmatch(r"([a-z0-9-]+):(.+)", part)
        if not m or m.group(1) not in NAMES + PHOTO_SOURCES:
            raise LayoutError(
                f"--data {part!r}: procedural or NAME:ROOT with NAME one of {', '.join(NAMES + PHOTO_SOURCES)}"
            )
        out.append((m.group(1), Path(m.group(2))))
    if not out:
        raise LayoutError("--data: no source given")
    return out
