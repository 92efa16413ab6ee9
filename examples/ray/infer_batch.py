#!/usr/bin/env python3
"""Batch inference of a PhasorNet export on a Ray cluster: the pairs of a list (or of two folders)
are spread over actors that each load the model once, in onnxruntime with the PhasorNet
operators, and write each disparity atomically.

    python examples/ray/infer_batch.py --model model.onnx --list pairs.txt [--workers 4] \\
        [--threads 2] [--address auto]
    python examples/ray/infer_batch.py --model model.onnx --left-dir L --right-dir R -o OUT

- `--list`: lines `LEFT RIGHT OUT` as `phasor infer --list` reads them (`#` starts a comment).
  `--left-dir`/`--right-dir`: each left image with the right one of the same name, written to
  `OUT/<name>.pfm` (or `--format npy`).
- `--address`: a running cluster (`ray start --head` on one machine, `ray start --address=HEAD:6379`
  on the others, then `--address auto` on the head), or, without it, a local cluster of
  `--workers` CPUs started for the job. Every node needs the model file, the images and the
  outputs' folder at the same paths (a shared file system), and this Python environment:
  onnxruntime, numpy, Pillow and the `phasornet_ops` wheel (scripts/build_wheel.sh), or
  `--plugin` naming the library on every node.
- Images are read as `phasor infer` reads them, in the same float32 arithmetic (8-bit values
  divided by 255, then multiplied by 255), so that a pair gives `phasor infer --threads T`'s
  disparity bit for bit.
- A pair that fails (an unreadable image, two sizes, a write error) is reported with its reason
  and skipped; every other pair is still written. The exit status is 1 if any pair failed, 2 for
  a bad argument.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np


def read_rgb(path: str) -> np.ndarray:
    """[1, 3, H, W] float32 RGB in 0..255, as phasor infer's reader gives it: 8-bit values
    through f32 v / 255 * 255, 16-bit through v / 65535 * 255, grey replicated, alpha dropped."""
    from PIL import Image

    with Image.open(path) as img:
        if img.mode in ("I;16", "I;16B", "I;16L", "I"):
            unit = np.asarray(img, dtype=np.float32) / np.float32(65535)
            rgb = np.repeat(unit[:, :, None], 3, axis=2)
        else:
            unit = np.asarray(img.convert("RGB"), dtype=np.float32) / np.float32(255)
            rgb = unit
    return np.ascontiguousarray((rgb * np.float32(255)).transpose(2, 0, 1)[None])


def write_disparity(path: str, d: np.ndarray) -> None:
    """.pfm (bottom-to-top rows, little-endian) or .npy, through a temporary file and a rename."""
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with open(tmp, "wb") as f:
            if path.endswith(".npy"):
                np.save(f, d.astype(np.float32))
            else:
                f.write(b"Pf\n%d %d\n-1\n" % (d.shape[1], d.shape[0]))
                f.write(np.flipud(d).astype("<f4").tobytes())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


class Worker:
    """One model per actor: loaded once, then run on every pair the actor is given."""

    def __init__(self, model: str, plugin: str | None, threads: int):
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.enable_mem_pattern = False
        if plugin is None:
            import phasornet_ops

            plugin = phasornet_ops.get_library_path()
        opts.register_custom_ops_library(plugin)
        self.session = ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])

    def run(self, pair: tuple[str, str, str]) -> tuple[tuple[str, str, str], str | None]:
        """(the pair, None) once its output is written, or (the pair, why it failed)."""
        left, right, out = pair
        try:
            lt, rt = read_rgb(left), read_rgb(right)
            if lt.shape != rt.shape:
                return pair, f"{left} is {lt.shape[3]}x{lt.shape[2]} but {right} is {rt.shape[3]}x{rt.shape[2]}"
            (d,) = self.session.run(["disparity"], {"left": lt, "right": rt})
            write_disparity(out, d[0, 0])
            return pair, None
        except Exception as e:  # one bad pair must not stop the others: each is reported
            return pair, f"{type(e).__name__}: {e}"


def pairs_of(a, p) -> list[tuple[str, str, str]]:
    if a.list:
        pairs = []
        for n, line in enumerate(Path(a.list).read_text().splitlines(), 1):
            words = line.split("#")[0].split()
            if not words:
                continue
            if len(words) != 3:
                p.error(f"--list {a.list}:{n}: expected LEFT RIGHT OUT, got {len(words)} fields")
            pairs.append(tuple(words))
        return pairs
    left_dir, right_dir, out = Path(a.left_dir), Path(a.right_dir), Path(a.output)
    for d in (left_dir, right_dir, out):
        if not d.is_dir():
            p.error(f"{d}: no such folder")
    lefts = sorted(x for x in left_dir.iterdir() if x.suffix.lower() in (".png", ".jpg", ".jpeg"))
    return [(str(x), str(right_dir / x.name), str(out / f"{x.stem}.{a.format}")) for x in lefts]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="infer_batch.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--model", required=True, help="a phasor export file, at this path on every node")
    p.add_argument("--plugin", help="libphasornet_ops.so, where the phasornet_ops package is not installed")
    p.add_argument("--list", help="a file of lines LEFT RIGHT OUT")
    p.add_argument("--left-dir", help="the left images")
    p.add_argument("--right-dir", help="the right images, named as the left ones")
    p.add_argument("-o", "--output", help="with --left-dir: the folder the disparities go to")
    p.add_argument("--format", choices=["pfm", "npy"], default="pfm", help="with --left-dir (default pfm)")
    p.add_argument("--workers", type=int, default=2, help="actors, each with its own model (default 2)")
    p.add_argument("--threads", type=int, default=1, help="onnxruntime threads per actor (default 1)")
    p.add_argument("--address", help="a running Ray cluster (auto, or HEAD:6379); default: a local one")
    a = p.parse_args(argv)
    if bool(a.list) == bool(a.left_dir) or (a.left_dir and not (a.right_dir and a.output)):
        p.error("give --list, or --left-dir with --right-dir and -o")
    if not 1 <= a.workers <= 1024 or not 1 <= a.threads <= 64:
        p.error("--workers must be 1 to 1024 and --threads 1 to 64")
    if not Path(a.model).is_file():
        p.error(f"--model {a.model}: no such file")
    pairs = pairs_of(a, p)
    if not pairs:
        p.error("no pairs to run")

    import ray
    from ray.util import ActorPool

    if a.address:
        ray.init(address=a.address, log_to_driver=False)
    else:
        ray.init(num_cpus=a.workers * a.threads, include_dashboard=False, log_to_driver=False)
    started = time.monotonic()
    actor = ray.remote(num_cpus=a.threads)(Worker)
    workers = [actor.remote(os.path.abspath(a.model), a.plugin, a.threads) for _ in range(a.workers)]
    failed = []
    try:
        pool = ActorPool(workers)
        for (left, _, out), error in pool.map_unordered(lambda w, pair: w.run.remote(pair), pairs):
            if error is None:
                print(f"wrote {out}")
            else:
                failed.append(left)
                print(f"infer_batch: {left}: {error}; skipped", file=sys.stderr)
    finally:
        ray.shutdown()
    seconds = time.monotonic() - started
    done = len(pairs) - len(failed)
    print(f"infer_batch: {done} of {len(pairs)} pairs in {seconds:.1f} s on {a.workers} workers", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
