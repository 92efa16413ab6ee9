"""Times a standard-op PhasorNet export on onnxruntime's GPU providers and checks it against the
CPU on the same input:

    phasor-export standard.onnx --ops standard [--weights W.safetensors]
    python graphs/phasornet/python/tools/gpu_bench.py standard.onnx [--provider cuda,tensorrt] \\
        [--size 384x1248] [--runs 20] [--warmup 3] [--json gpu.json]

- The standard export, because the plugin's kernels run on the CPU: on a GPU provider they would
  copy every FFT and wavelet tensor to the host and back. A model with `ai.phasornet` nodes is
  refused with that reason.
- `cuda` is onnxruntime-gpu's CUDAExecutionProvider, timed with TF32 off (the agreement check)
  and on (cuDNN's default speed path, reported beside it). `tensorrt` is the TensorRT provider
  where the wheel has it; its engine build is the first run's cost. `cpu` rehearses the whole
  script on a machine without a GPU (the tests run it so), timed like the others.
- A provider onnxruntime does not offer is a clear error and exit status 2, naming the providers
  it does offer and the wheel that brings CUDA: nothing falls back to the CPU silently (onnxruntime
  itself would, and the figure would be a CPU's).
- Agreement: each provider's disparity against the CPU provider's on the same input, as `phasor
  check` measures it: max |difference| / max |CPU disparity|, failing above `--tolerance`
  (default 1e-5, `phasor check`'s). TF32 rounds inputs to 10 mantissa bits, so only the TF32-off
  run is held to it; the TF32 run's figure is reported.
- The input is a seeded random-texture pair 8 px apart: a trained model's disparity is near 8
  there, far from the zeros a broken provider tends to return.

The JSON records the device (from `nvidia-smi` where there is one), onnxruntime's version and
providers, and per provider: load seconds, first run, median, min and max ms, and the agreement.
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

# run as a script on a GPU host without the package installed: the package beside this folder
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from phasornet.sizes import size_type  # noqa: E402 (after the path it is found on)
from phasornet.training.files import atomic_write_bytes  # noqa: E402

PROVIDERS = {
    "cuda": "CUDAExecutionProvider",
    "tensorrt": "TensorrtExecutionProvider",
    "cpu": "CPUExecutionProvider",
}
CUSTOM_DOMAIN = "ai.phasornet"


class BenchError(Exception):
    """What the user gets, with exit status 2."""


def custom_nodes(model: Path) -> list[str]:
    """The model's `ai.phasornet` nodes (empty without the onnx package: onnxruntime then says)."""
    try:
        import onnx
    except ImportError:
        return []
    try:
        graph = onnx.load(str(model), load_external_data=False).graph
    except Exception as e:  # onnx raises DecodeError, OSError, ValueError
        raise BenchError(f"{model}: not a readable ONNX model ({e})") from None
    return [f"{n.name or '(unnamed)'} ({n.op_type})" for n in graph.node if n.domain == CUSTOM_DOMAIN]


def stereo_pair(h: int, w: int, shift: int = 8, seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """A blocky random texture seen from two cameras `shift` px apart, 0..255, [1, 3, H, W]:
    left[x] = right[x - shift], a fronto-parallel plane at disparity `shift`."""
    rng = np.random.default_rng(seed)
    base = rng.uniform(0, 255, size=(3, h // 4 + 2, (w + shift) // 4 + 2)).astype(np.float32)
    big = np.repeat(np.repeat(base, 4, axis=1), 4, axis=2)[:, :h, : w + shift]
    left = np.ascontiguousarray(big[None, :, :, :w])
    right = np.ascontiguousarray(big[None, :, :, shift:])
    return left, right


def device_name() -> str | None:
    smi = shutil.which("nvidia-smi")
    if not smi:
        return None
    try:
        out = subprocess.run(
            [smi, "--query-gpu=name,memory.total,driver_version", "--format=csv,noheader"],
            capture_output=True,
            text=True,
            timeout=30,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() or None


def session(ort, model: Path, provider: str, options: dict, threads: int):
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.log_severity_level = 3
    try:
        s = ort.InferenceSession(str(model), so, providers=[(provider, options)])
    except Exception as e:  # onnxruntime raises its own Fail/InvalidGraph/... types
        raise BenchError(f"{model}: onnxruntime cannot load it on {provider}: {e}") from None
    # onnxruntime falls back to the CPU when a provider fails to initialise; a figure taken so
    # would be a CPU's
    if s.get_providers()[0] != provider:
        raise BenchError(
            f"{provider} did not initialise (onnxruntime fell back to {s.get_providers()}); "
            "check the CUDA and cuDNN libraries onnxruntime-gpu was built for"
        )
    names = [i.name for i in s.get_inputs()]
    if names != ["left", "right"] or "disparity" not in [o.name for o in s.get_outputs()]:
        raise BenchError(f"{model}: not a PhasorNet export (inputs {names}, no `disparity` output)")
    return s


def time_runs(s, feed: dict, warmup: int, runs: int) -> dict:
    t = time.perf_counter()
    out = s.run(["disparity"], feed)[0]
    first = (time.perf_counter() - t) * 1e3
    for _ in range(max(warmup - 1, 0)):
        s.run(["disparity"], feed)
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        s.run(["disparity"], feed)
        times.append((time.perf_counter() - t) * 1e3)
    return {
        "first_run_ms": round(first, 3),
        "median_ms": round(float(np.median(times)), 3),
        "min_ms": round(min(times), 3),
        "max_ms": round(max(times), 3),
        "runs_ms": [round(v, 3) for v in times],
        "disparity": out,
    }


def agreement(got: np.ndarray, reference: np.ndarray) -> float:
    """max |got - reference| / max |reference|; a NaN anywhere counts as an infinite error."""
    if got.shape != reference.shape:
        raise BenchError(f"disparity shape {got.shape}, the CPU gave {reference.shape}")
    if not np.all(np.isfinite(got)):
        return float("inf")
    scale = float(np.max(np.abs(reference)))
    return float(np.max(np.abs(got.astype(np.float64) - reference))) / max(scale, 1e-30)


def bench(a) -> dict:
    try:
        import onnxruntime as ort
    except ImportError:
        raise BenchError("no onnxruntime in this Python: pip install onnxruntime-gpu") from None
    if not a.model.is_file():
        raise BenchError(f"{a.model}: no such model file")
    custom = custom_nodes(a.model)
    if custom:
        raise BenchError(
            f"{a.model} has {len(custom)} {CUSTOM_DOMAIN} nodes ({', '.join(custom[:3])}, ...), whose "
            "kernels run on the CPU only; export the standard form: phasor-export M.onnx --ops standard"
        )
    offered = ort.get_available_providers()
    for p in a.provider:
        if PROVIDERS[p] not in offered:
            raise BenchError(
                f"--provider {p}: this onnxruntime ({ort.__version__}, {Path(ort.__file__).parent}) has no "
                f"{PROVIDERS[p]}; it offers {', '.join(offered)}. The GPU providers come with the "
                "onnxruntime-gpu wheel (pip install onnxruntime-gpu, built for your CUDA major version) "
                "in place of onnxruntime"
            )
    h, w = a.size
    left, right = stereo_pair(h, w)
    feed = {"left": left, "right": right}
    reference = session(ort, a.model, "CPUExecutionProvider", {}, a.cpu_threads).run(["disparity"], feed)[0]
    if float(np.std(reference)) < 1e-3:
        print("gpu_bench: the CPU's disparity is flat (seeded weights?); the agreement check is weak", file=sys.stderr)
    runs = []
    for p in a.provider:
        configs = {"cuda": [("tf32 off", {"use_tf32": "0"}), ("tf32 on", {"use_tf32": "1"})]}.get(p, [("", {})])
        for label, options in configs:
            t = time.perf_counter()
            s = session(ort, a.model, PROVIDERS[p], options, a.cpu_threads)
            load = time.perf_counter() - t
            r = time_runs(s, feed, a.warmup, a.runs)
            err = agreement(r.pop("disparity"), reference)
            held = label != "tf32 on"
            r.update(
                provider=PROVIDERS[p],
                options=options,
                load_seconds=round(load, 3),
                agreement=err,
                held_to_tolerance=held,
                ok=(err <= a.tolerance) if held else None,
            )
            name = f"{PROVIDERS[p]}{f' ({label})' if label else ''}"
            verdict = ("ok" if r["ok"] else "FAIL") if held else "reported only"
            print(
                f"{name}: load {load:.2f} s, first run {r['first_run_ms']:.1f} ms, median {r['median_ms']:.2f} ms "
                f"(min {r['min_ms']:.2f}, max {r['max_ms']:.2f}, {a.runs} runs); "
                f"vs the CPU {err:.2e} of max |disparity| ({verdict})"
            )
            runs.append(r)
            del s
    return {
        "model": str(a.model),
        "size": [h, w],
        "device": device_name(),
        "host": platform.processor() or platform.machine(),
        "onnxruntime": ort.__version__,
        "providers_offered": offered,
        "cpu_threads": a.cpu_threads,
        "tolerance": a.tolerance,
        "warmup": a.warmup,
        "results": runs,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("model", type=Path, help="a standard-op export (phasor-export --ops standard)")
    p.add_argument(
        "--provider",
        type=lambda t: [v.strip() for v in t.split(",")],
        default=["cuda"],
        help="comma-separated: cuda, tensorrt, cpu (default cuda)",
    )
    p.add_argument(
        "--size",
        type=size_type(least=(16, 16), most=(4096, 4096)),
        default=(384, 1248),
        help="HxW, 16 to 4096 a side (default 384x1248)",
    )
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--warmup", type=int, default=3, help="untimed runs after the first, counted with it")
    p.add_argument("--cpu-threads", type=int, default=2, help="threads of the CPU reference and of --provider cpu")
    p.add_argument("--tolerance", type=float, default=1e-5)
    p.add_argument("--json", type=Path)
    a = p.parse_args(argv)
    for v in a.provider:
        if v not in PROVIDERS:
            p.error(f"--provider {v!r}: expected one of {', '.join(PROVIDERS)}")
    if not 1 <= a.runs <= 1000:
        p.error(f"--runs {a.runs}: expected 1 to 1000")
    if not 1 <= a.warmup <= 1000:
        p.error(f"--warmup {a.warmup}: expected 1 to 1000 (the first run is always untimed)")
    if not (np.isfinite(a.tolerance) and a.tolerance >= 0):
        p.error(f"--tolerance {a.tolerance}: expected a finite number >= 0")
    if a.cpu_threads < 1:
        p.error(f"--cpu-threads {a.cpu_threads}: expected at least 1")
    try:
        report = bench(a)
    except BenchError as e:
        print(f"gpu_bench: {e}", file=sys.stderr)
        return 2
    if a.json:
        try:
            atomic_write_bytes(a.json, (json.dumps(report, indent=1) + "\n").encode())
        except OSError as e:
            print(f"gpu_bench: cannot write {a.json}: {e.strerror}", file=sys.stderr)
            return 2
    failed = [r["provider"] for r in report["results"] if r["ok"] is False]
    if failed:
        print(f"gpu_bench: {', '.join(failed)} disagree with the CPU beyond {a.tolerance:g}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
