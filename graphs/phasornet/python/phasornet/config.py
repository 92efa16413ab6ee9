"""The architecture's open choices, with the defaults of the 5.3M-parameter model.

The same fields, defaults and JSON form as `graphs/phasornet/src/config.rs` (`phasor-export
--config`), so one file configures the export and the twin.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

# The d_init window of the named variants, as config.rs has it: the shipped default and lite
# checkpoints were trained with it (half-refine keeps 0, as its measured run was trained). The
# field's own default stays 0 (the paper's soft-argmin): a configuration written before the field
# existed means 0.
DEFAULT_VARIANT_WINDOW = 8

# The safetensors metadata key under which phasor-train and the shipping tools record the
# architecture of the weights (this class's JSON), as weights.rs reads it.
CONFIG_METADATA_KEY = "phasornet.config"

# The shipped default architecture, the paper's ablations of it, and a light model for CPUs.
VARIANTS = ("default", "no-pac", "no-wqa", "no-cdga", "symmetric-wqa", "lite", "half-refine")


def _unique_keys(pairs: list[tuple[str, object]]) -> dict:
    """A JSON object, refusing a key given twice (json keeps the last silently), as phasor-export
    does."""
    out = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"the key {key!r} is given twice")
        out[key] = value
    return out


@dataclasses.dataclass
class Config:
    """The field defaults are the paper's model as the paper gives it; `Config.variant("default")`
    is the shipped default architecture, which adds `d_init_window` 8. A file that names no variant
    builds on the field defaults, so every weights.json written before a field existed keeps its
    meaning."""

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
    phase: bool = True  # False: the "w/o PAC" ablation, plain cross-attention
    wqa: str = "asymmetric"  # "symmetric": Q, K and V from wavelets; "none": Restormer's attention
    cdga: bool = True  # False: the "w/o CDGA" ablation, the skip ungated
    refine_scale: int = 1  # 2: the last volume and GCFRM at 1/2, then a convex upsampling (not in the paper)
    # r > 0: d_init is the soft-argmin over the 2r + 1 hypotheses around the most likely one, so a
    # two-peaked volume at a depth edge gives one of its depths, not their mean (not in the paper)
    d_init_window: int = 0

    @classmethod
    def variant(cls, name: str) -> Config:
        """The named configurations, as `phasor-export --variant` has them."""
        presets: dict[str, dict] = {
            "default": {},
            "no-pac": {"phase": False},
            "no-wqa": {"wqa": "none"},
            "no-cdga": {"cdga": False},
            "symmetric-wqa": {"wqa": "symmetric"},
            "lite": {
                "feature_channels": 16,
                "feature_blocks": (1, 1, 2),
                "cvr_channels": 36,
                "cvr_full_channels": 16,
                "refine_channels": 16,
                "stream1_channels": 8,
            },
            "half-refine": {"d_init_window": 0, "refine_scale": 2},  # its measured run had the paper's soft-argmin
        }
        if name not in presets:
            raise ValueError(f"unknown variant {name!r}; the variants are {', '.join(VARIANTS)}")
        return dataclasses.replace(cls(d_init_window=DEFAULT_VARIANT_WINDOW), **presets[name])

    @classmethod
    def from_dict(cls, d: dict, base: str | None = None) -> Config:
        d = dict(d)
        named = d.pop("variant", None)
        if named and base:
            raise ValueError(f"names a variant, and so does the command line ({base!r}); give one")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown configuration fields: {', '.join(unknown)}")
        d = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        if d.get("wqa", "asymmetric") not in ("asymmetric", "symmetric", "none"):
            raise ValueError(f"wqa must be asymmetric, symmetric or none, got {d['wqa']!r}")
        if d.get("refine_scale", 1) not in (1, 2):
            raise ValueError(f"refine_scale must be 1 or 2, got {d['refine_scale']!r}")
        window = d.get("d_init_window", 0)
        if type(window) is not int or not 0 <= window < 2**31:
            raise ValueError(f"d_init_window must be a whole number from 0 to 2^31 - 1, got {window!r}")
        over = cls.variant(named or base) if (named or base) else cls()
        return dataclasses.replace(over, **d)

    @classmethod
    def load(cls, path: str | Path, base: str | None = None) -> Config:
        path = Path(path)
        # a FIFO would block the read; a configuration is a few hundred bytes
        if path.exists() and not path.is_file():
            raise ValueError(f"configuration {path}: is not a regular file")
        if path.is_file() and path.stat().st_size > 1 << 20:
            raise ValueError(f"configuration {path}: is over 1 MiB, not a configuration")
        try:
            return cls.from_json(path.read_text(), base)
        except (OSError, ValueError) as e:
            raise ValueError(f"configuration {path}: {e}") from None

    @classmethod
    def from_json(cls, text: str, base: str | None = None) -> Config:
        """A configuration's JSON text, as config.rs's `from_json` reads it: a key given twice,
        a deep nesting or a misfit field is a ValueError."""
        try:
            return cls.from_dict(json.loads(text, object_pairs_hook=_unique_keys), base)
        except RecursionError:
            raise ValueError("nested too deeply to be a configuration") from None
        except TypeError as e:  # from_dict of JSON that is not an object
            raise ValueError(str(e)) from None

    def metadata(self) -> dict[str, str]:
        """The safetensors metadata that records this architecture, every field given, as
        phasor-export --weights reads it."""
        return {CONFIG_METADATA_KEY: json.dumps(self.to_dict())}

    def differences(self, other: Config) -> list[str]:
        """`name: this vs other` for each field where the two differ, by field name, as
        config.rs's `differences` writes them."""
        a, b = self.to_dict(), other.to_dict()
        return [f"{k}: {json.dumps(a[k])} vs {json.dumps(b[k])}" for k in sorted(a) if a[k] != b[k]]

    @classmethod
    def recorded(cls, metadata: dict[str, str] | None) -> Config | None:
        """The architecture a safetensors file's metadata records (`metadata()`), or None where
        it records none; ValueError where the record is not a configuration."""
        text = (metadata or {}).get(CONFIG_METADATA_KEY)
        if text is None:
            return None
        try:
            return cls.from_json(text)
        except ValueError as e:
            raise ValueError(f"{CONFIG_METADATA_KEY}: {e}") from None

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    def ffn_hidden(self, channels: int) -> int:
        # the export computes this in float32; the products differ from float64 only far from an integer
        return int(channels * self.ffn_factor)
