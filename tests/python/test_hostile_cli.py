"""Hostile inputs to the command-line tools, each run as a child process under a time limit and an
address-space limit. Every case must end as a clear error: exit 1 with `<tool>: error: ...` (or
clap's exit 2 for a bad argument), no panic, no signal, within its time, and nothing written that
the command did not finish."""

import os
import resource
import shutil
import stat
import struct
import subprocess
import time
import zlib

import numpy as np
import onnx
import pytest
from conftest import RELEASE, ROOT, record
from onnx import TensorProto, helper
from PIL import Image

PHASOR = RELEASE / "phasor"
EXPORT = RELEASE / "phasor-export"
# Address space for one child: onnxruntime and tract reserve far more than they touch (thread
# stacks, arenas), and the export of the largest allowed configuration maps about 4 GB; 8 GiB is
# still a third of the machine, and an unbounded allocation (the old 8 GB aborts) goes past it.
AS_LIMIT = 8 << 30
# The slowest clean error here is a model load in both runtimes, well under a second; 60 s only
# separates "refused" from "ran or hung" (the old hangs took minutes).
TIME_LIMIT = 60


def run(args, timeout=TIME_LIMIT, env=None):
    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (AS_LIMIT, AS_LIMIT))

    start = time.monotonic()
    p = subprocess.Popen(
        [str(a) for a in args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=limit, env=env
    )
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()
        record("cli", [str(a) for a in args], None, timeout, False)
        pytest.fail(f"{args}: still running after {timeout} s")
    seconds = time.monotonic() - start
    record("cli", [str(a) for a in args], p.returncode, seconds, p.returncode == 0)
    return p.returncode, out.decode(), err.decode(), seconds


def refused(args, message, code=1, **kw):
    rc, out, err, _ = run(args, **kw)
    assert rc == code, f"{args}: exit {rc}\n{err[-3000:]}"
    assert "panicked" not in err, err
    if code == 1:
        tool = os.path.basename(str(args[0]))
        assert err.startswith(f"{tool}: error: "), err
    assert message in err, f"{args}: {err}"
    return err


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile")
    rc, _, err, _ = run([EXPORT, d / "model.onnx"])
    assert rc == 0, err
    rgb = np.random.default_rng(0).integers(0, 255, (64, 64, 3), np.uint8)
    for name in ["left.png", "right.png"]:
        Image.fromarray(rgb).save(d / name)
    for name, (h, w) in {
        "tall.png": (100000, 1),
        "wide.png": (1, 100000),
        "dot.png": (1, 1),
    }.items():
        Image.new("RGB", (w, h)).save(d / name)
    # the size is refused from the header, before any decoding: a PNG that is its header alone
    # (encoding 144M real pixels took most of this fixture's time)
    (d / "huge.png").write_bytes(png_header(12000, 12000))
    return d


def png_header(w, h):
    """A PNG's signature, an IHDR for an 8-bit RGB w x h image, one IDAT of a single row's
    filter byte (readers look for the first IDAT before they answer the size), and IEND."""

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(b"\x00"))
        + chunk(b"IEND", b"")
    )


def test_huge_or_tiny_images_are_refused_before_decoding(files):
    for name, message in [
        ("tall.png", "is 100000x1 (HxW); the model needs at least 64"),
        ("wide.png", "is 1x100000 (HxW); the model needs at least 64"),
        ("dot.png", "is 1x1 (HxW); the model needs at least 64"),
        ("huge.png", "is 12000x12000 (HxW), 144000000 pixels; the limit here is"),
    ]:
        for backend in ["ort", "tract"]:
            err = refused(
                [
                    PHASOR,
                    "infer",
                    "--model",
                    files / "model.onnx",
                    "--backend",
                    backend,
                    files / name,
                    files / name,
                    "-o",
                    files / "never.pfm",
                ],
                message,
            )
            assert name in err
    assert not (files / "never.pfm").exists()
    err = refused(
        [
            PHASOR,
            "infer",
            "--model",
            files / "model.onnx",
            files / "huge.png",
            files / "huge.png",
            "-o",
            files / "never.pfm",
        ],
        "PHASOR_MAX_PIXELS",
    )
    # the limit can be raised, and then the size is the model's business: here it is lowered
    env = dict(os.environ, PHASOR_MAX_PIXELS="4000")
    refused(
        [
            PHASOR,
            "infer",
            "--model",
            files / "model.onnx",
            files / "left.png",
            files / "right.png",
            "-o",
            files / "never.pfm",
        ],
        "the limit here is 4000 pixels (set by PHASOR_MAX_PIXELS)",
        env=env,
    )
    # the least limit is one pixel; none is refused as a setting, before any image is read
    for value, message in [
        ("0", "PHASOR_MAX_PIXELS=0: the limit must be positive"),
        ("1", "the limit here is 1 pixels"),
    ]:
        refused(
            [PHASOR, "infer", "--model", files / "model.onnx", files / "left.png", files / "right.png"]
            + ["-o", files / "never.pfm"],
            message,
            env=dict(os.environ, PHASOR_MAX_PIXELS=value),
        )


@pytest.mark.parametrize("command", [["check", "--model", "M"], ["bench", "--model", "M"], ["synth", "S"]])
def test_sizes_beyond_the_limits_are_usage_errors(files, command):
    args = [files / "model.onnx" if a == "M" else files / "scenes" if a == "S" else a for a in command]
    refused([PHASOR, *args, "--size", "100000x100000"], "each side must be at most 16384", code=2)
    assert not (files / "scenes").exists()


def test_sizes_within_the_sides_but_over_the_pixels_or_under_the_minimum(files):
    refused(
        [PHASOR, "bench", "--model", files / "model.onnx", "--size", "16384x16384"],
        "268435456 pixels; the limit here is",
    )
    refused(
        [PHASOR, "check", "--model", files / "model.onnx", "--size", "30x30"],
        "--size is 30x30 (HxW); the model needs at least 64",
    )
    refused(
        [PHASOR, "synth", files / "scenes", "--size", "16384x16384"],
        "a synthetic scene may have at most 67108864 pixels",
    )
    refused([PHASOR, "synth", files / "scenes", "--max-disp", "nan"], "--max-disp NaN: it must be positive")
    refused([PHASOR, "synth", files / "scenes", "--max-disp", "1000"], "below the width 192")
    assert not (files / "scenes").exists()


@pytest.mark.parametrize(
    "command",
    [
        ["infer", "--model", "M", "L", "R", "-o", "O"],
        ["bench", "--model", "M", "--size", "64x64"],
        ["eval", "--model", "M", "--dataset", "kitti2015", "--root", "D"],
    ],
)
@pytest.mark.parametrize("backend", ["ort", "tract"])
def test_too_many_threads_are_refused(files, command, backend):
    sub = {
        "M": files / "model.onnx",
        "L": files / "left.png",
        "R": files / "right.png",
        "O": files / "never.pfm",
        "D": files,
    }
    args = [sub.get(a, a) for a in command]
    refused([PHASOR, *args, "--backend", backend, "--threads", "100000"], "--threads 100000: this machine has")


def test_tolerances_must_be_finite(files):
    for bad in ["nan", "inf", "-1e-5"]:
        refused(
            [PHASOR, "check", "--model", files / "model.onnx", f"--tolerance={bad}"],
            "a tolerance must be finite and >= 0",
            code=2,
        )


def write_pfm_header(path, w, h, data_bytes=64):
    path.write_bytes(f"Pf\n{w} {h}\n-1\n".encode() + b"\0" * data_bytes)


def write_npy_header(path, shape):
    header = f"{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}"
    header += " " * ((64 - (10 + len(header) + 1) % 64) % 64) + "\n"
    path.write_bytes(b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode() + b"\0" * 64)


@pytest.mark.parametrize("w,h", [(2**32, 2**32), (2**31, 2**31), (2**64 - 1, 1), (1, 2**64 - 1), (70000, 70000)])
def test_forged_pfm_sizes_are_errors(files, w, h):
    p = files / f"forged_{w}_{h}.pfm"
    write_pfm_header(p, w, h)
    refused([PHASOR, "eval", "--pred", p, "--gt", p], f"{p}: {w}x{h} is more than the 268435456 pixels")


@pytest.mark.parametrize("shape", [(2**32, 2**32), (2**61, 2), (2**40, 1)])
def test_forged_npy_shapes_are_errors(files, shape):
    p = files / f"forged_{shape[0]}.npy"
    write_npy_header(p, shape)
    refused([PHASOR, "eval", "--pred", p, "--gt", p], "is more than the 268435456 pixels")


def test_truncated_files_and_directories_are_errors(files):
    p = files / "short.pfm"
    write_pfm_header(p, 64, 64, data_bytes=100)
    refused([PHASOR, "eval", "--pred", p, "--gt", p], "64x64 PFM needs 16384 data bytes, the file has 100")
    d = files / "adir.pfm"
    d.mkdir(exist_ok=True)
    refused([PHASOR, "eval", "--pred", d, "--gt", d], "is a directory")
    refused([PHASOR, "infer", "--model", files / "model.onnx", d, d, "-o", files / "never.pfm"], "is a directory")
    refused(
        [PHASOR, "infer", "--model", files, files / "left.png", files / "right.png", "-o", files / "never.pfm"],
        "is a directory",
    )


def fake_export(path, kind):
    """A model with PhasorNet's inputs whose `disparity` is not [N, 1, H, W] float32."""
    nodes, inits = [], []
    if kind == "three_channels":
        nodes.append(helper.make_node("Add", ["left", "right"], ["disparity"]))
    elif kind in ("zero_channels", "int64"):
        inits += [
            helper.make_tensor(n, TensorProto.INT64, [1], [v])
            for n, v in [("s", 0), ("e", 0 if kind == "zero_channels" else 1), ("a", 1)]
        ]
        out = "disparity" if kind == "zero_channels" else "d32"
        nodes.append(helper.make_node("Slice", ["left", "s", "e", "a"], [out]))
        if kind == "int64":
            nodes.append(helper.make_node("Cast", ["d32"], ["disparity"], to=TensorProto.INT64))
    elif kind == "rank2":
        inits.append(helper.make_tensor("axes", TensorProto.INT64, [2], [0, 1]))
        nodes.append(helper.make_node("ReduceMean", ["left", "axes"], ["disparity"], keepdims=0))
    elif kind == "rank0":
        nodes.append(helper.make_node("ReduceMean", ["left"], ["disparity"], keepdims=0))
    dims = ["N", 3, "H", "W"]
    g = helper.make_graph(
        nodes,
        kind,
        [helper.make_tensor_value_info(n, TensorProto.FLOAT, dims) for n in ["left", "right"]],
        [helper.make_tensor_value_info("disparity", TensorProto.INT64 if kind == "int64" else TensorProto.FLOAT, None)],
        initializer=inits,
    )
    onnx.save(helper.make_model(g, opset_imports=[helper.make_opsetid("", 20)], ir_version=9), path)


@pytest.mark.parametrize(
    "kind,message",
    [
        ("three_channels", "its `disparity` output has shape [1, 3, 64, 64] for inputs [1, 3, 64, 64]"),
        ("zero_channels", "its `disparity` output has shape [1, 0, 64, 64]"),
        ("rank2", "its `disparity` output has shape [64, 64]"),
        ("rank0", "its `disparity` output has shape []"),
        ("int64", "output `disparity` is"),
    ],
)
@pytest.mark.parametrize("command", ["infer", "check"])
def test_models_whose_disparity_is_not_n1hw_are_errors(files, kind, message, command):
    model = files / f"fake_{kind}.onnx"
    fake_export(model, kind)
    if command == "infer":
        for backend in ["ort", "tract"]:
            err = refused(
                [
                    PHASOR,
                    "infer",
                    "--model",
                    model,
                    "--backend",
                    backend,
                    files / "left.png",
                    files / "right.png",
                    "-o",
                    files / "never.pfm",
                ],
                message,
            )
            assert str(model) in err
        assert not (files / "never.pfm").exists()
    else:
        err = refused([PHASOR, "check", "--model", model, "--size", "64x64"], message)
        assert str(model) in err


@pytest.mark.parametrize(
    "args,message",
    [
        (
            ["--max-disp", "18446744073709551612"],
            "--max-disp 18446744073709551612: max_disp must be a multiple of 4 from 4 to 1024",
        ),
        (["--max-disp", "100000"], "--max-disp 100000: max_disp must be a multiple of 4 from 4 to 1024"),
        (["--max-disp", "18446744073709551616"], "invalid value"),
        (["--height", "100000", "--width", "64"], "both must be from 64 to 16384"),
    ],
)
def test_export_arguments_out_of_range(files, args, message):
    out = files / "never.onnx"
    refused([EXPORT, out, *args], message, code=2 if message == "invalid value" else 1)
    assert not out.exists()


@pytest.mark.parametrize(
    "config,message",
    [
        ('{"ffn_factor": 1e30}', "ffn_factor must be above 0 and at most 8"),
        ('{"feature_channels": 18446744073709551615}', "feature_channels must be from 1 to 128"),
        ('{"feature_channels": 1000000}', "feature_channels must be from 1 to 128"),
        ('{"cvr_channels": 4e9}', "invalid type: floating point"),
        ('{"cvr_channels": 4000000000}', "cvr_channels must be from 1 to 256"),
        ('{"odconv_kernels": 100000000}', "odconv_kernels must be from 1 to 16"),
        ('{"feature_blocks": [1000000, 1, 1]}', "feature_blocks[0] must be from 1 to 8"),
        ('{"refine_heads": [1, 2, 4, 0]}', "refine_heads[3] = 0 does not divide"),
        ('{"max_disp": 190}', "max_disp must be a multiple of 4"),
        ('{"wavelet": "haar\\u0000"}', "unknown wavelet"),
        ('{"max_disp": 192,', "EOF while parsing"),
    ],
)
def test_export_configurations_out_of_range_name_the_file(files, config, message):
    cfg = files / "config.json"
    cfg.write_text(config)
    out = files / "never.onnx"
    refused([EXPORT, out, "--config", cfg], f"configuration {cfg}: ")
    refused([EXPORT, out, "--config", cfg], message)
    assert not out.exists()
    refused([EXPORT, out, "--config", files], "is a directory")


def test_outputs_through_symlinks_and_onto_special_files(files, tmp_path):
    infer = [PHASOR, "infer", "--model", files / "model.onnx", files / "left.png", files / "right.png", "-o"]
    target = tmp_path / "real.pfm"
    target.write_bytes(b"old")
    link = tmp_path / "link.pfm"
    link.symlink_to(target)
    rc, _, err, _ = run([*infer, link])
    assert rc == 0, err
    assert link.is_symlink() and target.read_bytes().startswith(b"Pf\n64 64\n")

    fifo = tmp_path / "fifo.pfm"
    os.mkfifo(fifo)
    refused([*infer, fifo], "is not a regular file")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    folder = tmp_path / "folder.pfm"
    folder.mkdir()
    refused([*infer, folder], "is a directory")
    refused([EXPORT, fifo], "is not a regular file")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    if os.geteuid() == 0:
        # a copy of /dev/full (char 1:7), never the real one
        dev = tmp_path / "full"
        os.mknod(dev, 0o600 | stat.S_IFCHR, os.makedev(1, 7))
        refused([EXPORT, dev], "is not a regular file")
        assert stat.S_ISCHR(os.lstat(dev).st_mode)


def test_synthetic_scenes_are_written_all_or_nothing(files, tmp_path):
    out = tmp_path / "scenes"
    rc, _, err, _ = run([PHASOR, "synth", out, "--count", "2", "--size", "64x96"])
    assert rc == 0, err
    before = (out / "scene_001" / "im0.png").read_bytes()
    # a second set over the first replaces its scenes and leaves no staging folder
    rc, _, err, _ = run([PHASOR, "synth", out, "--count", "2", "--size", "64x96", "--seed", "5"])
    assert rc == 0, err
    assert sorted(os.listdir(out)) == ["scene_000", "scene_001"]
    assert (out / "scene_001" / "im0.png").read_bytes() != before
    # a folder that cannot be made: an error, and nothing left behind
    blocker = tmp_path / "file"
    blocker.write_text("x")
    refused([PHASOR, "synth", blocker / "scenes"], "cannot write")
    assert blocker.read_text() == "x"


def test_disparity_and_colour_are_written_all_or_nothing(files, tmp_path):
    out = tmp_path / "out.pfm"
    err = refused(
        [
            PHASOR,
            "infer",
            "--model",
            files / "model.onnx",
            files / "left.png",
            files / "right.png",
            "-o",
            out,
            "--color",
            tmp_path / "missing" / "dir" / "c.png",
        ],
        "missing/dir/c.png",
    )
    assert "nothing was written" in err
    assert not out.exists()
    assert sorted(os.listdir(tmp_path)) == []


def test_special_files_as_inputs_are_refused_at_once(files, tmp_path):
    """A FIFO would block a reader until something writes to it, and /dev/urandom streams without
    end: every input the tools read is refused unless it is a regular file, at once."""
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    model = files / "model.onnx"
    pair = [files / "left.png", files / "right.png"]
    refused([EXPORT, tmp_path / "m.onnx", "--weights", fifo], "is a FIFO, not a regular file")
    refused([EXPORT, tmp_path / "m.onnx", "--weights", "/dev/urandom"], "is a device, not a regular file")
    refused([EXPORT, tmp_path / "m.onnx", "--config", fifo], "is a FIFO, not a regular file")
    refused([PHASOR, "infer", "--model", model, "--list", fifo, "-o", tmp_path], "is a FIFO, not a regular file")
    refused([PHASOR, "infer", "--model", model, fifo, pair[1], "-o", tmp_path / "d.pfm"], "is a FIFO")
    scenes = tmp_path / "scenes"
    rc, _, err, _ = run([PHASOR, "synth", scenes, "--count", "1", "--size", "64x64"])
    assert rc == 0, err
    gt = scenes / "scene_000" / "disp0GT.pfm"
    gt.unlink()
    os.mkfifo(gt)
    refused([PHASOR, "eval", "--model", model, "--dataset", "middlebury", "--root", scenes], "is a FIFO")
    pfm = tmp_path / "fifo.pfm"
    os.mkfifo(pfm)
    refused([PHASOR, "eval", "--pred", pfm, "--gt", pfm], "is a FIFO")
    refused([PHASOR, "color", pfm, tmp_path / "c.png"], "is a FIFO")
    assert not (tmp_path / "m.onnx").exists()


@pytest.mark.parametrize("flag", ["--warmup", "--runs"])
def test_bench_counts_are_bounded(files, flag):
    refused([PHASOR, "bench", "--model", files / "model.onnx", flag, "4294967295"], "1000", code=2)


def test_a_backend_named_twice_is_refused(files):
    refused([PHASOR, "bench", "--model", files / "model.onnx", "--backend", "ort,ort"], "--backend ort is given twice")


def test_inputs_are_never_overwritten(files, tmp_path):
    """An output that is one of the run's inputs is refused before anything is read or written,
    however it is spelled (a symlink, ./), and the input is left as it was."""
    import shutil

    left, right = tmp_path / "left.png", tmp_path / "right.png"
    shutil.copy(files / "left.png", left)
    shutil.copy(files / "right.png", right)
    before = left.read_bytes()
    infer = [PHASOR, "infer", "--model", files / "model.onnx"]
    refused([*infer, left, right, "-o", left], f"output {left} is the input {left}: refusing to overwrite an input")
    link = tmp_path / "link.png"
    link.symlink_to(right)
    refused([*infer, left, right, "-o", link], "refusing to overwrite an input")
    refused([*infer, left, right, "-o", tmp_path / "d.pfm", "--color", tmp_path / "." / "left.png"], "refusing")
    refused([*infer, left, right, "-o", tmp_path / "d.png", "--color", tmp_path / "d.png"], "are one file")
    # a list line whose output is its own right image, or another line's input
    lst = tmp_path / "pairs.txt"
    lst.write_text(f"{left} {right} {tmp_path / 'a.pfm'}\n{left} {right} {right}\n")
    refused([*infer, "--list", lst], f"output {right} is the input {right}")
    lst.write_text(f"{left} {right} {tmp_path / 'a.pfm'}\n{left} {right} {tmp_path / 'a.pfm'}\n")
    refused([*infer, "--list", lst], "are one file")
    assert left.read_bytes() == before and not (tmp_path / "a.pfm").exists()
    # phasor color onto its own input
    d = tmp_path / "d.png"
    rc, _, err, _ = run([*infer, left, right, "-o", d])
    assert rc == 0, err
    kitti = d.read_bytes()
    refused([PHASOR, "color", d, d], f"output {d} is the input {d}")
    assert d.read_bytes() == kitti


def test_colour_views_are_pngs_and_their_range_may_be_negative(files, tmp_path):
    d = tmp_path / "d.pfm"
    infer = [PHASOR, "infer", "--model", files / "model.onnx", files / "left.png", files / "right.png"]
    rc, _, err, _ = run([*infer, "-o", d])
    assert rc == 0, err
    refused([PHASOR, "color", d, tmp_path / "out.pfm"], "the colour view is a PNG; give an output name ending in .png")
    assert not (tmp_path / "out.pfm").exists()
    for args in (["--range", "-5:10"], ["--range=-5:10"]):
        rc, _, err, _ = run([PHASOR, "color", d, tmp_path / "c.png", *args])
        assert rc == 0 and "-5.00 px (blue) to 10.00 px (red)" in err, err


def test_an_empty_list_is_an_error(files, tmp_path):
    lst = tmp_path / "empty.txt"
    lst.write_text("# nothing yet\n\n")
    refused([PHASOR, "infer", "--model", files / "model.onnx", "--list", lst], "no pairs (every line is blank")


def test_an_openvino_path_to_another_library_is_a_clean_error(files, tmp_path):
    std = tmp_path / "std.onnx"
    rc, _, err, _ = run([EXPORT, std, "--ops", "standard"])
    assert rc == 0, err
    venv = RELEASE.parents[1] / ".venv" / "lib"
    ort = sorted(venv.glob("python3*/site-packages/onnxruntime/capi/libonnxruntime.so*"))
    env = dict(os.environ, OPENVINO_DYLIB_PATH=str(ort[0]))
    pair = [files / "left.png", files / "right.png"]
    err = refused(
        [PHASOR, "infer", "--model", std, "--backend", "openvino", *pair, "-o", tmp_path / "d.pfm"],
        "is not OpenVINO's C library (libopenvino_c.so): it lacks ov_core_create",
        env=env,
    )
    assert "not loaded" not in err


def test_export_refuses_repeated_keys_and_unusable_weights(files, tmp_path):
    config = tmp_path / "c.json"
    config.write_text('{"max_disp": 96, "max_disp": 128}')
    refused([EXPORT, tmp_path / "m.onnx", "--config", config], "the key `max_disp` is given twice")
    import torch
    from safetensors.torch import save_file

    w = tmp_path / "w.safetensors"
    rc, _, err, _ = run([EXPORT, tmp_path / "seeded.onnx", "--variant", "lite", "--seed", "1", "--save-weights", w])
    assert rc == 0, err
    from safetensors.torch import load_file

    t = load_file(str(w))
    t["refine.output.bias"] = torch.tensor([float("nan")])
    save_file(t, str(w))
    refused(
        [EXPORT, tmp_path / "m.onnx", "--variant", "lite", "--weights", w],
        "`refine.output.bias`: 1 of 1 values NaN or infinite",
    )
    assert not (tmp_path / "m.onnx").exists()
    # a finite value beyond 1e15 exports, with a warning naming the tensor
    t["refine.output.bias"] = torch.tensor([1e30])
    save_file(t, str(w))
    rc, _, err, _ = run([EXPORT, tmp_path / "m.onnx", "--variant", "lite", "--weights", w])
    assert rc == 0 and "warning: `refine.output.bias`: 1 of 1 values beyond ±1e15" in err, err


def test_an_export_killed_mid_write_leaves_nothing_behind_the_next(tmp_path):
    out = tmp_path / "m.onnx"
    stale = tmp_path / ".m.onnx.tmp4294967295"  # above every pid_max: its writer is gone
    stale.write_bytes(b"half a model")
    rc, _, err, _ = run([EXPORT, out, "--variant", "lite"])
    assert rc == 0, err
    assert out.exists() and not stale.exists()


def test_output_names_are_refused_before_the_model_loads_and_a_refused_batch_leaves_no_folder(files, tmp_path):
    """`-o x.jpg` and `--color x.jpg` are refused before any inference (a broken model proves it:
    loading it would be the first error), and a batch run that fails at the model leaves no
    empty output folder behind."""
    broken = tmp_path / "broken.onnx"
    broken.write_bytes(b"not a model")
    infer = [PHASOR, "infer", "--model", broken, files / "left.png", files / "right.png"]
    refused([*infer, "-o", tmp_path / "d.jpg"], "d.jpg: a disparity is written as .pfm (float), .png")
    refused([*infer, "-o", tmp_path / "d.pfm", "--color", tmp_path / "c.jpg"], "--color " + str(tmp_path / "c.jpg"))
    assert not (tmp_path / "d.pfm").exists()
    frames = tmp_path / "frames"
    frames.mkdir()
    Image.open(files / "left.png").save(frames / "0001.png")
    out = tmp_path / "out"
    refused([PHASOR, "infer", "--model", broken, "--left-dir", frames, "--right-dir", frames, "-o", out], "broken.onnx")
    assert not out.exists(), "the refused batch left its output folder"


def test_a_copied_binary_finds_only_the_libraries_its_documentation_names(files, tmp_path):
    """`phasor` copied out of the checkout, with no ORT_DYLIB_PATH and no library beside it, fails
    naming where it looked, and never reaches back into the build tree's .venv; with
    libonnxruntime beside it, it runs."""
    deployed = tmp_path / "opt" / "bin"
    deployed.mkdir(parents=True)
    shutil.copy2(PHASOR, deployed / "phasor")
    env = {k: v for k, v in os.environ.items() if k != "ORT_DYLIB_PATH"}
    args = [deployed / "phasor", "infer", "--model", files / "model.onnx", "--backend", "ort"]
    args += [files / "left.png", files / "right.png", "-o", tmp_path / "d.pfm"]
    err = refused(args, "the onnxruntime library (libonnxruntime.so) was not found", env=env)
    assert str(deployed) in err and "../lib" in err and ".venv" not in err.split("Looked in:")[1], err
    assert not (tmp_path / "d.pfm").exists()
    wheel = next((ROOT / ".venv" / "lib").glob("python3*/site-packages/onnxruntime/capi"))
    lib = sorted(wheel.glob("libonnxruntime.so*"))[-1]
    shutil.copy2(lib, deployed / lib.name)
    rc, _, err, _ = run(args, env=env)
    assert rc == 0, err


@pytest.mark.parametrize("name", ["sparse.pfm", "sparse.npy"])
def test_a_large_file_of_something_else_is_refused_by_its_magic_before_it_is_read(tmp_path, name):
    """A sparse 1.5 GiB file named .pfm or .npy, within the readers' size bound but with the
    wrong magic: the refusal comes from its first bytes. Under a 1 GiB address-space cap,
    reading it whole would fail to allocate instead, so the message tells which happened."""
    big = tmp_path / name
    with open(big, "wb") as f:
        f.write(b"GARBAGE!")
        f.truncate(3 << 29)

    def one_gib():
        resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))

    o = subprocess.run(
        [str(PHASOR), "color", str(big), str(tmp_path / "c.png")], capture_output=True, text=True, preexec_fn=one_gib
    )
    want = "it does not start with Pf or PF" if name.endswith(".pfm") else "missing the \\x93NUMPY magic"
    assert o.returncode == 1 and want in o.stderr, o.stderr
    assert not (tmp_path / "c.png").exists()


def test_a_swapped_pair_gets_a_warning_and_the_right_order_none(files, tmp_path):
    """A textured view and the same view with its content 12 px to the left (a right view): in
    that order no warning; in the other order a warning naming both files, and the run goes on."""
    y, x = np.mgrid[0:96, 0:320].astype(np.float64)

    def view(shift):
        u = x + shift
        v = 120 + 60 * np.sin(u * 0.37) + 50 * np.cos(u * 0.11 + y * 0.05)
        return np.repeat(v[..., None], 3, axis=2).clip(0, 255).astype(np.uint8)

    left, right = tmp_path / "l.png", tmp_path / "r.png"
    Image.fromarray(view(0.0)).save(left)
    Image.fromarray(view(12.0)).save(right)
    infer = [PHASOR, "infer", "--model", files / "model.onnx"]
    rc, _, err, _ = run([*infer, left, right, "-o", tmp_path / "a.pfm"])
    assert rc == 0 and "look swapped" not in err, err
    rc, _, err, _ = run([*infer, right, left, "-o", tmp_path / "b.pfm"])
    assert rc == 0 and f"{right} and {left} look swapped" in err, err
    assert (tmp_path / "b.pfm").exists()


@pytest.mark.parametrize("ext", ["bmp", "tiff", "webp"])
def test_bmp_tiff_and_webp_give_the_pngs_disparity(files, tmp_path, ext):
    """The same pixels as BMP, TIFF or lossless WebP: the same disparity as the PNG, bit for bit."""
    names = []
    for side in ["left", "right"]:
        p = tmp_path / f"{side}.{ext}"
        options = {"lossless": True} if ext == "webp" else {}
        Image.open(files / f"{side}.png").save(p, **options)
        names.append(p)
    assert np.array_equal(np.asarray(Image.open(names[0]).convert("RGB")), np.asarray(Image.open(files / "left.png")))
    infer = [PHASOR, "infer", "--model", files / "model.onnx"]
    rc, _, err, _ = run([*infer, files / "left.png", files / "right.png", "-o", tmp_path / "png.pfm"])
    assert rc == 0, err
    rc, _, err, _ = run([*infer, *names, "-o", tmp_path / f"{ext}.pfm"])
    assert rc == 0, err
    assert (tmp_path / "png.pfm").read_bytes() == (tmp_path / f"{ext}.pfm").read_bytes()
