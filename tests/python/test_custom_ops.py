"""The ai.phasornet ops through Python onnxruntime: the plugin library and the standard-op form,
against numpy's FFT, numpy's LayerNorm, soft-argmin and bilinear formulas, and PyWavelets. Bad
inputs raise errors and the process survives.

Tolerance 1e-5 of the output's scale (max |reference|) for both forms: float32 FFTs, float32
DFT-matrix products (the standard PhaseOnly form), filters of at most 8 taps per axis and sums over
at most 192 channels round to about 1e-6 of it (tests/rust/custom_ops.rs has the measurements).
"""

import os
import subprocess
import sys
import textwrap

import numpy as np
import onnx
import pytest
import pywt
from conftest import PLUGIN, session
from onnx import TensorProto, helper

TOL = 1e-5
SHAPES = [(1, 32, 96, 312), (2, 3, 37, 53), (1, 3, 16, 16), (3, 2, 64, 65)]


def phase_only_ref(x, eps=1e-5):
    f = np.fft.fft2(x.astype(np.float64))
    return np.fft.ifft2(f / (np.abs(f) + eps)).real


def rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("form", ["custom", "standard"])
def test_phase_only_matches_numpy(zoo, plugin, shape, form):
    x = np.random.default_rng(1).uniform(-1, 1, shape).astype(np.float32)
    s = session(zoo / f"phase_only_{form}.onnx", plugin if form == "custom" else None)
    y = s.run(None, {"x": x})[0]
    assert y.shape == x.shape
    assert rel(y, phase_only_ref(x)) < TOL


@pytest.mark.parametrize("eps", [1, 10])
@pytest.mark.parametrize("form", ["custom", "standard"])
def test_phase_only_epsilon_reaches_the_kernel(zoo, plugin, eps, form):
    # |F| of a 37x53 plane of U(-1, 1) is about 4.4 on average, so epsilon 1 and 10 change the
    # output by tens of percent of its scale: a runner that dropped the attribute (1e-5) fails
    x = np.random.default_rng(5).uniform(-1, 1, (2, 3, 37, 53)).astype(np.float32)
    s = session(zoo / f"phase_only_eps{eps}_{form}.onnx", plugin if form == "custom" else None)
    y = s.run(None, {"x": x})[0]
    assert rel(y, phase_only_ref(x, eps)) < TOL
    assert rel(phase_only_ref(x), phase_only_ref(x, eps)) > 0.1


def channel_layer_norm_ref(x, scale, bias, eps):
    x = x.astype(np.float64)
    m = x.mean(1, keepdims=True)
    var = ((x - m) ** 2).mean(1, keepdims=True)
    per_channel = (1, -1) + (1,) * (x.ndim - 2)
    return (x - m) / np.sqrt(var + eps) * scale.reshape(per_channel) + bias.reshape(per_channel)


@pytest.mark.parametrize("shape", [(1, 32, 96, 312), (2, 3, 37, 53), (1, 192, 5, 7)])
@pytest.mark.parametrize("eps", [None, 1])
@pytest.mark.parametrize("form", ["custom", "standard"])
def test_channel_layer_norm_matches_numpy(zoo, plugin, shape, eps, form):
    # per-channel offsets and a spread of 0.3: a wrong mean, variance or epsilon shows
    rng = np.random.default_rng(3)
    c = shape[1]
    x = (rng.uniform(-0.3, 0.3, shape) + rng.uniform(-2, 2, (1, c, 1, 1))).astype(np.float32)
    scale = rng.uniform(-1.5, 1.5, c).astype(np.float32)
    bias = rng.uniform(-1, 1, c).astype(np.float32)
    stem = "channel_layer_norm" if eps is None else f"channel_layer_norm_eps{eps}"
    s = session(zoo / f"{stem}_{form}.onnx", plugin if form == "custom" else None)
    y = s.run(None, {"x": x, "scale": scale, "bias": bias})[0]
    want = channel_layer_norm_ref(x, scale, bias, 1e-5 if eps is None else eps)
    assert y.shape == x.shape
    assert rel(y, want) < TOL
    other = channel_layer_norm_ref(x, scale, bias, 1 if eps is None else 1e-5)
    assert rel(other, want) > 0.05


def test_channel_layer_norm_parameters_of_another_length_are_an_error(zoo):
    expect_error(
        zoo / "channel_layer_norm_custom.onnx",
        '{"x": np.zeros((1,4,2,2),np.float32), "scale": np.zeros(4,np.float32), "bias": np.zeros(5,np.float32)}',
        "ai.phasornet.ChannelLayerNorm: input Bias has shape [5]; [4] (X's channels) is required",
    )


def soft_argmin_ref(x, step, window=0):
    """The expected hypothesis times `step`, over those within `window` of numpy's argmax (the
    first largest; 0: all)."""
    x = x.astype(np.float64)
    d = np.arange(x.shape[1]).reshape(1, -1, 1, 1)
    e = np.exp(x - x.max(1, keepdims=True))
    if window:
        e = e * (np.abs(d - x.argmax(1)[:, None]) <= window)
    return step * (e * d).sum(1, keepdims=True) / e.sum(1, keepdims=True)


@pytest.mark.parametrize("d,step,window", [(192, 1.0, 0), (48, 4.0, 0), (192, 1.0, 8), (48, 4.0, 3)])
@pytest.mark.parametrize("shape", [(1, 24, 78), (2, 5, 7)])
@pytest.mark.parametrize("form", ["custom", "standard"])
def test_soft_argmin_matches_numpy(zoo, plugin, d, step, window, shape, form):
    # costs spread by 8: peaked, so a hypothesis off by one, a wrong step or a window one
    # hypothesis wider moves Y by whole pixels; the tolerance is TOL of the disparity range
    # step * (D - 1)
    n, h, w = shape
    x = np.random.default_rng(4).uniform(-8, 8, (n, d, h, w)).astype(np.float32)
    name = f"soft_argmin_d{d}_w{window}_{form}" if window else f"soft_argmin_d{d}_{form}"
    s = session(zoo / f"{name}.onnx", plugin if form == "custom" else None)
    y = s.run(None, {"x": x})[0]
    assert y.shape == (n, 1, h, w)
    span = step * (d - 1)
    want = soft_argmin_ref(x, step, window)
    assert np.abs(y - want).max() / span < TOL
    assert np.abs(soft_argmin_ref(x, 0.9 * step, window) - want).max() / span > 100 * TOL
    assert np.abs(soft_argmin_ref(x, step, window + 1 if window else 4) - want).max() / span > 100 * TOL


def upsample_volume_ref(x):
    """Hypotheses interleaved with their neighbours' means, then a 2x bilinear resize at
    half-pixel centres with the borders clamped, from the coordinate formula."""
    x = x.astype(np.float64)
    following = np.concatenate([x[:, 1:], x[:, -1:]], 1)
    z = np.stack([x, (x + following) / 2], 2).reshape(x.shape[0], -1, *x.shape[2:])
    for axis in (2, 3):
        n = z.shape[axis]
        src = np.clip((np.arange(2 * n) + 0.5) / 2 - 0.5, 0, n - 1)
        lo = np.floor(src).astype(int)
        hi = np.minimum(lo + 1, n - 1)
        f = (src - lo).reshape([-1 if a == axis else 1 for a in range(4)])
        z = np.take(z, lo, axis) * (1 - f) + np.take(z, hi, axis) * f
    return z


@pytest.mark.parametrize("shape", [(1, 24, 48, 156), (2, 24, 5, 7), (1, 24, 1, 1)])
@pytest.mark.parametrize("form", ["custom", "standard"])
def test_upsample_volume_matches_numpy(zoo, plugin, shape, form):
    x = np.random.default_rng(6).uniform(-1, 1, shape).astype(np.float32)
    s = session(zoo / f"upsample_volume_{form}.onnx", plugin if form == "custom" else None)
    y = s.run(None, {"x": x})[0]
    n, d, h, w = shape
    assert y.shape == (n, 2 * d, 2 * h, 2 * w)
    assert rel(y, upsample_volume_ref(x)) < TOL


def test_upsample_volume_of_an_empty_input_is_an_error(zoo):
    expect_error(
        zoo / "upsample_volume_custom.onnx",
        '{"x": np.zeros((1, 24, 0, 3), np.float32)}',
        "ai.phasornet.UpsampleVolume: input X of shape [1, 24, 0, 3] is empty",
    )


def dynamic_conv_ref(x, w):
    """Each item's 3x3 cross-correlation with its own weight, one zero pixel of padding: the nine
    shifted views of the padded input against the nine taps, summed over the input channels."""
    x = np.pad(x.astype(np.float64), ((0, 0), (0, 0), (1, 1), (1, 1)))
    h, wd = x.shape[2] - 2, x.shape[3] - 2
    return sum(
        np.einsum("noc,nchw->nohw", w[:, :, :, a, e].astype(np.float64), x[:, :, a : a + h, e : e + wd])
        for a in range(3)
        for e in range(3)
    )


@pytest.mark.parametrize("nhw", [(1, 48, 156), (2, 5, 7), (1, 1, 1), (3, 2, 300)])
@pytest.mark.parametrize("form", ["custom", "standard"])
def test_dynamic_conv_matches_numpy(zoo, plugin, nhw, form):
    n, h, w = nhw
    rng = np.random.default_rng(8)
    x = rng.uniform(-1, 1, (n, 32, h, w)).astype(np.float32)
    wt = rng.uniform(-1, 1, (n, 24, 32, 3, 3)).astype(np.float32)
    s = session(zoo / f"dynamic_conv_{form}.onnx", plugin if form == "custom" else None)
    y = s.run(None, {"x": x, "w": wt})[0]
    assert y.shape == (n, 24, h, w)
    want = dynamic_conv_ref(x, wt)
    assert rel(y, want) < TOL
    if h > 1 and w > 1:
        # a weight flipped in space is another conv (a 1x1 plane meets only the centre tap)
        assert rel(dynamic_conv_ref(x, wt[:, :, :, ::-1, ::-1]), want) > 100 * TOL


@pytest.mark.parametrize("wavelet", ["haar", "db2", "db3", "db4"])
@pytest.mark.parametrize("shape", [(1, 3, 96, 312), (2, 3, 37, 53), (1, 3, 16, 17)])
@pytest.mark.parametrize("form", ["custom", "standard"])
def test_wavelets_match_pywavelets(zoo, plugin, wavelet, shape, form):
    x = np.random.default_rng(2).uniform(-1, 1, shape).astype(np.float32)
    s = session(zoo / f"wavelet_{wavelet}_{form}.onnx", plugin if form == "custom" else None)
    ll, lh, hl, hh, y = s.run(["ll", "lh", "hl", "hh", "y"], {"x": x})
    x64 = x.astype(np.float64)
    ca, (ch, cv, cd) = pywt.dwt2(x64, wavelet, mode="zero", axes=(-2, -1))
    for got, want in [(ll, ca), (lh, ch), (hl, cv), (hh, cd)]:
        assert got.shape == want.shape
        assert rel(got, want) < TOL
    want_y = pywt.idwt2((ll.astype(np.float64), (lh, hl, hh)), wavelet, mode="zero", axes=(-2, -1))
    assert y.shape == want_y.shape
    assert rel(y, want_y) < TOL


def run_isolated(code):
    """Runs code in a fresh interpreter: a crash would show as a signal, not as a test error."""
    env = dict(os.environ, PHASOR_PLUGIN=str(PLUGIN))
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, env=env, timeout=120
    )


def model_file(tmp_path, node, inputs, outputs, name):
    graph = helper.make_graph([node], name, inputs, outputs)
    model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", 20), helper.make_opsetid("ai.phasornet", 1)]
    )
    path = tmp_path / f"{name}.onnx"
    onnx.save(model, path)
    return str(path)


def vi(name, dtype=TensorProto.FLOAT, rank=4):
    return helper.make_tensor_value_info(name, dtype, [f"{name}{i}" for i in range(rank)])


ERROR_SCRIPT = """
import os, sys, numpy as np, onnxruntime as ort
o = ort.SessionOptions(); o.register_custom_ops_library(os.environ["PHASOR_PLUGIN"])
try:
    s = ort.InferenceSession(sys.argv[1] if len(sys.argv) > 1 else {path!r}, o, providers=["CPUExecutionProvider"])
    s.run(None, {feeds})
    print("NO ERROR")
except Exception as e:
    print("ERROR:", e)
print("ALIVE")
"""


def expect_error(path, feeds, text):
    r = run_isolated(ERROR_SCRIPT.format(path=str(path), feeds=feeds))
    assert r.returncode == 0, f"the host process died: {r.returncode} {r.stderr[-2000:]}"
    assert "ALIVE" in r.stdout
    assert "ERROR:" in r.stdout and text in r.stdout, r.stdout


def test_empty_input_is_an_error(zoo):
    expect_error(
        zoo / "phase_only_custom.onnx",
        '{"x": np.zeros((1, 1, 0, 8), np.float32)}',
        "ai.phasornet.PhaseOnly: input X of shape [1, 1, 0, 8] is empty",
    )


def test_mismatched_subbands_are_an_error(zoo):
    feeds = (
        '{"ll": np.zeros((1,2,8,8),np.float32), "lh": np.zeros((1,2,8,8),np.float32), '
        '"hl": np.zeros((1,2,8,9),np.float32), "hh": np.zeros((1,2,8,8),np.float32)}'
    )
    expect_error(zoo / "idwt_only.onnx", feeds, "subband HL has shape [1, 2, 8, 9], LL has [1, 2, 8, 8]")


def test_unknown_wavelet_is_an_error(zoo):
    expect_error(
        zoo / "dwt_bad_wavelet.onnx",
        '{"x": np.zeros((1,1,8,8),np.float32)}',
        "ai.phasornet.Dwt2: unknown wavelet `sym9`",
    )


def test_unknown_mode_is_an_error(tmp_path):
    node = helper.make_node("Dwt2", ["x"], ["a", "b", "c", "d"], domain="ai.phasornet", mode="symmetric")
    path = model_file(tmp_path, node, [vi("x")], [vi(n) for n in "abcd"], "bad_mode")
    expect_error(path, '{"x": np.zeros((1,1,8,8),np.float32)}', "unknown mode `symmetric`")


def test_wrong_rank_is_an_error(tmp_path):
    node = helper.make_node("Dwt2", ["x"], ["a", "b", "c", "d"], domain="ai.phasornet")
    path = model_file(tmp_path, node, [vi("x", rank=3)], [vi(n) for n in "abcd"], "bad_rank")
    expect_error(path, '{"x": np.zeros((1,8,8),np.float32)}', "ai.phasornet.Dwt2: input has rank 3")


def test_wrong_dtype_is_an_error(tmp_path):
    node = helper.make_node("PhaseOnly", ["x"], ["y"], domain="ai.phasornet")
    path = model_file(tmp_path, node, [vi("x", TensorProto.DOUBLE)], [vi("y", TensorProto.DOUBLE)], "bad_dtype")
    # onnxruntime checks the plugin's declared float32 inputs when it loads the model
    expect_error(
        path,
        '{"x": np.zeros((1,1,8,8),np.float64)}',
        "Type 'tensor(double)' of input parameter (x) of operator (PhaseOnly)",
    )
