"""Turns a phasor-train run into the checkpoint the toolchain ships: float16 safetensors and a
label saying how it was trained and what it scored.

    .venv/bin/python graphs/phasornet/python/tools/ship_checkpoint.py RUN_DIR... \\
        --eval EVAL.json --sgbm SGBM.json --heldout "phasor synth ..." \\
        --subset-eval EVAL8.json --subset-root ROOT8 --subset-synth "--count 8 ..." \\
        --hours H --machine "..." --out graphs/phasornet/weights/NAME

RUN_DIR: each stage's output folder in training order (their weights.json are kept); the last one's
weights.safetensors is shipped. A shipped checkpoint's label (NAME.json) in their place stands for
all the stages it records, so that a checkpoint trained on from a shipped one keeps its lineage. The
last may be tools/average_weights.py's folder, whose members the summary names. EVAL.json and
SGBM.json: `phasor eval --json` on the held-out set, of the float16 export and of the SGBM baseline.
The subset (the first scenes of the same set) is what tests/python/test_shipped.py re-scores; its
flat EPE is that of predicting each scene's mean ground-truth disparity everywhere. float16 keeps 11
significant bits; the largest relative change it makes to any tensor is printed and recorded (null
for weights that were already float16 when scored). The safetensors metadata records the
architecture, every field resolved, under `phasornet.config`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from phasornet import Config
from phasornet.training import datasets
from phasornet.training.files import atomic_write_bytes
from safetensors.torch import load_file, save


def totals(path: Path) -> dict:
    t = json.loads(path.read_text())["total"]
    return {
        "epe": round(t["epe"], 3),
        "d1": round(t["d1"], 2),
        "bad2": round(t["bad"]["2"], 2),
        "d1_edge": round(t["d1_edge"], 2),
    }


def summary(stages: list[dict], data_note: str, model: dict, sgbm: dict) -> str:
    """The label's one line, which phasor-export writes into the model's metadata."""
    steps = sum(s["steps"] for s in stages)
    averaged = ""
    for i, stage in enumerate(stages):
        if stage.get("trained_by") != "average_weights":  # tools/average_weights.py's stage
            continue
        averaged += ", then averaged: " + " + ".join(f"{m['weight']:g} x {m['weights']}" for m in stage["members"])
        after = sum(s["steps"] for s in stages[i + 1 :])
        if after:
            averaged += f", then {after} more steps"
    return (
        f"trained by phasor-train on {data_note}, {steps} steps on a CPU{averaged}; "
        f"held-out synthetic EPE {model['epe']} px, D1 {model['d1']}% (SGBM: {sgbm['epe']} px, "
        f"{sgbm['d1']}%); not trained on any real dataset of stereo pairs"
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", type=Path, nargs="+")
    p.add_argument("--eval", type=Path, required=True)
    p.add_argument("--sgbm", type=Path, required=True)
    p.add_argument("--heldout", required=True, help="the command that made the held-out set")
    p.add_argument("--hours", type=float, required=True, help="training wall-clock hours, all stages")
    p.add_argument("--machine", required=True)
    p.add_argument("--subset-eval", type=Path, required=True)
    p.add_argument("--subset-root", type=Path, required=True)
    p.add_argument("--subset-synth", required=True, help="phasor synth's arguments for the subset")
    p.add_argument(
        "--data-note",
        required=True,
        help="what the training data was, for the summary (e.g. 'procedural scenes only (...)')",
    )
    p.add_argument(
        "--validation", type=Path, help="phasor eval --json of the float16 export on the held-out-photo scenes"
    )
    p.add_argument("--validation-sgbm", type=Path, help="the same for the SGBM baseline")
    p.add_argument("--validation-set", help="the command that made the held-out-photo scenes")
    p.add_argument("--real", type=Path, help="tools/real_pairs.py score --json of the float16 export (test data)")
    p.add_argument("--selection", type=Path, help="a JSON object: how the step (or average) was chosen")
    p.add_argument("--out", type=Path, required=True, help="path without extension")
    a = p.parse_args(argv)
    if a.runs[-1].suffix == ".json":
        p.error(f"{a.runs[-1]}: the last run is the one shipped, a folder with weights.safetensors")
    state = load_file(a.runs[-1] / "weights.safetensors")
    # weights halved before (as they were scored) are kept as they are; what halving changed was
    # measured against the float32 weights, which this tool no longer sees
    already_half = all(t.dtype == torch.float16 for t in state.values() if t.is_floating_point())
    halved, worst = {}, 0.0
    for name, t in state.items():
        if not t.is_floating_point():
            continue  # num_batches_tracked: phasor-export ignores it
        h = t.half()
        if not torch.isfinite(h).all():
            raise SystemExit(f"{name}: does not fit float16")
        scale = t.abs().max().clamp(min=1e-30)
        worst = max(worst, float((h.float() - t).abs().max() / scale))
        halved[name] = h.contiguous()
    stages = []
    for r in a.runs:
        if r.suffix == ".json":
            try:
                stages += json.loads(r.read_text())["stages"]
            except (OSError, ValueError, KeyError, TypeError) as e:
                p.error(f"{r}: not a shipped checkpoint's label with its stages ({e!r})")
        else:
            stages.append(json.loads((r / "weights.json").read_text()))
    model, sgbm = totals(a.eval), totals(a.sgbm)
    label = {
        "name": a.out.name,
        "summary": summary(stages, a.data_note, model, sgbm),
        "dtype": "float16",
        "float16_largest_relative_change": None if already_half else worst,
        "config": stages[-1]["config"],
        "stages": stages,
        "training": {"wall_hours": a.hours, "machine": a.machine},
        "heldout": {"set": a.heldout, "model": model, "sgbm": sgbm},
    }
    flat_error, flat_pixels = 0.0, 0
    for sample in datasets.samples("middlebury", a.subset_root):
        gt = datasets.load(sample)[2]
        known = gt[np.isfinite(gt)]
        flat_error += float(np.abs(known - known.mean()).sum())
        flat_pixels += known.size
    subset = json.loads(a.subset_eval.read_text())["total"]
    label["heldout"]["first_8"] = {
        "synth": a.subset_synth,
        "epe": round(subset["epe"], 4),
        "d1": round(subset["d1"], 4),
        "flat_epe": round(flat_error / flat_pixels, 3),
    }
    if a.validation:
        if not (a.validation_sgbm and a.validation_set):
            p.error("--validation needs --validation-sgbm and --validation-set")
        label["validation"] = {
            "set": a.validation_set,
            "model": totals(a.validation),
            "sgbm": totals(a.validation_sgbm),
        }
    if a.real:
        table = json.loads(a.real.read_text())
        r4 = lambda d: {pair: {k: round(v, 4) for k, v in m.items()} for pair, m in d.items()}  # noqa: E731
        label["real_pairs"] = {
            "about": "phasor eval (onnxruntime) on the real test pairs of scripts/fetch_data.sh (tools/real_pairs.py); "
            "test data only, never used to train or choose",
            "model": {size: r4(t["phasornet"]) for size, t in table.items()},
            "sgbm": {size: r4(t["sgbm"]) for size, t in table.items()},
        }
    if a.selection:
        try:
            label["selection"] = json.loads(a.selection.read_text())
        except (OSError, ValueError) as e:
            p.error(f"--selection {a.selection}: {e}")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    # every field, resolved, so that phasor-export --weights needs no --config for this file
    architecture = Config.from_dict(label["config"]).metadata()
    atomic_write_bytes(a.out.with_suffix(".safetensors"), save(halved, metadata=architecture))
    atomic_write_bytes(a.out.with_suffix(".json"), (json.dumps(label, indent=2) + "\n").encode())
    size = a.out.with_suffix(".safetensors").stat().st_size
    change = (
        "already float16" if already_half else f"float16 changes any tensor by at most {worst:.2e} of its largest value"
    )
    print(f"{a.out}.safetensors: {len(halved)} tensors, {size / 1e6:.1f} MB; {change}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
