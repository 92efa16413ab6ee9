"""Why not torch.onnx: exports the twin with torch.onnx.export (TorchScript and dynamo), and
reports what each produced against phasor-export's model on the same weights.

    .venv/bin/python graphs/phasornet/python/tools/torch_onnx_report.py WEIGHTS.safetensors OUT_DIR
        [--phasor-model M.onnx] [--time HxW] [--runs N] [--threads T]

For each exporter: whether it exports, the op types phi and the wavelets became, whether the
inputs keep symbolic N, H, W (and whether the file runs at a second size), the agreement with the
twin, and with --time the onnxruntime latency and peak RSS at that size, each model in its own
child process (the same sitting for all).
"""

from __future__ import annotations

import argparse
import collections
import json
import resource
import subprocess
import sys
import time
import traceback
from pathlib import Path

import numpy as np
import onnx
import torch
from phasornet import OUTPUTS, PhasorNet
from phasornet.sizes import size_type
from safetensors.torch import load_file


def pair(n, h, w, seed=0):
    g = np.random.default_rng(seed)
    left = g.uniform(0, 255, (n, 3, h, w)).astype(np.float32)
    return left, np.roll(left, -4, axis=3)


def export(model, path: Path, dynamo: bool, example) -> dict:
    left, right = (torch.from_numpy(x) for x in pair(*example))
    t0 = time.perf_counter()
    try:
        if dynamo:
            n, h, w = (torch.export.Dim(s, min=1 if s == "N" else 64, max=4096) for s in "NHW")
            shapes = {"dynamic_shapes": {"left": {0: n, 2: h, 3: w}, "right": {0: n, 2: h, 3: w}}}
        else:
            shapes = {"dynamic_axes": {"left": {0: "N", 2: "H", 3: "W"}, "right": {0: "N", 2: "H", 3: "W"}}}
        torch.onnx.export(
            model,
            (left, right),
            str(path),
            dynamo=dynamo,
            opset_version=20,
            input_names=["left", "right"],
            output_names=list(OUTPUTS),
            **shapes,
        )
    except Exception as e:  # the report records whatever the exporter raised
        return {
            "exported": False,
            "seconds": round(time.perf_counter() - t0, 1),
            "error": f"{type(e).__name__}: {str(e).splitlines()[0][:300] if str(e) else ''}",
            "trace_tail": traceback.format_exc().splitlines()[-3:],
        }
    m = onnx.load(str(path))
    ops = collections.Counter(n.op_type for n in m.graph.node)
    dims = {i.name: [d.dim_param or d.dim_value for d in i.type.tensor_type.shape.dim] for i in m.graph.input}
    return {
        "exported": True,
        "seconds": round(time.perf_counter() - t0, 1),
        "nodes": len(m.graph.node),
        "op_types": dict(ops.most_common()),
        "inputs": dims,
        "bytes": path.stat().st_size,
    }


def ort_session(path: Path, threads=0, plugin=None):
    import onnxruntime as ort

    o = ort.SessionOptions()
    o.enable_mem_pattern = False  # the Rust runtime's setting: peak memory at its figure
    if threads:
        o.intra_op_num_threads = threads
    if plugin:
        o.register_custom_ops_library(plugin)
    return ort.InferenceSession(str(path), o, providers=["CPUExecutionProvider"])


def run_ort(path: Path, left, right, threads=0, plugin=None):
    s = ort_session(path, threads, plugin)
    names = [x.name for x in s.get_outputs()]
    return dict(zip(names, s.run(None, {"left": left, "right": right}), strict=True))


def child(args) -> None:
    """Times one model in this process: one session, a warm-up run, then --runs timed runs."""
    h, w = args.size
    left, right = pair(1, h, w)
    t0 = time.perf_counter()
    s = ort_session(Path(args.model), args.threads, args.plugin)
    load = time.perf_counter() - t0
    feed = {"left": left, "right": right}
    s.run(None, feed)
    times = []
    for _ in range(args.runs):
        t = time.perf_counter()
        s.run(None, feed)
        times.append(time.perf_counter() - t)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        json.dumps(
            {
                "load_s": round(load, 2),
                "median_s": round(float(np.median(times)), 2),
                "min_s": round(min(times), 2),
                "peak_mb": round(peak),
            }
        )
    )


def main():
    p = argparse.ArgumentParser()
    p.add_argument("weights", type=Path)
    p.add_argument("out", type=Path)
    p.add_argument("--phasor-model", type=Path, help="phasor-export's model on the same weights (custom ops)")
    p.add_argument("--plugin", default="target/release/libphasornet_ops.so")
    p.add_argument("--time", dest="size", type=size_type(least=(64, 64)), help="HxW to time at")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument(
        "--example",
        type=lambda s: tuple(int(v) for v in s.split("x")),
        default=(2, 64, 256),
        help="NxHxW of the example inputs the exporters trace with",
    )
    p.add_argument("--exporters", default="torchscript,dynamo")
    p.add_argument("--child", dest="model")
    args = p.parse_args()
    if args.model:
        return child(args)
    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    model = PhasorNet().eval()
    model.load_state_dict(load_file(args.weights))
    report = {"torch": torch.__version__, "onnx": onnx.__version__}
    report["example"] = "x".join(map(str, args.example))
    for name in args.exporters.split(","):
        path = args.out / f"{name}.onnx"
        r = export(model, path, name == "dynamo", args.example)
        if r["exported"]:
            for n, h, w in ((1, 64, 128), (1, 96, 160), (2, 64, 256), (1, 64, 256), (1, 384, 1248)):
                left, right = pair(n, h, w)
                with torch.no_grad():
                    want = model(torch.from_numpy(left), torch.from_numpy(right))["disparity"].numpy()
                try:
                    got = run_ort(path, left, right)["disparity"]
                    r[f"max_diff_{n}x{h}x{w}"] = float(np.abs(got - want).max())
                except Exception as e:
                    r[f"max_diff_{n}x{h}x{w}"] = f"{type(e).__name__}: {str(e).splitlines()[0][:200]}"
        report[name] = r
        print(name, json.dumps(r, indent=1)[:3000], flush=True)
    if args.size:
        models = {k: args.out / f"{k}.onnx" for k in args.exporters.split(",") if report[k]["exported"]}
        if args.phasor_model:
            models["phasor-export"] = args.phasor_model
        for k, path in models.items():
            cmd = [
                sys.executable,
                __file__,
                str(args.weights),
                str(args.out),
                "--child",
                str(path),
                "--time",
                "x".join(map(str, args.size)),
                "--runs",
                str(args.runs),
                "--threads",
                str(args.threads),
            ]
            if k == "phasor-export":
                cmd += ["--plugin", args.plugin]
            r = subprocess.run(cmd, capture_output=True, text=True)
            report.setdefault("timing", {})[k] = (
                json.loads(r.stdout.splitlines()[-1]) if r.returncode == 0 else r.stderr[-500:]
            )
            print(k, report["timing"][k], flush=True)
    (args.out / "report.json").write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
