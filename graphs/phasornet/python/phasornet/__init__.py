"""PhasorNet in PyTorch: the readable twin of `phasor-export`'s graph, with the same parameter
names and layouts (`state_dict()` is what `phasor-export --save-weights` writes), the EHR loss and
the trainer."""

from .config import VARIANTS, Config

__all__ = ["Config", "OUTPUTS", "PhasorNet", "VARIANTS"]


def __getattr__(name: str):
    # the model (and torch) loads on first use, so that `phasornet.sizes` and the file helpers
    # serve tools that run without torch, such as tools/gpu_bench.py on a GPU host
    if name in ("OUTPUTS", "PhasorNet"):
        from . import model

        return getattr(model, name)
    raise AttributeError(f"module 'phasornet' has no attribute {name!r}")
