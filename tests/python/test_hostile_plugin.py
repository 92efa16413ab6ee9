"""Hostile inputs to the plugin, each in a child process (hostile_child.py): the host must see a
clean onnxruntime exception, never a crash. A case passes when the child exits 0 having printed
its result, and the result is the expected error (or output)."""

import json
import subprocess
import sys
import time

import pytest
from conftest import ROOT, record

CHILD = ROOT / "tests" / "python" / "hostile_child.py"
MIB = 1 << 20


def run_case(plugin, case, timeout=120):
    start = time.monotonic()
    p = subprocess.run(
        [sys.executable, str(CHILD), plugin, json.dumps(case)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    seconds = time.monotonic() - start
    if p.returncode != 0:
        record("plugin", case, p.returncode, seconds, False)
    assert p.returncode == 0, f"the host died ({p.returncode}): {p.stderr[-2000:]}"
    result = json.loads(p.stdout.strip().splitlines()[-1])
    record("plugin", case, p.returncode, seconds, result["ok"])
    return result


def f32(*shape, fill=None):
    return {"dtype": "float32", "shape": list(shape), "fill": fill}


# The C API reads an INTS attribute as floats and a FLOATS one as ints, so the plugin names the
# two together; tract's adapter, which sees the protobuf, names the one it is.

# Each big case gives onnxruntime room for its own tensors (a few 100 MB, exactly allocated with
# the arena off) and then caps the address space 384 MiB above what the process had mapped: the
# kernel's 134-268 MB scratch buffers no longer fit. Before they were fallible, the plugin
# aborted the host here ("memory allocation of ... bytes failed").
ALLOCATION_CASES = {
    "PhaseOnly 8192x8192": ({"op": "PhaseOnly", "expand": [[1, 1, 8192, 8192]]}, "spectrum of a plane"),
}


@pytest.mark.parametrize("name", list(ALLOCATION_CASES))
def test_failed_scratch_allocation_is_an_error(plugin, name):
    case, what = ALLOCATION_CASES[name]
    r = run_case(plugin, dict(case, as_limit=384 * MIB, warm_up=True))
    assert not r["ok"]
    assert f"ai.phasornet.{case['op']}: cannot allocate the {what}" in r["error"], r["error"]
    assert "bytes)" in r["error"]


# The wavelet kernels hold a few rows of scratch per plane (a ring of L filtered rows), not the
# two 134 MB planes they once did: under the cap that fails PhaseOnly above, they run.
STREAMING_CASES = {
    "Dwt2 8192x8192": ({"op": "Dwt2", "expand": [[1, 1, 8192, 8192]]}, [1, 1, 4098, 4098]),
    "Idwt2 to 8192x8192": ({"op": "Idwt2", "expand": [[1, 1, 4098, 4098]] * 4}, [1, 1, 8192, 8192]),
}


@pytest.mark.parametrize("name", list(STREAMING_CASES))
def test_wavelets_need_no_plane_sized_scratch(plugin, name):
    case, shape = STREAMING_CASES[name]
    r = run_case(plugin, dict(case, as_limit=384 * MIB, warm_up=True))
    assert r["ok"], r
    assert r["shape"] == shape and r["finite"], r


@pytest.mark.parametrize("op", ["PhaseOnly", "Dwt2"])
def test_kernel_threads_that_cannot_start_are_an_error_and_retried(plugin, op):
    # 1 MiB of address space above the session: no thread stack fits, so the kernels' pool cannot
    # start (rayon's global pool panicked here). Once the limit is lifted, the same session runs.
    r = run_case(plugin, {"op": op, "inputs": [f32(1, 1, 8, 8)], "as_limit": MIB, "retry": True})
    assert not r["ok"]
    assert f"ai.phasornet.{op}: cannot start the kernel threads" in r["error"], r["error"]
    assert r.get("retry_shape") == ([1, 1, 8, 8] if op == "PhaseOnly" else [1, 1, 6, 6]), r


ATTRIBUTE_CASES = [
    # (op, attrs, expected message)
    ("PhaseOnly", {"epsilon": ["int", 1000]}, "attribute `epsilon`: has type INT; FLOAT is expected"),
    ("PhaseOnly", {"epsilon": ["str", "x"]}, "attribute `epsilon`: has type STRING; FLOAT is expected"),
    (
        "PhaseOnly",
        {"epsilon": ["floats", [1.0, 2.0]]},
        "attribute `epsilon`: has type INTS or FLOATS; FLOAT is expected",
    ),
    ("PhaseOnly", {"epsilon": ["tensor", [1.0]]}, "attribute `epsilon`: has type TENSOR; FLOAT is expected"),
    ("PhaseOnly", {"epsilon": ["float", -1.0]}, "attribute `epsilon` must be finite and >= 0, got -1"),
    ("PhaseOnly", {"epsilon": ["float", float("nan")]}, "attribute `epsilon` must be finite and >= 0, got NaN"),
    ("Dwt2", {"wavelet": ["int", 3]}, "attribute `wavelet`: has type INT; STRING is expected"),
    ("Dwt2", {"wavelet": ["float", 3.0]}, "attribute `wavelet`: has type FLOAT; STRING is expected"),
    ("Dwt2", {"mode": ["ints", [1, 2]]}, "attribute `mode`: has type INTS or FLOATS; STRING is expected"),
    ("Dwt2", {"wavelet": ["bytes", "haar\0junk"]}, "attribute `wavelet` contains a NUL byte"),
    ("Idwt2", {"mode": ["bytes", "zero\0"]}, "attribute `mode` contains a NUL byte"),
    ("Dwt2", {"wavelet": ["str", "db9"]}, "unknown wavelet `db9`"),
    ("Idwt2", {"mode": ["str", "symmetric"]}, "unknown mode `symmetric`"),
    ("SoftArgmin", {"step": ["int", 2]}, "attribute `step`: has type INT; FLOAT is expected"),
    ("SoftArgmin", {"step": ["float", float("inf")]}, "attribute `step` must be finite, got inf"),
    ("SoftArgmin", {"window": ["float", 8.0]}, "attribute `window`: has type FLOAT; INT is expected"),
    ("SoftArgmin", {"window": ["int", -1]}, "attribute `window` must be from 0 to 2^31 - 1, got -1"),
    ("SoftArgmin", {"window": ["int", 2**31]}, "attribute `window` must be from 0 to 2^31 - 1, got 2147483648"),
]


@pytest.mark.parametrize("op,attrs,message", ATTRIBUTE_CASES)
def test_attribute_of_the_wrong_type_or_value_is_refused(plugin, op, attrs, message):
    n_in = 4 if op == "Idwt2" else 1
    case = {"op": op, "attrs": {k: [t, v] for k, (t, v) in attrs.items()}, "inputs": [f32(1, 1, 8, 8)] * n_in}
    r = run_case(plugin, case)
    assert not r["ok"]
    assert f"ai.phasornet.{op}: {message}" in r["error"], r["error"]


def test_absent_attributes_take_the_defaults(plugin):
    r = run_case(plugin, {"op": "Dwt2", "inputs": [f32(1, 1, 8, 8)]})
    assert r["ok"] and r["shape"] == [1, 1, 6, 6], r  # db3: floor((8 + 5) / 2)


SHAPE_CASES = [
    ({"op": "PhaseOnly", "inputs": [f32(5)]}, "input has rank 1; rank >= 2 is required"),
    ({"op": "PhaseOnly", "inputs": [f32(1, 0, 4)]}, "is empty"),
    ({"op": "Dwt2", "inputs": [f32(1, 8, 8)]}, "[N, C, H, W] is required"),
    ({"op": "Dwt2", "inputs": [f32(1, 1, 0, 8)]}, "is empty"),
    ({"op": "Idwt2", "inputs": [f32(1, 1, 4, 4)] * 3 + [f32(1, 1, 4, 5)]}, "subband HH has shape [1, 1, 4, 5]"),
    ({"op": "Idwt2", "inputs": [f32(1, 1, 1, 1)] * 4, "attrs": {"wavelet": ["str", "db4"]}}, "too small for db4"),
    ({"op": "PhaseOnly", "inputs": [{"dtype": "float64", "shape": [1, 1, 4, 4]}]}, "Type Error"),
    ({"op": "SoftArgmin", "inputs": [f32(7)]}, "input X has rank 1; [N, D, ...] (rank >= 2) is required"),
    ({"op": "SoftArgmin", "inputs": [f32(1, 4, 0)]}, "is empty"),
    ({"op": "UpsampleVolume", "inputs": [f32(1, 4, 4)]}, "input X has rank 3; [N, D, H, W] (rank 4) is required"),
    (
        {"op": "DynamicConv3x3", "inputs": [f32(2, 4, 5, 5), f32(1, 3, 4, 3, 3)]},
        "input W has shape [1, 3, 4, 3, 3]; [2, Cout, 4, 3, 3] (X's batch and channels) is required",
    ),
    ({"op": "DynamicConv3x3", "inputs": [f32(1, 4, 0, 5), f32(1, 3, 4, 3, 3)]}, "is empty"),
]


@pytest.mark.parametrize("case,message", SHAPE_CASES)
def test_bad_shapes_and_types_are_errors(plugin, case, message):
    r = run_case(plugin, case)
    assert not r["ok"]
    assert message in r["error"], r["error"]


@pytest.mark.parametrize("fill", ["nan", "inf", "0"])
def test_non_finite_and_zero_inputs_run(plugin, fill):
    # not errors: NaN in, NaN out; an all-zero plane has no phase (Y = 0)
    r = run_case(plugin, {"op": "PhaseOnly", "inputs": [f32(1, 1, 8, 8, fill=fill)]})
    assert r["ok"] and r["shape"] == [1, 1, 8, 8]
    assert r["finite"] == (fill == "0")


@pytest.mark.parametrize("fill", ["nan", "inf", "0"])
def test_soft_argmin_of_non_finite_volumes_is_nan_not_an_error(plugin, fill):
    # the contract: a position holding a NaN or +inf is NaN; a flat volume's expectation is finite
    r = run_case(plugin, {"op": "SoftArgmin", "inputs": [f32(1, 6, 4, 4, fill=fill)]})
    assert r["ok"] and r["shape"] == [1, 1, 4, 4]
    assert r["finite"] == (fill == "0")
