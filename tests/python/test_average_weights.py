"""tools/average_weights.py, which averages checkpoints of one lineage into a shippable stage, and
ship_checkpoint.py's summary of such a stage. The tensors hold small integers and the weights are
powers of two, so every average is exact in float32 and is compared with no tolerance."""

import json

import pytest
import torch
from conftest import tool
from phasornet import Config
from safetensors import safe_open
from safetensors.torch import load_file, save_file

average_weights = tool("average_weights")
ship_checkpoint = tool("ship_checkpoint")


@pytest.fixture
def members(tmp_path):
    a = {"conv.weight": torch.arange(6, dtype=torch.float32).reshape(2, 3), "norm.bias": torch.tensor([4.0, -8.0])}
    b = {
        "conv.weight": torch.full((2, 3), 12.0, dtype=torch.float16),  # a float16 shipped member
        "norm.bias": torch.tensor([0.0, 16.0]),
        "bn.num_batches_tracked": torch.tensor(7),  # the trainer's counter, which the export ignores
    }
    save_file(a, tmp_path / "a.safetensors")
    save_file(b, tmp_path / "b.safetensors")
    (tmp_path / "label.json").write_text(json.dumps({"config": {"max_disp": 192}}))
    return tmp_path


def args(d, wa="0.75", wb="0.25", out="soup"):
    return [
        str(d / out),
        "--member", str(d / "a.safetensors"), wa, "shipped A",
        "--member", str(d / "b.safetensors"), wb, "stage 4 of A's lineage",
        "--config", str(d / "label.json"),
    ]  # fmt: skip


def test_average_is_the_weighted_mean_and_the_label_names_the_members(members):
    assert average_weights.main(args(members)) == 0
    mean = load_file(members / "soup" / "weights.safetensors")
    assert sorted(mean) == ["conv.weight", "norm.bias"]
    assert all(t.dtype == torch.float32 for t in mean.values())
    assert torch.equal(mean["conv.weight"], torch.tensor([[3.0, 3.75, 4.5], [5.25, 6.0, 6.75]]))
    assert torch.equal(mean["norm.bias"], torch.tensor([3.0, -2.0]))
    label = json.loads((members / "soup" / "weights.json").read_text())
    assert label == {
        "trained_by": "average_weights",
        "steps": 0,
        "members": [{"weights": "shipped A", "weight": 0.75}, {"weights": "stage 4 of A's lineage", "weight": 0.25}],
        "config": {"max_disp": 192},
    }
    stages = [{"steps": 700}, {"steps": 75}, label]
    line = ship_checkpoint.summary(stages, "scenes", {"epe": 0.9, "d1": 4.6}, {"epe": 0.8, "d1": 3.0})
    assert line.startswith(
        "trained by phasor-train on scenes, 775 steps on a CPU, then averaged: 0.75 x shipped A + "
        "0.25 x stage 4 of A's lineage; held-out synthetic EPE 0.9 px"
    )
    # an average inside the lineage: the steps trained after it are named
    line = ship_checkpoint.summary(
        stages + [{"steps": 200}], "scenes", {"epe": 0.9, "d1": 4.6}, {"epe": 0.8, "d1": 3.0}
    )
    assert (
        "975 steps on a CPU, then averaged: 0.75 x shipped A + 0.25 x stage 4 of A's lineage, then 200 more steps;"
        in line
    )
    # the architecture travels in the file, every field resolved: a label without d_init_window means 0
    with safe_open(members / "soup" / "weights.safetensors", "pt") as f:
        recorded = json.loads(f.metadata()["phasornet.config"])
    assert recorded == Config(max_disp=192).to_dict() and recorded["d_init_window"] == 0


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(wa="0.7"), "the weights sum to 0.95, not 1"),
        (dict(wa="1.25", wb="-0.25"), "weight 1.25 is not in (0, 1]"),
        (dict(wb="half"), "weight 'half' is not a number"),
    ],
)
def test_weights_off_the_segment_are_refused_and_nothing_is_written(members, capsys, change, message):
    assert average_weights.main(args(members, **change)) == 2
    assert message in capsys.readouterr().err
    assert not (members / "soup").exists()


def test_members_that_do_not_match_are_named(members, capsys):
    save_file({"conv.weight": torch.zeros(3, 2), "norm.bias": torch.zeros(2)}, members / "b.safetensors")
    assert average_weights.main(args(members)) == 2
    err = capsys.readouterr().err
    assert "b.safetensors: tensor conv.weight has shape [3, 2]" in err and "a.safetensors has [2, 3]" in err
    save_file({"conv.weight": torch.zeros(2, 3)}, members / "b.safetensors")
    assert average_weights.main(args(members)) == 2
    assert "b.safetensors: its tensors differ from" in capsys.readouterr().err
    (members / "b.safetensors").write_bytes(b"not safetensors")
    assert average_weights.main(args(members)) == 2
    assert "b.safetensors: not a readable safetensors file" in capsys.readouterr().err
    assert not (members / "soup").exists()


def test_a_shipped_label_stands_for_the_stages_it_records(members):
    """A checkpoint trained on from a shipped one: its label keeps the shipped lineage, then the
    new stages, and the summary counts every step."""
    from conftest import RELEASE

    d = members
    assert average_weights.main(args(d)) == 0
    shipped = {"name": "shipped", "stages": [{"trained_by": "phasor-train", "steps": 700}, {"steps": 75}]}
    (d / "shipped.json").write_text(json.dumps(shipped))
    (d / "ft").mkdir()
    (d / "ft" / "weights.json").write_text(json.dumps({"trained_by": "phasor-train", "steps": 50}))
    scores = {"total": {"epe": 0.5, "d1": 2.5, "bad": {"2": 3.0}, "d1_edge": 9.0}}
    (d / "eval.json").write_text(json.dumps(scores))
    import subprocess

    run = subprocess.run(
        [RELEASE / "phasor", "synth", d / "subset", "--count", "1", "--size", "64x96"], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    common = [
        "--eval", str(d / "eval.json"), "--sgbm", str(d / "eval.json"), "--heldout", "phasor synth ...",
        "--hours", "1", "--machine", "m", "--subset-eval", str(d / "eval.json"),
        "--subset-root", str(d / "subset"), "--subset-synth", "--count 1", "--data-note", "scenes",
        "--out", str(d / "out" / "next"),
    ]  # fmt: skip
    runs = [str(d / "shipped.json"), str(d / "ft"), str(d / "soup")]
    assert ship_checkpoint.main(runs + common) == 0
    label = json.loads((d / "out" / "next.json").read_text())
    soup = json.loads((d / "soup" / "weights.json").read_text())
    assert label["stages"] == shipped["stages"] + [{"trained_by": "phasor-train", "steps": 50}, soup]
    assert "825 steps on a CPU, then averaged: 0.75 x shipped A" in label["summary"]
    # the last run is what ships: a label there has no weights
    with pytest.raises(SystemExit):
        ship_checkpoint.main([str(d / "soup"), str(d / "shipped.json")] + common)
