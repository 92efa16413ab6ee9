"""The one HxW parser of the Python tools, read as `phasor`'s own (`phasor_cli::limits::parse_size`):
two whole numbers joined by `x` or `X`, height first, each side within the caller's bounds.

Imports nothing heavy, so that tools meant for a GPU host (`tools/gpu_bench.py`) can use it
without torch."""

from __future__ import annotations

import argparse
import re

# phasor_io::MAX_SIDE: the longest side any of the project's tools reads
MAX_SIDE = 16384

_FORM = re.compile(r"([0-9]+)[xX]([0-9]+)")


def parse_size(
    text: str,
    least: tuple[int, int] = (1, 1),
    most: tuple[int, int] = (MAX_SIDE, MAX_SIDE),
    multiple: int = 1,
) -> tuple[int, int]:
    """(H, W) from `HxW`, each side from `least` to `most` and a multiple of `multiple`; else a
    ValueError whose message quotes the text and names the side and its rule."""
    m = _FORM.fullmatch(text)
    if m is None:
        raise ValueError(f"{text!r}: expected HxW, two whole numbers like 384x1248")
    sides = int(m[1]), int(m[2])
    for name, v, lo, hi in zip("HW", sides, least, most, strict=True):
        if not lo <= v <= hi:
            raise ValueError(f"{text}: {name} is {v}, outside {lo} to {hi}")
        if v % multiple:
            raise ValueError(f"{text}: {name} is {v}, not a multiple of {multiple}")
    return sides


def size_type(
    least: tuple[int, int] = (1, 1),
    most: tuple[int, int] = (MAX_SIDE, MAX_SIDE),
    multiple: int = 1,
):
    """[`parse_size`] with these bounds as an argparse `type`, so that a bad size is the
    parser's usage error (exit 2) naming the argument."""

    def parse(text: str) -> tuple[int, int]:
        try:
            return parse_size(text, least, most, multiple)
        except ValueError as e:
            raise argparse.ArgumentTypeError(str(e)) from None

    return parse
