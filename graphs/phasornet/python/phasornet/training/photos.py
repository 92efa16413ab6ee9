"""Natural photographs as scene material, from packages this machine installs: Debian's
`opencv-doc` and `mate-backgrounds`, and the images bundled in the scikit-image, scikit-learn and
PyWavelets wheels. No other download.

    python -m phasornet.training.photos fetch DEST     # what scripts/fetch_data.sh runs

`photos.json` beside this file is the list: each photo's source, its SHA-256, and its split.
The split is by file, and photos of one scene (two frames, two exposures, the same aerial city)
share a group and a split. The held-out photos make the validation scenes that checkpoints are
chosen by. Every stereo pair with ground truth that these packages ship (Middlebury's Aloe in
opencv-doc, Motorcycle in scikit-image) is test data: it is never in this list, and neither are
OpenCV's calibration pairs (left01..right14), the RubberWhale flow frames, or anything drawn
rather than photographed. `fetch` refuses a file whose hash differs from the list.

DEST receives `train/NAME.png` and `heldout/NAME.png` (RGB, the longer side at most 1600 px) and
`manifest.json` (the list, with each photo's size as written), and beside each photo its
segments, `NAME.segments.png` (16-bit labels, computed once here because segmenting takes
seconds a photo).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from .files import atomic_write_bytes, atomic_write_png

LIST = Path(__file__).with_name("photos.json")
SPLITS = ("train", "heldout")
MAX_SIDE = 1600  # the MATE wallpapers are 2560 wide: textures need no more than this


class PhotoError(RuntimeError):
    pass


def photo_list() -> list[dict]:
    return json.loads(LIST.read_text())["photos"]


def debian_package(name: str, into: Path) -> Path:
    """Downloads a Debian package with apt-get (no root needed) and unpacks it into `into`."""
    into.mkdir(parents=True, exist_ok=True)
    run = subprocess.run(["apt-get", "download", name], cwd=into, capture_output=True, text=True)
    debs = sorted(into.glob(f"{name}_*.deb"))
    if run.returncode != 0 or not debs:
        hint = " (run 'apt-get update' once first)" if "Unable to locate" in run.stderr else ""
        raise PhotoError(f"apt-get download {name} failed{hint}: {run.stderr.strip()[-400:]}")
    subprocess.run(["dpkg-deb", "-x", str(debs[-1]), str(into / "root")], check=True)
    return into / "root"


def _wheel_data(module: str, *parts: str) -> Path:
    import importlib

    try:
        base = Path(importlib.import_module(module).__file__).parent
    except ImportError as e:
        raise PhotoError(f"{module} is not installed (scripts/setup.sh --dev installs it): {e}") from None
    return base.joinpath(*parts)


def _source_paths(packages: dict[str, Path]) -> dict[str, Path]:
    return {
        "opencv-doc": packages["opencv-doc"] / "usr/share/doc/opencv-doc/examples/data",
        "mate-backgrounds": packages["mate-backgrounds"] / "usr/share/backgrounds/mate/nature",
        "scikit-image": _wheel_data("skimage", "data"),
        "scikit-learn": _wheel_data("sklearn", "datasets", "images"),
        "pywavelets": _wheel_data("pywt", "data"),
    }


def _as_rgb(path: Path) -> Image.Image:
    if path.suffix == ".npz":  # PyWavelets keeps its images as arrays
        with np.load(path) as z:
            a = z[z.files[0]]
        a = np.clip(a, 0, 255).astype(np.uint8)
        return Image.fromarray(a).convert("RGB")
    img = Image.open(path)
    if img.mode == "RGBA":  # onto white, not black: the transparent parts are paper
        white = Image.new("RGBA", img.size, (255, 255, 255, 255))
        img = Image.alpha_composite(white, img)
    return img.convert("RGB")


def fetch(dest: Path) -> list[dict]:
    """Writes every listed photo under DEST/<split>/ and DEST/manifest.json; all or nothing:
    the folder is built beside DEST and renamed into place."""
    dest = Path(dest)
    photos = photo_list()
    with tempfile.TemporaryDirectory(prefix=".photos-", dir=dest.parent if dest.parent.exists() else None) as tmp:
        tmp = Path(tmp)
        packages = {name: debian_package(name, tmp / "deb" / name) for name in ("opencv-doc", "mate-backgrounds")}
        roots = _source_paths(packages)
        out = tmp / "out"
        written = []
        for entry in photos:
            src = roots[entry["source"]] / entry["file"]
            if not src.is_file():
                raise PhotoError(f"{entry['source']}: {entry['file']} is missing from the package")
            digest = hashlib.sha256(src.read_bytes()).hexdigest()
            if digest != entry["sha256"]:
                raise PhotoError(
                    f"{entry['source']}: {entry['file']} has SHA-256 {digest}, the list says "
                    f"{entry['sha256']} (another package version?)"
                )
            img = _as_rgb(src)
            if max(img.size) > MAX_SIDE:
                s = MAX_SIDE / max(img.size)
                img = img.resize((round(img.width * s), round(img.height * s)), Image.Resampling.LANCZOS)
            (out / entry["split"]).mkdir(parents=True, exist_ok=True)
            atomic_write_png(out / entry["split"] / f"{entry['name']}.png", img)
            labels, _ = segment(np.asarray(img, dtype=np.float32))
            atomic_write_png(
                out / entry["split"] / f"{entry['name']}.segments.png", Image.fromarray(labels.astype(np.uint16))
            )
            written.append({**entry, "size": [img.height, img.width]})
        atomic_write_bytes(out / "manifest.json", (json.dumps({"photos": written}, indent=1) + "\n").encode())
        if dest.exists():
            shutil.rmtree(dest)
        dest.parent.mkdir(parents=True, exist_ok=True)
        out.rename(dest)
    return written


@dataclass
class Photo:
    name: str
    image: np.ndarray  # float32 [H, W, 3], 0..255
    segments: np.ndarray  # int32 [H, W]: felzenszwalb's regions, 0..count-1
    count: int


def segment(image: np.ndarray, scale: float = 200.0) -> tuple[np.ndarray, int]:
    """The photo's own regions (Felzenszwalb-Huttenlocher), so that depth edges fall on image
    edges. min_size grows with the photo so a large photo does not shatter into slivers."""
    from skimage.segmentation import felzenszwalb

    h, w = image.shape[:2]
    labels = felzenszwalb(image / 255.0, scale=scale, sigma=0.8, min_size=max(50, h * w // 2000))
    return labels.astype(np.int32), int(labels.max()) + 1


def load(root: Path, split: str) -> list[Photo]:
    """The photos of one split of a fetched folder, with their segments."""
    if split not in SPLITS:
        raise PhotoError(f"split {split!r}: one of {', '.join(SPLITS)}")
    root = Path(root)
    manifest = root / "manifest.json"
    if not manifest.is_file():
        raise PhotoError(
            f"{root}: no manifest.json; run scripts/fetch_data.sh (or python -m phasornet.training.photos fetch {root})"
        )
    photos = []
    for entry in json.loads(manifest.read_text())["photos"]:
        if entry["split"] != split:
            continue
        path = root / split / f"{entry['name']}.png"
        seg_path = path.with_name(f"{entry['name']}.segments.png")
        try:
            image = np.asarray(Image.open(path).convert("RGB"), dtype=np.float32)
            labels = np.asarray(Image.open(seg_path), dtype=np.int32)
        except OSError as e:
            raise PhotoError(f"{e.filename or path}: {e.strerror or e}") from None
        if labels.shape != image.shape[:2]:
            raise PhotoError(f"{seg_path}: {labels.shape} labels for a {image.shape[:2]} photo; fetch again")
        photos.append(Photo(entry["name"], image, labels, int(labels.max()) + 1))
    if not photos:
        raise PhotoError(f"{manifest}: no {split} photos")
    return photos


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m phasornet.training.photos", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    f = sub.add_parser("fetch", help="fetch and split the listed photos into DEST")
    f.add_argument("dest", type=Path)
    a = p.parse_args(argv)
    try:
        written = fetch(a.dest)
    except (PhotoError, OSError, subprocess.CalledProcessError) as e:
        print(f"photos: {e}", file=sys.stderr)
        return 1
    counts = {s: sum(e["split"] == s for e in written) for s in SPLITS}
    print(f"photos: {len(written)} photos in {a.dest} ({counts['train']} train, {counts['heldout']} held out)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
