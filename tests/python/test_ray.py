"""Batch inference on a Ray cluster (examples/ray/infer_batch.py) on a local cluster of 2
workers: each output is `phasor infer`'s, bit for bit, and a bad pair is reported and skipped
while every other pair is written."""

import sys

import numpy as np
import pytest
from conftest import PLUGIN, RELEASE, ROOT, read_pfm
from test_deploy import run

BATCH = ROOT / "examples" / "ray" / "infer_batch.py"
pytest.importorskip("ray", reason="Ray is in scripts/setup.sh --dev")


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    d = tmp_path_factory.mktemp("ray")
    o = run([RELEASE / "phasor-export", d / "model.onnx"])
    assert o.returncode == 0, o.stderr
    o = run([RELEASE / "phasor", "synth", d / "scenes", "--count", "4", "--size", "64x96", "--max-disp", "20"])
    assert o.returncode == 0, o.stderr
    scenes = sorted((d / "scenes").glob("scene_*"))
    # the third pair's left image is cut short: unreadable
    broken = d / "broken.png"
    broken.write_bytes((scenes[2] / "im0.png").read_bytes()[:200])
    lefts = [s / "im0.png" for s in scenes]
    lefts[2] = broken
    for name in ("ray", "rust"):
        (d / name).mkdir()
        lines = [f"{left} {s / 'im1.png'} {d / name / s.name}.pfm" for left, s in zip(lefts, scenes, strict=True)]
        (d / f"{name}.txt").write_text("# left right out\n" + "\n".join(lines) + "\n")
    return d, scenes


def test_two_workers_give_phasor_infers_disparities_and_skip_a_bad_pair(batch):
    d, scenes = batch
    o = run(
        [sys.executable, BATCH, "--model", d / "model.onnx", "--plugin", PLUGIN, "--list", d / "ray.txt"]
        + ["--workers", "2", "--threads", "1"],
        timeout=300,
    )
    assert o.returncode == 1, o.stderr
    assert f"{d / 'broken.png'}: " in o.stderr and "; skipped" in o.stderr, o.stderr
    assert "3 of 4 pairs" in o.stderr and "on 2 workers" in o.stderr, o.stderr
    # phasor infer on the same list, one thread as each actor has: its bad pair stops it there,
    # so the good pairs are run one by one
    for s in (scenes[0], scenes[1], scenes[3]):
        o = run(
            [RELEASE / "phasor", "infer", "--model", d / "model.onnx", "--threads", "1"]
            + [s / "im0.png", s / "im1.png", "-o", d / "rust" / f"{s.name}.pfm"]
        )
        assert o.returncode == 0, o.stderr
    written = sorted(p.name for p in (d / "ray").iterdir())
    assert written == [f"{scenes[i].name}.pfm" for i in (0, 1, 3)], written
    for name in written:
        ours, theirs = read_pfm(d / "ray" / name), read_pfm(d / "rust" / name)
        assert ours.shape == (64, 96) and ours.std() > 0, name
        assert np.array_equal(ours, theirs), (name, np.abs(ours - theirs).max())


def test_bad_arguments_are_one_line_each(batch, tmp_path):
    d, _ = batch
    cases = [
        (["--model", d / "model.onnx"], "give --list, or --left-dir"),
        (["--model", tmp_path / "none.onnx", "--list", d / "ray.txt"], "none.onnx: no such file"),
        (["--model", d / "model.onnx", "--list", d / "ray.txt", "--workers", "0"], "--workers must be 1 to 1024"),
        (
            ["--model", d / "model.onnx", "--left-dir", tmp_path, "--right-dir", tmp_path / "r", "-o", tmp_path],
            "r: no such folder",
        ),
    ]
    (tmp_path / "bad.txt").write_text("a b\n")
    cases.append((["--model", d / "model.onnx", "--list", tmp_path / "bad.txt"], "bad.txt:1: expected LEFT RIGHT OUT"))
    for args, message in cases:
        o = run([sys.executable, BATCH, *args])
        assert o.returncode == 2 and message in o.stderr and "Traceback" not in o.stderr, (args, o.stderr)
