"""Writing files so that a crash, a kill or a full disk never leaves a half-written one: a
temporary file beside the target, flushed to disk, then renamed over it."""

from __future__ import annotations

import io
import os
from pathlib import Path


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        # a failed write() names no file; the error a user reads must
        raise OSError(e.errno, e.strerror or str(e), str(path)) from e
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_png(path: Path, image) -> None:
    """A PIL image, or a uint8 array [H, W] or [H, W, 3], as a PNG, atomically."""
    from PIL import Image

    if not isinstance(image, Image.Image):
        image = Image.fromarray(image)
    buf = io.BytesIO()
    image.save(buf, "PNG")
    atomic_write_bytes(path, buf.getvalue())
