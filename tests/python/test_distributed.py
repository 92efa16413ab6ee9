"""phasor-train under torchrun: two CPU processes (gloo) on a global batch of 4 take the same
steps as one process on the same batch of 4, unchanged command line. The outputs are gathered
for the loss and ODConv's BatchNorm normalises over the global batch (distributed.py), so the
two runs differ only by float32 summation order: the gradients of the ranks are summed by an
all-reduce instead of accumulated in one backward pass."""

import json
import subprocess
import sys

import pytest
import torch
from phasornet import Config, PhasorNet
from safetensors.torch import load_file
from test_train import TINY, TRAIN

ARGS = [
    "--crop",
    "64x64",
    "--batch",
    "4",
    "--data-max-disp",
    "16",
    "--threads",
    "1",
    "--no-progress",
    "--steps",
    "3",
    "--lr",
    "3e-3",
    "--warmup",
    "0.3",
    "--cost-volume-loss",
    "1",
]


def run_single(out, config):
    return subprocess.run([str(TRAIN), str(out), "--config", str(config), *ARGS], capture_output=True, text=True)


def run_torchrun(out, config, ranks=2, extra=()):
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc-per-node",
        str(ranks),
        str(TRAIN),
        str(out),
        "--config",
        str(config),
        *ARGS,
        *extra,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


def log(out):
    return [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("ddp")
    config = d / "tiny.json"
    config.write_text(json.dumps(TINY))
    r = run_single(d / "single", config)
    assert r.returncode == 0, r.stderr
    r = run_torchrun(d / "ddp", config)
    assert r.returncode == 0, r.stderr[-3000:]
    return d


def test_each_step_equals_one_process_on_the_global_batch(runs):
    one, two = log(runs / "single"), log(runs / "ddp")
    assert [r["step"] for r in two] == [1, 2, 3]
    for a, b in zip(one, two, strict=True):
        # the same loss on the same global batch, to float32 summation order (measured: below
        # 1e-6 relative); a per-rank loss, or per-rank BatchNorm statistics, move it by percents
        assert b["loss"] == pytest.approx(a["loss"], rel=1e-5), (a["step"], a["loss"], b["loss"])
        # the gradient too, in size: Adam's step would hide a gradient off by the world size
        assert b["grad_norm"] == pytest.approx(a["grad_norm"], rel=1e-4), (a["step"], a["grad_norm"], b["grad_norm"])


def test_the_weights_equal_one_process(runs):
    a, b = load_file(runs / "single" / "weights.safetensors"), load_file(runs / "ddp" / "weights.safetensors")
    assert a.keys() == b.keys()
    torch.manual_seed(0)  # the trainer's initialisation (--seed 0)
    init = PhasorNet(Config.load(runs / "tiny.json")).state_dict()
    keys = [k for k in a if a[k].is_floating_point() and "running" not in k]
    diff = sum(float((a[k].double() - b[k].double()).pow(2).sum()) for k in keys) ** 0.5
    update = sum(float((a[k].double() - init[k].double()).pow(2).sum()) for k in keys) ** 0.5
    # Adam divides each gradient by its own running size, so where a gradient is near zero the
    # rounding of the all-reduce moves a weight by a visible part of its step: measured, the two
    # runs differ by 3.4e-4 of the size of the whole update. A wrong gradient (a per-rank loss, a
    # per-rank BatchNorm, the wrong slice) changes the update's direction: order 0.1 to 1
    assert diff < 1e-2 * update, (diff, update)
    assert all(torch.equal(a[k], b[k]) for k in a if not a[k].is_floating_point())  # BatchNorm's counters


def test_a_batch_that_does_not_split_is_refused(runs):
    config = runs / "tiny.json"
    r = run_torchrun(runs / "odd", config, ranks=2, extra=["--batch", "3"])
    assert r.returncode != 0 and "must split evenly over the 2 ranks" in r.stderr
    assert "Traceback" not in r.stderr.split("phasor-train:")[0][-200:]
