"""PhasorNet's custom ONNX operators for onnxruntime: `get_library_path()` for
`SessionOptions.register_custom_ops_library`, and `Stereo`, a session over a `phasor export`
model that takes numpy images and gives the disparity in pixels.

The images are read as `phasor infer` reads them: RGB in 0..255 (a grey H x W image replicated to
three channels, 16-bit values scaled by 255/65535), so the same pair gives the same disparity."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = ["Stereo", "get_library_path"]
__version__ = "0.1.0"

_LIBRARY = Path(__file__).resolve().with_name("libphasornet_ops.so")


def get_library_path() -> str:
    """The path of libphasornet_ops.so inside this package."""
    if not _LIBRARY.is_file():
        raise FileNotFoundError(f"{_LIBRARY}: the package was built without its library")
    return str(_LIBRARY)


def _as_input(image, name: str) -> np.ndarray:
    """[1, 3, H, W] float32 RGB in 0..255 from an H x W or H x W x 3 (or x 4) array."""
    a = np.asarray(image)
    if a.ndim == 2:
        a = a[:, :, None].repeat(3, axis=2)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ValueError(f"{name}: expected an H x W or H x W x 3 image, got shape {a.shape}")
    a = a[:, :, :3]
    if a.dtype == np.uint16:
        a = a.astype(np.float64) * (255.0 / 65535.0)
    elif not (a.dtype == np.uint8 or np.issubdtype(a.dtype, np.floating)):
        raise ValueError(f"{name}: expected uint8, uint16 or float values, got {a.dtype}")
    a = a.astype(np.float32)
    if not np.isfinite(a).all():
        raise ValueError(f"{name}: holds values that are not finite")
    return np.ascontiguousarray(a.transpose(2, 0, 1)[None])


class Stereo:
    """A `phasor export` model in onnxruntime with this package's operators registered."""

    def __init__(self, model: str | os.PathLike, threads: int = 0):
        import onnxruntime as ort

        if not Path(model).is_file():
            raise FileNotFoundError(f"{model}: no such model file")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        # memory patterns pre-plan one buffer per shape seen: without them the peak is the
        # Rust runtime's, at the same speed (docs/performance.md)
        opts.enable_mem_pattern = False
        opts.register_custom_ops_library(get_library_path())
        self.session = ort.InferenceSession(str(model), opts, providers=["CPUExecutionProvider"])
        names = [i.name for i in self.session.get_inputs()]
        if names != ["left", "right"]:
            raise ValueError(f"{model} is not a PhasorNet export: its inputs are {names}, expected left, right")

    def disparity(self, left, right) -> np.ndarray:
        """The left view's disparity in pixels, H x W float32."""
        lt, rt = _as_input(left, "left"), _as_input(right, "right")
        if lt.shape != rt.shape:
            raise ValueError(f"left is {lt.shape[3]}x{lt.shape[2]} but right is {rt.shape[3]}x{rt.shape[2]}")
        (d,) = self.session.run(["disparity"], {"left": lt, "right": rt})
        return d[0, 0]
