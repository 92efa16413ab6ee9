"""The Python tools' one size parser (phasornet.sizes), as phasor's own reads sizes."""

import argparse
import subprocess
import sys

import pytest
from phasornet.sizes import MAX_SIDE, parse_size, size_type


def test_height_comes_first_and_either_x_joins():
    assert parse_size("384x1248") == (384, 1248)
    assert parse_size("7X5") == (7, 5)
    assert parse_size(f"{MAX_SIDE}x1") == (MAX_SIDE, 1)


@pytest.mark.parametrize(
    "text",
    ["", "64", "x64", "64x", "64x64x64", "64*64", " 64x64", "64x64 ", "+64x64", "6_4x64", "-1x64", "1.5x64", "٦٤x64"],
)
def test_anything_but_two_whole_numbers_is_refused(text):
    # int() alone would take " 64", "+64", "6_4" and Arabic-Indic digits
    with pytest.raises(ValueError, match="expected HxW"):
        parse_size(text)


def test_each_side_is_held_to_its_own_bounds_at_their_edges():
    least, most = (16, 32), (100, 200)
    assert parse_size("16x32", least, most) == (16, 32)
    assert parse_size("100x200", least, most) == (100, 200)
    for text, side in [("15x32", "H is 15"), ("16x31", "W is 31"), ("101x200", "H is 101"), ("100x201", "W is 201")]:
        with pytest.raises(ValueError, match=side):
            parse_size(text, least, most)
    with pytest.raises(ValueError, match=f"W is {MAX_SIDE + 1}, outside 1 to {MAX_SIDE}"):
        parse_size(f"1x{MAX_SIDE + 1}")
    with pytest.raises(ValueError, match="0, outside 1"):
        parse_size("0x5")


def test_multiples_are_checked_on_each_side():
    assert parse_size("64x96", multiple=32) == (64, 96)
    with pytest.raises(ValueError, match="W is 100, not a multiple of 32"):
        parse_size("64x100", multiple=32)
    with pytest.raises(ValueError, match="H is 80, not a multiple of 32"):
        parse_size("80x64", multiple=32)


def test_as_an_argparse_type_a_bad_size_is_a_usage_error_naming_the_argument(capsys):
    p = argparse.ArgumentParser(prog="t")
    p.add_argument("--size", type=size_type(least=(16, 16)))
    assert p.parse_args(["--size", "16x17"]).size == (16, 17)
    with pytest.raises(SystemExit) as e:
        p.parse_args(["--size", "8x16"])
    assert e.value.code == 2
    assert "argument --size: 8x16: H is 8, outside 16 to 16384" in capsys.readouterr().err


def test_the_parser_loads_without_torch():
    # tools/gpu_bench.py runs on GPU hosts that may have onnxruntime-gpu and no torch
    code = "import sys, phasornet.sizes, phasornet.training.files; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
