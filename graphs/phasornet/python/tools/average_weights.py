"""Averages checkpoints of one lineage, tensor by tensor, into a folder that ship_checkpoint.py
reads as the last stage:

    .venv/bin/python graphs/phasornet/python/tools/average_weights.py OUT_DIR \\
        --member A.safetensors 0.65 "phasornet-real-v1 (the end of stage 2)" \\
        --member B.safetensors 0.35 "the end of stage 4" --config LABEL.json

Each member is a safetensors file with the twin's names, its weight, and the words the label
records for it. The weights must sum to 1, so the average stays on the segment (or simplex)
between the members. Fine-tuning from a shared checkpoint keeps the members in one basin, where
the average is a working network (Wortsman et al., "Model soups", ICML 2022); averaging
unrelated runs gives noise, so the label says where each member came from.

Writes OUT_DIR/weights.safetensors (float32) and OUT_DIR/weights.json: `trained_by`
"average_weights", zero steps, the members, and the architecture from --config (any label or
phasor-train weights.json). BatchNorm's `num_batches_tracked` counters are left out, as
phasor-export ignores them; every other tensor must be floating point in every member, with one
name set and one shape.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import torch
from phasornet import Config
from phasornet.training.files import atomic_write_bytes
from safetensors import SafetensorError
from safetensors.torch import load_file, save


class AverageError(Exception):
    pass


def load_member(path: Path) -> dict[str, torch.Tensor]:
    try:
        tensors = load_file(path)
    except (OSError, SafetensorError) as e:
        raise AverageError(f"{path}: not a readable safetensors file ({e})") from None
    return {k: v for k, v in tensors.items() if not k.endswith("num_batches_tracked")}


def average(members: list[tuple[Path, float]]) -> dict[str, torch.Tensor]:
    """The weighted mean of the members' tensors, in float32 (float16 members are widened first)."""
    if len(members) < 2:
        raise AverageError("--member: give at least two checkpoints to average")
    total = math.fsum(w for _, w in members)
    for path, w in members:
        if not 0.0 < w <= 1.0:
            raise AverageError(f"--member {path}: weight {w} is not in (0, 1]")
    if abs(total - 1.0) > 1e-9:
        raise AverageError(f"--member: the weights sum to {total:.6g}, not 1")
    first_path, first, mean = None, None, {}
    for path, w in members:
        tensors = load_member(path)
        if first is None:
            first_path, first = path, tensors
        elif tensors.keys() != first.keys():
            missing = sorted(first.keys() - tensors.keys())
            extra = sorted(tensors.keys() - first.keys())
            raise AverageError(
                f"{path}: its tensors differ from {first_path}'s (missing {missing[:3]}, extra {extra[:3]}, "
                f"{len(missing)} and {len(extra)} in all)"
            )
        for name, t in tensors.items():
            if t.shape != first[name].shape:
                raise AverageError(
                    f"{path}: tensor {name} has shape {list(t.shape)}, {first_path} has {list(first[name].shape)}"
                )
            if not t.is_floating_point():
                raise AverageError(f"{path}: tensor {name} is {t.dtype}, not floating point")
            mean[name] = mean[name] + w * t.float() if name in mean else w * t.float()
    return {k: v.contiguous() for k, v in mean.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", type=Path)
    p.add_argument(
        "--member",
        nargs=3,
        action="append",
        required=True,
        metavar=("SAFETENSORS", "WEIGHT", "WHAT"),
        help="a checkpoint, its weight, and what it is (recorded in the label)",
    )
    p.add_argument("--config", type=Path, required=True, help="a label or weights.json with the architecture")
    a = p.parse_args(argv)
    try:
        members, label_members = [], []
        for path, weight, what in a.member:
            try:
                members.append((Path(path), float(weight)))
            except ValueError:
                raise AverageError(f"--member {path}: weight {weight!r} is not a number") from None
            label_members.append({"weights": what, "weight": members[-1][1]})
        try:
            config = json.loads(a.config.read_text())["config"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise AverageError(f"--config {a.config}: no architecture read ({type(e).__name__}: {e})") from None
        mean = average(members)
        label = {
            "trained_by": "average_weights",
            "steps": 0,
            "members": label_members,
            "config": config,
        }
        a.out.mkdir(parents=True, exist_ok=True)
        try:  # the metadata holds every field, so a field added later cannot change its meaning
            architecture = Config.from_dict(config).metadata()
        except (ValueError, TypeError) as e:
            raise AverageError(f"--config {a.config}: {e}") from None
        atomic_write_bytes(a.out / "weights.safetensors", save(mean, metadata=architecture))
        atomic_write_bytes(a.out / "weights.json", (json.dumps(label, indent=2) + "\n").encode())
    except (AverageError, OSError) as e:
        print(f"average_weights: {e}", file=sys.stderr)
        return 2
    print(f"{a.out}/weights.safetensors: {len(mean)} tensors averaged from {len(members)} checkpoints")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
