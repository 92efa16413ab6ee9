"""phasor-train on a tiny configuration: a few steps lower the loss on held-back procedural
scenes, a run split by --until and resumed takes exactly the steps of an uninterrupted one, the
weights load into phasor-export as they are, --init reads the architecture a file records,
tools/validate.py scores a run's latest checkpoint and keeps its weights, and bad arguments are
clear errors."""

import contextlib
import io
import json
import subprocess

import onnx
import pytest
import torch
from conftest import RELEASE, ROOT
from phasornet import Config, PhasorNet
from phasornet.training import datasets, losses, procedural
from phasornet.training.train import main as train_main
from safetensors import safe_open
from safetensors.torch import load_file

TINY = {
    "max_disp": 32,
    "feature_channels": 8,
    "feature_blocks": [1, 1, 1],
    "feature_heads": [1, 1, 1],
    "cvr_channels": 8,
    "cvr_full_channels": 8,
    "refine_channels": 8,
    "refine_heads": [1, 1, 1, 1],
    "stream1_channels": 4,
    "odconv_kernels": 2,
}
TRAIN = ROOT / ".venv" / "bin" / "phasor-train"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("train")
    (d / "tiny.json").write_text(json.dumps(TINY))
    return d


def train(out, config, *extra):
    """phasor-train in this process (its `main`, as the console script calls it), which spares
    each case torch's start-up; the tests that need a process of their own (a file-size limit,
    the installed script) run TRAIN."""
    args = [
        str(out),
        "--config",
        str(config),
        "--crop",
        "64x64",
        "--batch",
        "2",
        "--data-max-disp",
        "16",
        "--threads",
        "1",
        "--no-progress",
        "--checkpoint-every",
        "2",
        *extra,
    ]
    threads = torch.get_num_threads()
    out_text, err_text = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out_text), contextlib.redirect_stderr(err_text):
            try:
                code = train_main(args)
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        torch.set_num_threads(threads)  # --threads sets the whole process's
    return subprocess.CompletedProcess(args, code or 0, out_text.getvalue(), err_text.getvalue())


def held_back_loss(weights, config):
    model = PhasorNet(Config.load(config)).eval()
    model.load_state_dict(load_file(weights))
    g = torch.Generator().manual_seed(12345)  # not the trainer's stream
    left, right, gt = procedural.scenes(4, 64, 64, 16, g)
    with torch.no_grad():
        return losses.stage1_loss(model(left, right), gt, 32.0)[0].item()


def test_a_few_steps_lower_the_loss(tiny):
    # 12 steps at a high rate: the initial disparity sits near max_disp/2 = 16 with ground
    # truth in 0..16; any working gradient moves it by several pixels (measured: 98.2 -> 51.5,
    # 47% lower); a sign error or frozen parameters leave the loss where it was or raise it
    out = tiny / "smoke"
    r = train(out, tiny / "tiny.json", "--steps", "12", "--lr", "3e-3", "--warmup", "0.2")
    assert r.returncode == 0, r.stderr
    untrained = tiny / "untrained"
    r0 = train(untrained, tiny / "tiny.json", "--steps", "1", "--lr", "1e-12")
    assert r0.returncode == 0, r0.stderr
    before = held_back_loss(untrained / "weights.safetensors", tiny / "tiny.json")
    after = held_back_loss(out / "weights.safetensors", tiny / "tiny.json")
    print(f"held-back loss {before:.2f} -> {after:.2f}")
    assert after < 0.8 * before, (before, after)
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log] == list(range(1, 13))
    label = json.loads((out / "weights.json").read_text())
    assert label["steps"] == 12 and label["data"].startswith("procedural")


def held_back_volume_loss(weights, config, probe="probe.cost_volume", loss=losses.cost_volume_loss):
    """A volume's cross-entropy (the 1/4 volume's by default) on 8 held-back scenes."""
    model = PhasorNet(Config.load(config)).eval()
    model.load_state_dict(load_file(weights))
    g = torch.Generator().manual_seed(12345)
    left, right, gt = procedural.scenes(8, 64, 64, 16, g)
    with torch.no_grad():
        return loss(model(left, right, probes=True)[probe], gt).item()


def test_stage_0_trains_only_the_features_and_sharpens_the_volume(tiny):
    # the cost-volume cross-entropy on held-back scenes falls (measured: 2.08 -> 1.68), and nothing
    # outside `feature` moves; a sign error in the volume's shift or target raises it instead
    out = tiny / "stage0"
    r = train(out, tiny / "tiny.json", "--stage", "0", "--steps", "60", "--lr", "1e-2", "--warmup", "0.2")
    assert r.returncode == 0, r.stderr
    untrained = tiny / "untrained0"
    assert train(untrained, tiny / "tiny.json", "--stage", "0", "--steps", "1", "--lr", "1e-12").returncode == 0
    before = held_back_volume_loss(untrained / "weights.safetensors", tiny / "tiny.json")
    after = held_back_volume_loss(out / "weights.safetensors", tiny / "tiny.json")
    print(f"held-back cost-volume cross-entropy {before:.3f} -> {after:.3f}")
    assert after < 0.9 * before, (before, after)
    a, b = load_file(untrained / "weights.safetensors"), load_file(out / "weights.safetensors")
    moved = {k.split(".")[0] for k in a if not torch.equal(a[k], b[k])}
    assert moved == {"feature"}, moved


def test_the_fine_volume_term_trains_the_finest_volume_and_is_recorded(tiny):
    # the term lowers the finest volume's cross-entropy on held-back scenes below what the same
    # run reaches without it; it is logged each step and in weights.json, and a resume with
    # another weight is refused, since it would not continue the same run
    out = tiny / "fine"
    r = train(out, tiny / "tiny.json", "--steps", "12", "--lr", "3e-3", "--warmup", "0.2", "--fine-volume-loss", "5")
    assert r.returncode == 0, r.stderr
    plain = tiny / "without-fine"
    assert train(plain, tiny / "tiny.json", "--steps", "12", "--lr", "3e-3", "--warmup", "0.2").returncode == 0
    untrained = tiny / "untrained-fine"
    assert train(untrained, tiny / "tiny.json", "--steps", "1", "--lr", "1e-12").returncode == 0
    before, without, after = (
        held_back_volume_loss(d / "weights.safetensors", tiny / "tiny.json", "probe.c2f.cvr1", losses.fine_volume_loss)
        for d in (untrained, plain, out)
    )
    print(f"held-back fine-volume cross-entropy {before:.3f}: {without:.3f} without the term, {after:.3f} with it")
    # measured: 3.554 untrained, 3.353 after 12 steps without the term, 3.243 with it. The runs
    # share every seed, so a term left out of the loss would give exactly `without`; 0.05 is
    # half the measured gap
    assert after < without - 0.05 < before, (before, without, after)
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert all(r["fine_volume.ce"] > 0 for r in log) and all("cost_volume.ce" not in r for r in log)
    assert json.loads((out / "weights.json").read_text())["fine_volume_loss"] == 5.0
    r = train(out, tiny / "tiny.json", "--steps", "12", "--lr", "3e-3", "--warmup", "0.2", "--fine-volume-loss", "1")
    assert r.returncode != 0 and "was written with --fine-volume-loss 5.0, not 1.0" in r.stderr, r.stderr


def test_a_checkpoint_exports_mid_run(tiny):
    out = tiny / "midrun"
    r = train(out, tiny / "tiny.json", "--steps", "10", "--until", "4")
    assert r.returncode == 0, r.stderr
    assert not (out / "weights.safetensors").exists()
    r = train(out, tiny / "tiny.json", "--steps", "10", "--export-checkpoint")
    assert r.returncode == 0, r.stderr
    label = json.loads((out / "weights.json").read_text())
    assert (label["steps"], label["steps_planned"]) == (4, 10)
    state = torch.load(out / "checkpoint.pt", weights_only=True)
    saved = load_file(out / "weights.safetensors")
    assert all(torch.equal(saved[k], v) for k, v in state["model"].items())
    r = train(tiny / "none", tiny / "tiny.json", "--steps", "10", "--export-checkpoint")
    assert r.returncode != 0 and "does not exist" in r.stderr
    assert not (tiny / "none").exists()


def test_a_resumed_run_takes_the_same_steps(tiny):
    whole, split = tiny / "whole", tiny / "split"
    assert train(whole, tiny / "tiny.json", "--steps", "4").returncode == 0
    first = train(split, tiny / "tiny.json", "--steps", "4", "--until", "2")
    assert first.returncode == 0 and "stopped at step 2 of 4" in first.stderr
    assert not (split / "weights.safetensors").exists()
    second = train(split, tiny / "tiny.json", "--steps", "4")
    assert second.returncode == 0 and "resuming" in second.stderr, second.stderr
    a, b = load_file(whole / "weights.safetensors"), load_file(split / "weights.safetensors")
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k  # bit for bit: same data, same RNG, same optimiser state
    log_a = [json.loads(line)["loss"] for line in (whole / "log.jsonl").read_text().splitlines()]
    log_b = [json.loads(line)["loss"] for line in (split / "log.jsonl").read_text().splitlines()]
    assert log_a == log_b


def test_the_weights_export_as_they_are(tiny, tmp_path):
    # the file records its architecture, every field resolved, so --weights alone exports it
    weights = tiny / "whole" / "weights.safetensors"
    with safe_open(weights, "pt") as f:
        recorded = json.loads(f.metadata()["phasornet.config"])
    assert recorded == Config.load(tiny / "tiny.json").to_dict()
    assert recorded == json.loads((tiny / "whole" / "weights.json").read_text())["config"]
    configs = []
    for name, extra in (("given", ["--config", str(tiny / "tiny.json")]), ("recorded", [])):
        model = tmp_path / f"{name}.onnx"
        r = subprocess.run(
            [str(RELEASE / "phasor-export"), str(model), "--weights", str(weights), *extra],
            capture_output=True,
            text=True,
        )
        assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
        configs.append(
            {p.key: p.value for p in onnx.load(model, load_external_data=False).metadata_props}["phasornet.config"]
        )
    assert json.loads(configs[0]) == json.loads(configs[1]) == recorded
    assert "the architecture they record" in r.stderr


@pytest.mark.parametrize(
    "option,accepted,refused",
    [
        ("--stage", ["0", "1", "2"], ["3", "-1"]),
        ("--lr", ["1", "1e-9"], ["0", "1.0001"]),
        ("--warmup", ["0.001", "0.999"], ["0", "1"]),
        ("--weight-decay", ["0"], ["-1e-9"]),
        ("--threads", ["0", "1"], ["-1"]),
        ("--checkpoint-every", ["1"], ["0"]),
        ("--cost-volume-loss", ["0", "1000"], ["1000.5", "-0.1"]),
    ],
)
def test_each_argument_rule_on_its_edges(capsys, option, accepted, refused):
    """Each rule's closed ends are accepted and what lies just past them refused, at parse time."""
    from phasornet.training.arguments import parser

    for v in accepted:
        parser().parse_args(["out", option, v])
    for v in refused:
        with pytest.raises(SystemExit):
            parser().parse_args(["out", option, v])
    assert option in capsys.readouterr().err


def test_crop_sizes_on_each_side_of_their_rules():
    """--crop HxW: both sides multiples of 32 and at least 64, each side checked on its own."""
    import argparse

    from phasornet.training.arguments import crop_size

    assert crop_size("64x64") == (64, 64)
    assert crop_size("128X320") == (128, 320)
    for text in ["32x128", "128x32", "96x100", "100x96", "0x64", "64x", "axb", "64x64x64"]:
        with pytest.raises(argparse.ArgumentTypeError):
            crop_size(text)


@pytest.mark.parametrize(
    "args,message",
    [
        (["--batch", "1"], "argument --batch: 1: must be at least 2"),
        (["--crop", "96x100"], "--crop: 96x100: W is 100, not a multiple of 32"),
        (["--crop", "32x64"], "--crop: 32x64: H is 32, outside 64 to 16384"),
        (["--data-max-disp", "40"], "below the model's max_disp 32"),
        (["--device", "cuda:99"], "CUDA device(s) here"),
        (["--device", "tpu"], "--device tpu"),
        # each rule is checked as the arguments are parsed, with the rule in the message
        (["--lr", "-1"], "argument --lr: -1: must be above 0 and at most 1"),
        (["--lr", "nan"], "argument --lr: nan: must be finite"),
        (["--warmup", "2"], "argument --warmup: 2: must be above 0 and below 1"),
        (["--weight-decay", "-1"], "argument --weight-decay: -1: must be at least 0"),
        (["--threads", "-1"], "argument --threads: -1: must be at least 0"),
        (["--threads", "100000"], "argument --threads: 100000: must be at least 0 and at most"),
        (["--checkpoint-every", "0"], "argument --checkpoint-every: 0: must be at least 1"),
        (["--until", "0"], "argument --until: 0: must be at least 1"),
        (["--until", "-1"], "argument --until: -1: must be at least 1"),
        (["--until", "5"], "--until 5: at most --steps 1"),
        (["--cost-volume-loss", "nan"], "argument --cost-volume-loss: nan: must be finite"),
        (["--cost-volume-loss", "-1"], "argument --cost-volume-loss: -1: must be at least 0"),
        (["--fine-volume-loss", "inf"], "argument --fine-volume-loss: inf: must be finite"),
        (["--fine-volume-loss", "-1"], "argument --fine-volume-loss: -1: must be at least 0"),
        (["--steps", "2.5"], "argument --steps: '2.5' is not a whole number"),
    ],
)
def test_bad_arguments_are_clear_errors(tiny, tmp_path, args, message):
    r = train(tmp_path / "bad", tiny / "tiny.json", "--steps", "1", *args)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    if message:
        assert message in r.stderr


@pytest.mark.parametrize("content", [[1, 2], {"step": 3}])
def test_a_checkpoint_that_is_not_the_trainers_is_refused(tiny, tmp_path, content):
    out = tmp_path / "foreign"
    out.mkdir()
    torch.save(content, out / "checkpoint.pt")
    r = train(out, tiny / "tiny.json", "--steps", "2")
    assert r.returncode == 2 and "not a phasor-train checkpoint" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert str(out / "checkpoint.pt") in r.stderr


def test_init_from_another_architecture_names_the_tensor(tiny, tmp_path):
    other = dict(TINY, feature_channels=16)
    (tmp_path / "other.json").write_text(json.dumps(other))
    r = train(tmp_path / "o", tmp_path / "other.json", "--steps", "1", "--lr", "1e-12")
    assert r.returncode == 0, r.stderr
    r = train(tmp_path / "t", tiny / "tiny.json", "--steps", "1", "--init", str(tmp_path / "o" / "weights.safetensors"))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    # the first tensor that does not fit, by name, with both shapes
    import re

    m = re.search(
        r"weights\.safetensors: (\S+) is (\[[0-9, ]+\]) in the file and (\[[0-9, ]+\]) in the model", r.stderr
    )
    assert m and m.group(2) != m.group(3), r.stderr
    # and the architecture the file records, field by field, this run's first
    assert "the file records another architecture: feature_channels: 8 vs 16; this run vs the file" in r.stderr


def test_init_partial_fills_what_a_variant_adds_and_nothing_else(tiny, tmp_path):
    # half-refine adds the convex upsampling to the default's tensors, all of the same shapes
    r = train(tmp_path / "full", tiny / "tiny.json", "--steps", "1", "--lr", "1e-12")
    assert r.returncode == 0, r.stderr
    base = tmp_path / "full" / "weights.safetensors"
    half = tmp_path / "half.json"
    half.write_text(json.dumps(dict(TINY, refine_scale=2)))
    r = train(tmp_path / "strict", half, "--steps", "1", "--init", str(base))
    assert r.returncode == 2 and "missing ['refine.upsample.0.weight'" in r.stderr, r.stderr
    assert "records another architecture: refine_scale: 2 vs 1;" in r.stderr, r.stderr
    # another seed, so that a fresh initialisation would not equal the file's
    r = train(
        tmp_path / "half", half, "--steps", "1", "--lr", "1e-12", "--seed", "1", "--init", str(base), "--init-partial"
    )
    assert r.returncode == 0, r.stderr
    assert "--init lacks 4 tensors (refine.upsample.0.weight," in r.stderr, r.stderr
    # a fit from another architecture trains, and says what differs
    assert (
        f"note: --init {base} records another architecture than this run's (refine_scale: 2 vs 1; this run vs "
        "the file's phasornet.config)" in r.stderr
    ), r.stderr
    label = json.loads((tmp_path / "half" / "weights.json").read_text())
    fresh = ["refine.upsample.0.weight", "refine.upsample.0.bias", "refine.upsample.1.weight", "refine.upsample.1.bias"]
    assert label["init_fresh"] == fresh and label["config"]["refine_scale"] == 2
    # every parameter the file had was loaded (an lr of 1e-12 leaves them as they were; a step
    # moves BatchNorm's running statistics whatever the lr)
    before, after = load_file(base), load_file(tmp_path / "half" / "weights.safetensors")
    assert set(after) - set(before) == set(fresh)
    for k, v in before.items():
        if "running_" not in k and "num_batches_tracked" not in k:
            torch.testing.assert_close(after[k], v, rtol=0, atol=1e-9, msg=k)
    # unexpected tensors stay an error, and so does --init-partial alone
    r = train(
        tmp_path / "back",
        tiny / "tiny.json",
        "--steps",
        "1",
        "--init",
        str(tmp_path / "half" / "weights.safetensors"),
        "--init-partial",
    )
    assert r.returncode == 2 and "unexpected ['refine.upsample" in r.stderr, r.stderr
    r = train(tmp_path / "alone", tiny / "tiny.json", "--steps", "1", "--init-partial")
    assert r.returncode == 2 and "--init-partial: needs --init" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_a_checkpoint_from_other_arguments_is_refused(tiny):
    r = train(tiny / "whole", tiny / "tiny.json", "--steps", "8")
    assert r.returncode == 2
    assert "was written with --steps 4, not 8" in r.stderr


@pytest.fixture(scope="module")
def layouts(tmp_path_factory):
    """One set of synthetic scenes written in every layout the trainer reads."""
    import shutil

    import numpy as np
    from PIL import Image

    d = tmp_path_factory.mktemp("layouts")
    mb = d / "middlebury"
    subprocess.run(
        [
            str(RELEASE / "phasor"),
            "synth",
            str(mb),
            "--count",
            "2",
            "--size",
            "96x160",
            "--max-disp",
            "16",
            "--seed",
            "4",
        ],
        check=True,
        capture_output=True,
    )
    scenes = sorted(mb.iterdir())
    for name, (left, right, truth) in {
        "kitti2015": ("image_2", "image_3", "disp_occ_0"),
        "kitti2012": ("colored_0", "colored_1", "disp_occ"),
    }.items():
        t = d / name / "training"
        for sub in (left, right, truth):
            (t / sub).mkdir(parents=True)
        for i, s in enumerate(scenes):
            shutil.copy(s / "im0.png", t / left / f"{i:06d}_10.png")
            shutil.copy(s / "im1.png", t / right / f"{i:06d}_10.png")
            gt = datasets.read_pfm(s / "disp0GT.pfm")
            Image.fromarray(np.round(gt * 256).astype(np.uint16)).save(t / truth / f"{i:06d}_10.png")
    sf = d / "sceneflow"
    for i, s in enumerate(scenes):
        seq = sf / "frames_finalpass" / "TRAIN" / "A" / f"{i:04d}"
        (seq / "left").mkdir(parents=True)
        (seq / "right").mkdir()
        shutil.copy(s / "im0.png", seq / "left" / "0006.png")
        shutil.copy(s / "im1.png", seq / "right" / "0006.png")
        pd = sf / "disparity" / "TRAIN" / "A" / f"{i:04d}" / "left"
        pd.mkdir(parents=True)
        shutil.copy(s / "disp0GT.pfm", pd / "0006.pfm")
    return d, scenes


@pytest.mark.parametrize("name", ["sceneflow", "kitti2015", "kitti2012", "middlebury", "eth3d"])
def test_every_layout_reads_the_same_scenes(layouts, name):
    import numpy as np

    d, scenes = layouts
    root = d / ("middlebury" if name == "eth3d" else name)
    samples = datasets.samples(name, root)
    assert len(samples) == len(scenes)
    for sample, scene in zip(samples, scenes, strict=True):
        left, right, gt = datasets.load(sample)
        want = datasets.read_pfm(scene / "disp0GT.pfm")
        assert left.shape == (3, 96, 160) and gt.shape == (1, 96, 160)
        assert np.array_equal(left, datasets.read_image(scene / "im0.png"))
        # KITTI stores disparity * 256 in 16 bits: within half of 1/256 px
        tol = 0.5 / 256 if name.startswith("kitti") else 0.0
        assert np.abs(gt[0] - want).max() <= tol


def test_training_reads_a_dataset(layouts, tiny, tmp_path):
    d, _ = layouts
    r = train(tmp_path / "ds", tiny / "tiny.json", "--steps", "2", "--data", f"kitti2015:{d / 'kitti2015'},procedural")
    assert r.returncode == 0, r.stderr
    assert "kitti2015" in json.loads((tmp_path / "ds" / "weights.json").read_text())["data"]


def test_a_wrong_layout_is_named(layouts, tiny, tmp_path):
    d, _ = layouts
    r = train(tmp_path / "bad", tiny / "tiny.json", "--steps", "1", "--data", f"sceneflow:{d / 'kitti2015'}")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "frames_finalpass/TRAIN is missing" in r.stderr


def test_an_8_bit_kitti_truth_is_named_not_misread(layouts, tiny, tmp_path):
    """KITTI's truth is 16-bit (disparity x 256); an 8-bit PNG would read as disparities 256 times
    too small, so the file is refused by name."""
    import shutil

    from PIL import Image

    d, _ = layouts
    k = tmp_path / "kitti2015"
    shutil.copytree(d / "kitti2015", k)
    gt = sorted((k / "training" / "disp_occ_0").glob("*.png"))[0]
    Image.new("L", Image.open(gt).size, 40).save(gt)
    r = train(tmp_path / "k8", tiny / "tiny.json", "--steps", "4", "--batch", "4", "--data", f"kitti2015:{k}")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert f"{gt}: a KITTI disparity is a 16-bit grayscale PNG" in r.stderr, r.stderr


@pytest.mark.parametrize(
    "text,message",
    [
        ('{"max_disp": 32, "max_disp": 48}', "the key 'max_disp' is given twice"),
        ("[" * 100000 + "]" * 100000, "nested too deeply"),
    ],
)
def test_a_configuration_with_a_repeated_key_or_deep_nesting_is_refused(tmp_path, text, message):
    config = tmp_path / "c.json"
    config.write_text(text)
    r = train(tmp_path / "c", config, "--steps", "1")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert f"configuration {config}: {message}" in r.stderr, r.stderr


def test_a_fifo_as_configuration_is_refused_at_once(tmp_path):
    import os

    fifo = tmp_path / "c.json"
    os.mkfifo(fifo)
    r = subprocess.run(
        [str(TRAIN), str(tmp_path / "f"), "--config", str(fifo)], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 2 and f"configuration {fifo}: is not a regular file" in r.stderr, r.stderr


def test_a_failed_write_is_one_line_naming_the_file(tiny, tmp_path):
    """A disk that fills up: with the file-size limit at 64 KiB (and SIGXFSZ ignored, so the
    write fails with EFBIG as a full disk fails with ENOSPC), the first checkpoint cannot be
    written. The error names the file, with no traceback, and leaves no partial checkpoint."""
    import resource
    import signal

    def small_files():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (64 << 10, 64 << 10))

    out = tmp_path / "full"
    args = [str(TRAIN), str(out), "--config", str(tiny / "tiny.json"), "--crop", "64x64", "--batch", "2"]
    args += ["--data-max-disp", "16"]
    r = subprocess.run([*args, "--steps", "2", "--no-progress"], capture_output=True, text=True, preexec_fn=small_files)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert f"phasor-train: {out / 'checkpoint.pt'}: File too large" in r.stderr, r.stderr
    assert not (out / "checkpoint.pt").exists()
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []


def test_random_argument_vectors_end_cleanly(tiny, tmp_path):
    """A property over argument vectors: 1 to 3 flags drawn from the trainer's numeric and path
    flags, each with a hostile or ordinary value. Every run must end with exit 0 (it trained one
    step) or 2 (a one-line refusal), never a traceback. Seeded, so a failure replays."""
    import random

    rng = random.Random(20261217)
    flags = [
        "--lr", "--warmup", "--weight-decay", "--threads", "--checkpoint-every", "--until",
        "--cost-volume-loss", "--fine-volume-loss", "--steps", "--batch", "--seed", "--crop", "--stage", "--data",
        "--camera-effects", "--photo-max-disp", "--data-max-disp", "--init", "--config",
    ]  # fmt: skip
    values = ["-1", "0", "1", "2", "nan", "inf", "1e309", "", "x", "0.5", "64x64", "63x64", "99999999999",
              "procedural", "photo-warp:/nonexistent", str(tmp_path), "/dev/null"]  # fmt: skip
    for case in range(12):
        extra = []
        for flag in rng.sample(flags, rng.randint(1, 3)):
            extra += [flag, rng.choice(values)]
        r = train(tmp_path / f"r{case}", tiny / "tiny.json", "--steps", "1", *extra)
        assert r.returncode in (0, 2), (extra, r.stderr[-2000:])
        assert "Traceback" not in r.stderr, (extra, r.stderr[-2000:])


def test_init_with_non_finite_weights_names_the_tensors(tiny, tmp_path):
    from safetensors.torch import save_file

    r = train(tmp_path / "o", tiny / "tiny.json", "--steps", "1", "--lr", "1e-12")
    assert r.returncode == 0, r.stderr
    state = load_file(str(tmp_path / "o" / "weights.safetensors"))
    state["refine.output.weight"][0, 0] = float("nan")
    state["feature.stem.bias"][:2] = float("inf")
    bad = tmp_path / "bad.safetensors"
    save_file(state, str(bad))
    r = train(tmp_path / "t", tiny / "tiny.json", "--steps", "1", "--init", str(bad))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert f"--init {bad}: 2 tensors hold NaN or infinite values" in r.stderr, r.stderr
    assert "feature.stem.bias (2 of 8)" in r.stderr and "refine.output.weight (1 of" in r.stderr, r.stderr


def test_init_reads_the_recorded_architecture(tiny, tmp_path):
    from safetensors.torch import save_file

    r = train(tmp_path / "o", tiny / "tiny.json", "--steps", "1", "--lr", "1e-12")
    assert r.returncode == 0, r.stderr
    own = tmp_path / "o" / "weights.safetensors"
    r = train(tmp_path / "same", tiny / "tiny.json", "--steps", "1", "--lr", "1e-12", "--init", str(own))
    assert r.returncode == 0 and "records another architecture" not in r.stderr, r.stderr
    state = load_file(str(own))
    for record, said in [
        ("{", "phasornet.config: Expecting property name"),
        ('{"d_init_window": -1}', "phasornet.config: d_init_window must be a whole number"),
        ("[1]", "phasornet.config: "),
    ]:
        broken = tmp_path / "broken.safetensors"
        save_file(state, str(broken), metadata={"phasornet.config": record})
        r = train(tmp_path / "b", tiny / "tiny.json", "--steps", "1", "--init", str(broken))
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert f"--init {broken}: {said}" in r.stderr, (record, r.stderr)
    # a window differs and nothing misfits: the run trains its own configuration, and says so
    window = tmp_path / "window.json"
    window.write_text(json.dumps(dict(TINY, d_init_window=4)))
    r = train(tmp_path / "w", window, "--steps", "1", "--lr", "1e-12", "--init", str(own))
    assert r.returncode == 0 and "(d_init_window: 4 vs 0; this run vs the file's" in r.stderr, r.stderr
    label = json.loads((tmp_path / "w" / "weights.json").read_text())
    assert label["config"]["d_init_window"] == 4


def test_validate_scores_the_latest_checkpoint_and_keeps_its_weights(tiny, tmp_path):
    # tools/validate.py, the curve of score against steps that checkpoints are chosen by
    validate = [str(ROOT / ".venv" / "bin" / "python"), str(ROOT / "graphs/phasornet/python/tools/validate.py")]
    run = tmp_path / "run"
    r = train(run, tiny / "tiny.json", "--steps", "2")
    assert r.returncode == 0, r.stderr
    scenes = tmp_path / "scenes"
    r = subprocess.run(
        [str(RELEASE / "phasor"), "synth", str(scenes), "--count", "2", "--size", "64x96", "--max-disp", "12"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    r = subprocess.run([*validate, str(run), "--validation", str(scenes)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    (record,) = [json.loads(line) for line in (run / "validation.jsonl").read_text().splitlines()]
    assert record["step"] == 2 and sorted(record["validation"]["images"]) == ["scene_000", "scene_001"]
    # the kept weights are the checkpoint's, and record the run's architecture: exported with
    # --weights alone (no --config), as a user would ship the step, they score what was recorded
    kept = run / "validated" / "step_2.safetensors"
    model = torch.load(run / "checkpoint.pt", map_location="cpu", weights_only=True)["model"]
    weights = load_file(str(kept))
    assert sorted(weights) == sorted(model) and all(torch.equal(weights[k], model[k]) for k in model)
    with safe_open(str(kept), "pt") as f:
        assert Config.recorded(f.metadata()) == Config.load(tiny / "tiny.json")
    onnx_path = tmp_path / "step2.onnx"
    r = subprocess.run(
        [str(RELEASE / "phasor-export"), str(onnx_path), "--weights", str(kept)], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    report = tmp_path / "eval.json"
    r = subprocess.run(
        [str(RELEASE / "phasor"), "eval", "--model", str(onnx_path), "--dataset", "middlebury", "--root", str(scenes),
         "--threads", "2", "--json", str(report)],
        capture_output=True,
        text=True,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    # validate.py rounds EPE to 4 places; the same export on the same runtime and threads
    assert round(json.loads(report.read_text())["total"]["epe"], 4) == record["validation"]["epe"]
    # a second call appends, and a folder without a checkpoint is a clear error
    r = subprocess.run([*validate, str(run), "--validation", str(scenes)], capture_output=True, text=True)
    assert r.returncode == 0 and len((run / "validation.jsonl").read_text().splitlines()) == 2, r.stderr
    r = subprocess.run([*validate, str(tmp_path), "--validation", str(scenes)], capture_output=True, text=True)
    assert r.returncode == 2 and f"{tmp_path / 'checkpoint.pt'}: no checkpoint" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
