"""PhasorNet in PyTorch: the readable twin of `phasor-export`'s graph, with the same parameter
names and layouts (`state_dict()` is what `phasor-export --save-weights` writes), the EHR loss and
the trainer."""

from .config import VARIANTS, Config
from .model import OUTPUTS, PhasorNet

__all__ = ["Config", "OUTPUTS", "PhasorNet", "VARIANTS"]
