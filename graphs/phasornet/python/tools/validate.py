"""Scores a phasor-train run's latest checkpoint, for the curve of score against steps:

    .venv/bin/python graphs/phasornet/python/tools/validate.py RUN_DIR [--variant lite] \\
        --validation data/val-photo [--synthetic DIR] [--real data/real]

- `--validation`: the held-out-photo scenes (`python -m phasornet.training.photo_scenes write`),
  the set checkpoints are chosen by;
- `--synthetic`: the old procedural held-out scenes (`phasor synth`), which must not get worse;
- `--real`: the real test pairs, RECORDED ONLY: never read this column to choose a checkpoint,
  a step or a setting.

Appends one JSON line per call to RUN_DIR/validation.jsonl: the step, and each set's EPE and D1
(onnxruntime, 2 threads). The checkpoint's weights are exported through `phasor-export --weights`
exactly as a user would, and kept as RUN_DIR/validated/step_N.safetensors, so that the step the
validation set picks can be shipped after later checkpoints have replaced it.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import torch
from phasornet import Config
from phasornet.training.files import atomic_write_bytes
from phasornet.training.photos import PhotoError
from real_pairs import phasor_eval  # this folder, on the path when run as a script
from safetensors.torch import save

ROOT = Path(__file__).resolve().parents[4]
RELEASE = ROOT / "target" / "release"


def evaluate(model: Path, root: Path, threads: int) -> dict:
    try:
        report = phasor_eval(
            ["--model", str(model), "--dataset", "middlebury", "--root", str(root), "--threads", str(threads)]
        )
    except PhotoError as e:
        raise SystemExit(f"validate: {e}") from None
    total = {"epe": round(report["total"]["epe"], 4), "d1": round(report["total"]["d1"], 3)}
    total["images"] = {i["image"]: {"epe": round(i["epe"], 3), "d1": round(i["d1"], 2)} for i in report["images"]}
    return total


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", type=Path)
    p.add_argument("--variant", default="default", help="for a checkpoint without its configuration")
    p.add_argument("--validation", type=Path, required=True)
    p.add_argument("--synthetic", type=Path)
    p.add_argument("--real", type=Path)
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args()
    ckpt = a.run / "checkpoint.pt"
    if not ckpt.is_file():
        p.error(f"{ckpt}: no checkpoint")
    state = torch.load(ckpt, map_location="cpu", weights_only=True)
    kept = a.run / "validated"
    kept.mkdir(exist_ok=True)
    weights = kept / f"step_{state['step']}.safetensors"
    # the architecture travels with the kept weights, as phasor-train's own files carry it
    architecture = Config.from_dict(state["config"]).metadata() if "config" in state else None
    # written as phasor-train writes its weights: whole or not at all
    atomic_write_bytes(weights, save({k: v.contiguous() for k, v in state["model"].items()}, metadata=architecture))
    with tempfile.TemporaryDirectory() as tmp:
        model = Path(tmp) / "m.onnx"
        # the kept weights record the architecture the run trained (d_init_window included), and
        # phasor-export exports it; --variant only for a checkpoint from before checkpoints held it
        variant = [] if architecture else ["--variant", a.variant]
        run = subprocess.run(
            [str(RELEASE / "phasor-export"), str(model), *variant, "--weights", str(weights)],
            capture_output=True,
            text=True,
        )
        if run.returncode != 0:
            raise SystemExit(f"validate: phasor-export: {run.stderr.strip()}")
        record = {"step": state["step"], "validation": evaluate(model, a.validation, a.threads)}
        if a.synthetic:
            record["synthetic"] = evaluate(model, a.synthetic, a.threads)
        if a.real:
            record["real_recorded_only"] = {
                size: evaluate(model, a.real / size, a.threads) for size in ("half", "third")
            }
    with open(a.run / "validation.jsonl", "a") as f:
        f.write(json.dumps(record) + "\n")
    brief = {k: {"epe": v["epe"], "d1": v["d1"]} for k, v in record.items() if isinstance(v, dict) and "epe" in v}
    print(json.dumps({"step": record["step"], **brief}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
