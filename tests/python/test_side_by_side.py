"""tools/side_by_side.py: the left image and each map's `phasor color` view in one row, over one
range, each under its title."""

import subprocess

import numpy as np
import pytest
from conftest import RELEASE, tool
from PIL import Image

side_by_side = tool("side_by_side")


def test_the_panels_are_the_left_image_and_phasor_colors_views(tmp_path):
    from phasornet.training.datasets import write_pfm

    h, w = 40, 64
    Image.fromarray(np.full((h, w, 3), 200, np.uint8)).save(tmp_path / "l.png")
    ramp = np.tile(np.linspace(0, 50, w, dtype=np.float32), (h, 1))
    write_pfm(tmp_path / "a.pfm", ramp)
    write_pfm(tmp_path / "b.pfm", ramp[:, ::-1].copy())
    out = tmp_path / "o.png"
    assert side_by_side.main([str(tmp_path / "l.png"), str(tmp_path / "a.pfm"), str(tmp_path / "b.pfm"),
                              "--titles", "left,a,b", "--range", "0:50", "-o", str(out)]) == 0  # fmt: skip
    image = np.asarray(Image.open(out).convert("RGB"))
    o = subprocess.run([RELEASE / "phasor", "color", tmp_path / "b.pfm", tmp_path / "b.png", "--range", "0:50"])
    assert o.returncode == 0
    b = np.asarray(Image.open(tmp_path / "b.png").convert("RGB"))
    assert image.shape == (side_by_side.TITLE + b.shape[0], 3 * w + 2 * side_by_side.GAP, 3)
    top = side_by_side.TITLE
    # the third panel is `phasor color`'s view of the third map, colour bar and all
    x = 2 * (w + side_by_side.GAP)
    np.testing.assert_array_equal(image[top:, x : x + w], b)
    # the left image first, on black below it where the maps' colour bars are taller
    np.testing.assert_array_equal(image[top : top + h, :w], 200)
    # one range for all: the reversed ramp is the first map's colours mirrored
    a = image[top : top + h, w + side_by_side.GAP : 2 * w + side_by_side.GAP]
    np.testing.assert_array_equal(a[:, ::-1], b[:h])


@pytest.mark.parametrize(
    "extra, says",
    [
        (["--titles", "left", "--range", "0:1"], "1 titles for 2 panels"),
        (["--titles", "l,a", "--range", "5:1"], "LO must be below HI"),
    ],
)
def test_bad_arguments_are_named(tmp_path, capsys, extra, says):
    with pytest.raises(SystemExit):
        side_by_side.main([str(tmp_path / "l.png"), str(tmp_path / "a.pfm"), *extra, "-o", str(tmp_path / "o.png")])
    assert says in capsys.readouterr().err
    assert not (tmp_path / "o.png").exists()
