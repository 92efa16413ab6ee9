"""phasor-train's command line: every argument checked as it is parsed, with its rule in the
message, and `fail`, the one-line refusal with exit 2."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path
from typing import NoReturn

from ..config import VARIANTS
from ..sizes import size_type
from . import datasets

# --crop: multiples of the model's coarsest stride (32), at least 64 a side
crop_size = size_type(least=(64, 64), multiple=32)


def number(kind=float, low=None, high=None, low_open=False, high_open=False):
    """An argparse type: a finite number within [low, high] (or open at either end), checked as
    the arguments are parsed, before anything is allocated or written."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {'a whole number' if kind is int else 'a number'}"
            ) from None
        if kind is float and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text}: must be finite")
        if (low is not None and (value < low or (low_open and value == low))) or (
            high is not None and (value > high or (high_open and value == high))
        ):
            raise argparse.ArgumentTypeError(f"{text}: must be {rule(low, high, low_open, high_open)}")
        return value

    return parse


def rule(low, high, low_open, high_open) -> str:
    if high is None:
        return f"{'above' if low_open else 'at least'} {low:g}"
    return f"{'above' if low_open else 'at least'} {low:g} and {'below' if high_open else 'at most'} {high:g}"


MAX_THREADS = 4 * (os.cpu_count() or 1)  # as the Rust tools' --threads


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="phasor-train",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n\n".join(__doc__.split("\n\n")[1:]),
    )
    p.add_argument("out", type=Path, help="output folder (checkpoint, log, weights)")
    p.add_argument(
        "--stage",
        type=int,
        choices=(0, 1, 2),
        default=1,
        help="0: feature warm-up on the cost volume; 1, 2: the paper's stages (default 1)",
    )
    p.add_argument(
        "--cost-volume-loss",
        type=number(float, 0, 1000),
        default=0.0,
        metavar="W",
        help="stage 1: add W x the stage-0 cross-entropy to L_total, 0 to 1000 (default 0, the paper's loss)",
    )
    p.add_argument(
        "--fine-volume-loss",
        type=number(float, 0, 1000),
        default=0.0,
        metavar="W",
        help="stage 1: add W x the cross-entropy of the finest volume (d_init's, losses.fine_volume_loss) "
        "to L_total, 0 to 1000 (default 0)",
    )
    p.add_argument(
        "--steps", type=number(int, 1, 10**7), default=7000, help="optimiser steps in all, 1 to 1e7 (default 7000)"
    )
    p.add_argument(
        "--batch",
        type=number(int, 2, 1024),
        default=4,
        help="pairs per step, 2 (BatchNorm in ODConv) to 1024; under torchrun the global batch",
    )
    p.add_argument("--crop", type=crop_size, default=(64, 128), help="training crop HxW, multiples of 32")
    p.add_argument(
        "--data",
        default="procedural",
        help="procedural; photo-layered:PHOTOS or photo-warp:PHOTOS (scenes made from the training "
        "photos of a scripts/fetch_data.sh folder); indoor:PHOTOS (rooms with plain walls, indoor.py, "
        "its posters and desks from those photos); indoor-near:PHOTOS (rooms a step away, the back wall at "
        "20-110 px at VGA); or NAME:ROOT with NAME one of "
        + ", ".join(datasets.NAMES)
        + " (layouts as in docs/eval.md, their training parts); several comma-separated",
    )
    p.add_argument(
        "--data-max-disp",
        type=number(float, 0, low_open=True),
        default=48.0,
        help="largest disparity of the procedural scenes in pixels (default 48)",
    )
    p.add_argument(
        "--photo-max-disp",
        type=number(float, 0, low_open=True),
        default=160.0,
        help="the photo scenes' largest disparity in pixels (each scene's top is log-uniform up to "
        "it); below the crop width and the model's max_disp (default 160)",
    )
    p.add_argument(
        "--camera-effects",
        type=number(float, 0, 1),
        default=0.0,
        metavar="P",
        help="probability that a photo scene's right view gets another camera's effects "
        "(camera.py: gain, gamma, noise, blur, JPEG, a slight misrectification), and that an indoor "
        "scene's two views get a stereo camera's (camera.pair: grey, exposure, vignetting, noise); default 0",
    )
    p.add_argument(
        "--bf16",
        action="store_true",
        help="bfloat16 autocast for the forward pass (CPUs with AMX or AVX512-BF16, and GPUs)",
    )
    p.add_argument(
        "--channels-last",
        action="store_true",
        help="channels-last memory for the 4-D convs and the inputs (faster with --bf16 on CPUs)",
    )
    p.add_argument(
        "--lr",
        type=number(float, 0, 1, low_open=True),
        default=2e-4,
        help="OneCycle's peak learning rate, above 0 and at most 1 (default 2e-4)",
    )
    p.add_argument(
        "--warmup",
        type=number(float, 0, 1, low_open=True, high_open=True),
        default=0.05,
        help="fraction of the steps spent warming up, strictly between 0 and 1 (default 0.05)",
    )
    p.add_argument("--weight-decay", type=number(float, 0, 1), default=1e-4, help="AdamW's, 0 to 1 (default 1e-4)")
    p.add_argument("--config", type=Path, help="architecture JSON, as for phasor-export --config")
    p.add_argument("--variant", choices=VARIANTS, help="a named configuration, as for phasor-export --variant")
    p.add_argument("--init", type=Path, help="start from these safetensors weights (stage 2: stage 1's)")
    p.add_argument(
        "--init-partial",
        action="store_true",
        help="let the model have tensors that --init lacks; they keep their fresh initialisation and are "
        "listed in weights.json (a variant that adds modules, such as half-refine from default weights)",
    )
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    p.add_argument(
        "--threads",
        type=number(int, 0, MAX_THREADS),
        default=0,
        help=f"CPU threads, 0 (one per core) to {MAX_THREADS} (4 per core)",
    )
    p.add_argument("--seed", type=number(int, 0, 2**63 - 1), default=0, help="0 to 2^63-1 (default 0)")
    p.add_argument(
        "--checkpoint-every", type=number(int, 1), default=50, help="steps between checkpoints, at least 1 (default 50)"
    )
    p.add_argument(
        "--until",
        type=number(int, 1),
        metavar="STEP",
        help="stop after this step (checkpointed) without finishing, 1 to --steps: a run split across sittings",
    )
    p.add_argument(
        "--export-checkpoint",
        action="store_true",
        help="write weights.safetensors and weights.json from OUT's checkpoint as it stands, "
        "without training (the label gives the step reached and the steps planned)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar (logs still written)")
    p.add_argument("--debug", action="store_true", help="show the Python traceback of an unexpected error")
    return p


def fail(message: str) -> NoReturn:
    print(f"phasor-train: {message}", file=sys.stderr)
    raise SystemExit(2)
