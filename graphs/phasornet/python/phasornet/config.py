"""The architecture's open choices, with the defaults of the 5.3M-parameter model.

The same fields, defaults and JSON form as `graphs/phasornet/src/config.rs` (`phasor-export
--config`), so one file configures the export and the twin.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path


@dataclasses.dataclass
class Config:
    max_disp: int = 192
    feature_channels: int = 32
    feature_blocks: tuple[int, int, int] = (1, 2, 4)
    feature_heads: tuple[int, int, int] = (1, 2, 4)
    ffn_factor: float = 2.66
    cvr_channels: int = 88
    cvr_full_channels: int = 32
    refine_channels: int = 32
    refine_heads: tuple[int, int, int, int] = (1, 2, 4, 8)
    stream1_channels: int = 16
    odconv_kernels: int = 4
    wavelet: str = "db3"

    @classmethod
    def from_dict(cls, d: dict) -> "Config":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown configuration fields: {', '.join(unknown)}")
        d = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**d)

    @classmethod
    def load(cls, path: str | Path) -> "Config":
        try:
            return cls.from_dict(json.loads(Path(path).read_text()))
        except (OSError, ValueError, TypeError) as e:
            raise ValueError(f"configuration {path}: {e}") from None

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    def ffn_hidden(self, channels: int) -> int:
        # the export computes this in float32; the products differ from float64 only far from an integer
        return int(channels * self.ffn_factor)
