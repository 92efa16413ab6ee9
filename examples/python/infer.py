#!/usr/bin/env python3
"""Run a PhasorNet export on an image pair with Python onnxruntime and the PhasorNet operators.

    pip install phasornet_ops-*.whl      # scripts/build_wheel.sh builds it
    python infer.py --model model.onnx LEFT.png RIGHT.png -o OUT.npy

The operators come from the `phasornet_ops` package (`get_library_path()`), or from `--plugin
libphasornet_ops.so` where it is not installed; a standard-op export (`phasor export --ops
standard`) needs neither. Images: PNG or JPEG through Pillow (8-bit gray, RGB or RGBA, or 16-bit
gray, read as `phasor infer` reads them: RGB in 0..255, gray replicated, alpha dropped, 16 bit
scaled by 255/65535), or .npy arrays (H x W or H x W x 3) without Pillow. The disparity in pixels
is written as an [H, W] float32 .npy, or as a .pfm (bottom-to-top rows, little-endian scale -1).
"""

import argparse
import os
import sys

import numpy as np
import onnxruntime as ort


def read_rgb(path):
    """[1, 3, H, W] float32, RGB in 0..255."""
    if path.endswith(".npy"):
        a = np.load(path)
        if a.ndim == 2:
            a = np.repeat(a[:, :, None], 3, axis=2)
        if a.ndim != 3 or a.shape[2] not in (3, 4):
            raise SystemExit(f"error: {path}: expected an H x W or H x W x 3 array, got {a.shape}")
        scale = 255.0 / 65535.0 if a.dtype == np.uint16 else 1.0
        rgb = a[:, :, :3].astype(np.float64) * scale
        return np.ascontiguousarray(rgb.transpose(2, 0, 1)[None].astype(np.float32))
    try:
        from PIL import Image
    except ImportError:
        raise SystemExit(
            f"error: {path}: reading images needs Pillow (pip install pillow), or give .npy arrays"
        ) from None
    with Image.open(path) as img:
        if img.mode in ("I;16", "I;16B", "I;16L", "I"):
            gray = np.asarray(img, dtype=np.float64) * (255.0 / 65535.0)
            rgb = np.repeat(gray[:, :, None], 3, axis=2)
        else:
            rgb = np.asarray(img.convert("RGB"), dtype=np.float64)
    return np.ascontiguousarray(rgb.transpose(2, 0, 1)[None].astype(np.float32))


def write_disparity(path, d):
    tmp = path + ".tmp"
    if path.endswith(".npy"):
        with open(tmp, "wb") as f:
            np.save(f, d.astype(np.float32))
    elif path.endswith(".pfm"):
        with open(tmp, "wb") as f:
            f.write(b"Pf\n%d %d\n-1\n" % (d.shape[1], d.shape[0]))
            f.write(np.flipud(d).astype("<f4").tobytes())
    else:
        raise SystemExit(f"{path}: the output must end in .npy or .pfm")
    os.replace(tmp, path)  # atomic: no half-written output


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", required=True)
    p.add_argument(
        "--plugin", help="libphasornet_ops.so, where the phasornet_ops package is not installed (custom-op exports)"
    )
    p.add_argument("--threads", type=int, default=0, help="intra-op threads (0: default)")
    p.add_argument(
        "--mem-pattern",
        action="store_true",
        help="keep onnxruntime's memory patterns (about twice the peak memory; for comparison)",
    )
    p.add_argument("left")
    p.add_argument("right")
    p.add_argument("-o", "--output", required=True)
    a = p.parse_args()
    if a.plugin is None:
        try:
            import phasornet_ops

            a.plugin = phasornet_ops.get_library_path()
        except ImportError:
            pass

    for f in (a.model, a.left, a.right) + ((a.plugin,) if a.plugin else ()):
        if not os.path.isfile(f):
            raise SystemExit(f"error: {f}: no such file")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = a.threads
    # Memory patterns pre-plan one buffer per shape seen; without them the peak at 384x1248 is
    # the Rust runtime's (docs/performance.md), at the same speed.
    opts.enable_mem_pattern = a.mem_pattern
    if a.plugin:
        opts.register_custom_ops_library(os.path.abspath(a.plugin))
    try:
        session = ort.InferenceSession(a.model, opts, providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime raises its own exception types
        hint = "" if a.plugin else " (a custom-op export needs the phasornet_ops package or --plugin)"
        raise SystemExit(f"error: cannot load {a.model}: {e}{hint}") from None
    names = [i.name for i in session.get_inputs()]
    if names != ["left", "right"]:
        raise SystemExit(f"error: {a.model} is not a PhasorNet export (inputs {names})")

    left, right = read_rgb(a.left), read_rgb(a.right)
    if left.shape != right.shape:
        raise SystemExit(
            f"error: left {a.left} is {left.shape[3]}x{left.shape[2]} but "
            f"right {a.right} is {right.shape[3]}x{right.shape[2]}"
        )
    (disparity,) = session.run(["disparity"], {"left": left, "right": right})
    write_disparity(a.output, disparity[0, 0])
    print(
        f"wrote {a.output}: {disparity.shape[3]}x{disparity.shape[2]}, "
        f"disparity {disparity.min():.2f} to {disparity.max():.2f} px",
        file=sys.stderr,
    )


if __name__ == "__main__":
    main()
