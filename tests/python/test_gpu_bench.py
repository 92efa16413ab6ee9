"""tools/gpu_bench.py, as far as a machine without a GPU can test it: a missing GPU provider is a
clear error, a custom-op export is refused, and the whole script rehearses on the CPU provider."""

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import RELEASE, TOOLS, tool

TOOL = TOOLS / "gpu_bench.py"


def load_tool():
    return tool("gpu_bench")


def run(*args):
    return subprocess.run([sys.executable, str(TOOL), *map(str, args)], capture_output=True, text=True)


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    d = tmp_path_factory.mktemp("gpu")
    std, custom = d / "lite-standard.onnx", d / "lite-custom.onnx"
    for path, ops in [(std, "standard"), (custom, "custom")]:
        o = subprocess.run(
            [str(RELEASE / "phasor-export"), str(path), "--variant", "lite", "--ops", ops],
            capture_output=True,
            text=True,
        )
        assert o.returncode == 0, o.stderr
    return d, std, custom


def test_a_missing_cuda_provider_names_what_is_offered_and_the_wheel(exports):
    d, std, _ = exports
    import onnxruntime as ort

    if "CUDAExecutionProvider" in ort.get_available_providers():
        pytest.skip("this onnxruntime has CUDA")
    out = d / "never.json"
    o = run(std, "--provider", "cuda", "--size", "64x96", "--json", out)
    assert o.returncode == 2, o.stderr
    assert "Traceback" not in o.stderr
    assert "no CUDAExecutionProvider" in o.stderr and "CPUExecutionProvider" in o.stderr, o.stderr
    assert "onnxruntime-gpu" in o.stderr, o.stderr
    assert not out.exists()


def test_a_custom_op_export_is_refused_with_the_command_that_makes_the_standard_one(exports):
    _, _, custom = exports
    o = run(custom, "--provider", "cpu", "--size", "64x96")
    assert o.returncode == 2, o.stderr
    assert "ai.phasornet nodes" in o.stderr and "--ops standard" in o.stderr, o.stderr


@pytest.mark.parametrize(
    "args, message",
    [
        (["--provider", "rocm"], "--provider 'rocm'"),
        (["--size", "64"], "expected HxW"),
        (["--runs", "0"], "--runs 0"),
        (["--tolerance", "nan"], "--tolerance nan"),
    ],
)
def test_bad_arguments_name_the_argument(exports, args, message):
    _, std, _ = exports
    o = run(std, *args)
    assert o.returncode == 2 and message in o.stderr and "Traceback" not in o.stderr, o.stderr


def test_no_such_model_is_named(tmp_path):
    o = run(tmp_path / "missing.onnx", "--provider", "cpu")
    assert o.returncode == 2 and "missing.onnx: no such model file" in o.stderr, o.stderr


def test_the_cpu_rehearsal_runs_the_whole_script_and_writes_the_report(exports):
    d, std, _ = exports
    out = d / "cpu.json"
    o = run(std, "--provider", "cpu", "--size", "64x96", "--runs", "3", "--warmup", "2", "--json", out)
    assert o.returncode == 0, o.stderr
    report = json.loads(out.read_text())
    assert report["size"] == [64, 96] and report["onnxruntime"]
    [r] = report["results"]
    assert r["provider"] == "CPUExecutionProvider" and len(r["runs_ms"]) == 3
    assert 0 < r["min_ms"] <= r["median_ms"] <= r["max_ms"], r
    # the same provider and threads on the same input: onnxruntime's CPU kernels are deterministic
    assert r["agreement"] <= 1e-6 and r["ok"] is True and r["held_to_tolerance"], r
    assert "CPUExecutionProvider" in o.stdout and "(ok)" in o.stdout, o.stdout


def test_agreement_is_relative_to_the_references_scale_and_nan_fails():
    tool = load_tool()
    ref = np.full((1, 1, 4, 6), 10.0, np.float32)
    got = ref.copy()
    assert tool.agreement(got, ref) == 0.0
    got[0, 0, 3, 5] += 0.01  # one pixel off by 0.01 px is 1e-3 of a 10 px map
    assert tool.agreement(got, ref) == pytest.approx(1e-3, rel=1e-4)
    got[0, 0, 0, 0] = np.nan
    assert tool.agreement(got, ref) == float("inf")
    with pytest.raises(tool.BenchError, match="shape"):
        tool.agreement(ref[..., :5], ref)


def test_the_pair_is_a_plane_at_the_stated_disparity():
    tool = load_tool()
    left, right = tool.stereo_pair(32, 48, shift=8)
    assert left.shape == right.shape == (1, 3, 32, 48) and left.dtype == np.float32
    # left[x] = right[x - d]: the point at x in the left view is d px to its left in the right
    np.testing.assert_array_equal(left[..., 8:], right[..., :-8])
    assert not np.array_equal(left, right)
