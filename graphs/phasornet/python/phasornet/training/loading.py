"""What phasor-train reads and writes besides its data: `--init` weights into the model (every
misfit named), the parameters each stage trains, and atomic checkpoints."""

from __future__ import annotations

import io
import sys
from pathlib import Path

import torch

from ..config import Config
from ..model import PhasorNet
from .arguments import fail
from .files import atomic_write_bytes


def atomic_save(obj, path: Path) -> None:
    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_weights(model: PhasorNet, path: Path, partial: bool = False, quiet: bool = False) -> list[str]:
    """Loads `path` into `model`; returns the model's tensors the file lacks (only with `partial`).
    Where the file records another architecture than the model's, says which fields differ:
    fine-tuning into another window or max_disp is legitimate, so only a misfit fails."""
    from safetensors import safe_open

    if not Path(path).is_file():  # a FIFO would block the read
        fail(f"--init {path}: missing or not a regular file")
    try:  # one read for the tensors and the record
        with safe_open(str(path), "pt") as f:
            state = {k: f.get_tensor(k) for k in f.keys()}
            metadata = f.metadata()
    except Exception as e:  # safetensors raises its own error types
        fail(f"--init {path}: cannot read safetensors: {e}")
    try:
        recorded = Config.recorded(metadata)
    except ValueError as e:
        fail(f"--init {path}: {e}")
    differ = model.cfg.differences(recorded) if recorded else []
    theirs = f" (the file records another architecture: {', '.join(differ)}; this run vs the file)" if differ else ""
    state = {k: v.float() if v.is_floating_point() else v for k, v in state.items()}
    bad = [(k, int((~torch.isfinite(v)).sum())) for k, v in state.items() if v.is_floating_point()]
    bad = [(k, n) for k, n in bad if n]
    if bad:
        listed = ", ".join(f"{k} ({n} of {state[k].numel()})" for k, n in bad[:5])
        fail(f"--init {path}: {len(bad)} tensors hold NaN or infinite values: {listed}")
    own = model.state_dict()
    for name, value in state.items():  # load_state_dict would raise on the first misfit, unnamed
        if name in own and value.shape != own[name].shape:
            fail(
                f"--init {path}: {name} is {list(value.shape)} in the file and {list(own[name].shape)} in the "
                f"model; weights of another architecture?{theirs} (pass its --config or --variant)"
            )
    result = model.load_state_dict(state, strict=False)
    missing = [k for k in result.missing_keys if not k.endswith("num_batches_tracked")]
    if (missing and not partial) or result.unexpected_keys:
        fail(
            f"--init {path}: does not fit the model: missing {missing[:5]}, unexpected "
            f"{result.unexpected_keys[:5]}{theirs}"
        )
    if not set(state) & set(own):
        fail(f"--init {path}: shares no tensor with the model{theirs}")
    if differ and not quiet:
        print(
            f"phasor-train: note: --init {path} records another architecture than this run's "
            f"({', '.join(differ)}; this run vs the file's phasornet.config); training this run's",
            file=sys.stderr,
        )
    return missing


def trainable(model: PhasorNet, stage: int):
    if stage == 0:
        return list(model.feature.parameters())
    if stage == 2:
        for module in (model.feature, model.c2f):
            module.requires_grad_(False)
    return [p for p in model.parameters() if p.requires_grad]
