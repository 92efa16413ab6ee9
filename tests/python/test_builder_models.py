"""Builder output: onnx.checker's full check, and onnxruntime against numpy on the same files.

Tolerance 1e-5 of the output's scale: float32 graphs whose outputs sum at most a few hundred
O(1) products, against float64 numpy.
"""

import numpy as np
import onnx
import onnx.numpy_helper
import pytest
from conftest import session

TOL = 1e-5


def weights(model):
    return {t.name: onnx.numpy_helper.to_array(t).astype(np.float64) for t in model.graph.initializer}


def conv(x, w, b=None, stride=1, pad=0, group=1):
    n, c, h, wd = x.shape
    o, cg, kh, kw = w.shape
    xp = np.pad(x, ((0, 0), (0, 0), (pad, pad), (pad, pad)))
    ho, wo = (h + 2 * pad - kh) // stride + 1, (wd + 2 * pad - kw) // stride + 1
    y = np.zeros((n, o, ho, wo))
    og = o // group
    for g in range(group):
        xs = xp[:, g * cg : (g + 1) * cg]
        for a in range(kh):
            for e in range(kw):
                patch = xs[:, :, a : a + stride * ho : stride, e : e + stride * wo : stride]
                y[:, g * og : (g + 1) * og] += np.einsum("nchw,oc->nohw", patch, w[g * og : (g + 1) * og, :, a, e])
    if b is not None:
        y += b[None, :, None, None]
    return y


def conv_transpose(x, w, b, stride, pad):
    n, c, h, wd = x.shape
    _, o, kh, kw = w.shape
    full = np.zeros((n, o, (h - 1) * stride + kh, (wd - 1) * stride + kw))
    for a in range(kh):
        for e in range(kw):
            full[:, :, a : a + stride * h : stride, e : e + stride * wd : stride] += np.einsum(
                "nchw,co->nohw", x, w[:, :, a, e]
            )
    return full[:, :, pad : full.shape[2] - pad, pad : full.shape[3] - pad] + b[None, :, None, None]


def sigmoid(v):
    return 1 / (1 + np.exp(-v))


def conv_stack_ref(w, x):
    y = conv(x, w["conv1.weight"], w["conv1.bias"], 1, 1)
    y = np.where(y < 0, 0.1 * y, y)
    y = np.maximum(conv(y, w["conv2.weight"], None, 2, 1, 2), 0)
    y = sigmoid(conv_transpose(y, w["up.weight"], w["up.bias"], 2, 1))
    mix = (w["mix.weight"] * sigmoid(x.mean())).astype(np.float32).astype(np.float64)
    return conv(y, mix)


def attention_ref(w, x, heads=2):
    n, c, h, wd = x.shape
    t = x.transpose(0, 2, 3, 1)
    t = (t - t.mean(-1, keepdims=True)) / np.sqrt(t.var(-1, keepdims=True) + 1e-5) * w["norm.weight"] + w["norm.bias"]
    t = t.transpose(0, 3, 1, 2)
    qkv = conv(conv(t, w["qkv.weight"]), w["qkv_dwconv.weight"], None, 1, 1, 3 * c)
    q, k, v = (a.reshape(n, heads, c // heads, h * wd) for a in np.split(qkv, 3, axis=1))
    q = q / np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), 1e-12)
    k = k / np.maximum(np.linalg.norm(k, axis=-1, keepdims=True), 1e-12)
    logits = q @ k.transpose(0, 1, 3, 2) * w["temperature"]
    a = np.exp(logits - logits.max(-1, keepdims=True))
    a /= a.sum(-1, keepdims=True)
    out = (a @ v).reshape(n, c, h, wd)
    return x + conv(out, w["project_out.weight"])


@pytest.mark.parametrize(
    "name",
    [
        "conv_stack",
        "channel_attention",
        "phase_only_custom",
        "phase_only_standard",
        "wavelet_db3_custom",
        "wavelet_db3_standard",
    ],
)
def test_full_check_passes(zoo, name):
    model = onnx.load(zoo / f"{name}.onnx")
    onnx.checker.check_model(model, full_check=True)


@pytest.mark.parametrize("name,ref,c", [("conv_stack", conv_stack_ref, 3), ("channel_attention", attention_ref, 8)])
@pytest.mark.parametrize("shape", [(1, 16, 24), (2, 13, 9)])
def test_onnxruntime_matches_numpy(zoo, name, ref, c, shape):
    path = zoo / f"{name}.onnx"
    w = weights(onnx.load(path))
    x = np.random.default_rng(3).uniform(-1, 1, (shape[0], c) + shape[1:]).astype(np.float32)
    y = session(path).run(None, {"x": x})[0]
    want = ref(w, x.astype(np.float64))
    assert y.shape == want.shape
    assert np.abs(y - want).max() / max(1.0, np.abs(want).max()) < TOL
