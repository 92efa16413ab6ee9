"""tools/quantize_int8.py: which convs become int8, what stays float, the metadata, and that the
quantized export still runs in both forms and stays near the float one."""

import json
import subprocess
import sys

import numpy as np
import onnx
import pytest
from conftest import RELEASE, ROOT, session

TOOL = ROOT / "graphs" / "phasornet" / "python" / "tools" / "quantize_int8.py"


def run(*args):
    return subprocess.run([sys.executable, str(TOOL), *map(str, args)], capture_output=True, text=True)


@pytest.fixture(scope="module")
def setup(tmp_path_factory, plugin):
    d = tmp_path_factory.mktemp("int8")
    o = subprocess.run(
        [str(RELEASE / "phasor"), "synth", str(d / "scenes"), "--count", "3", "--size", "96x160"],
        capture_output=True,
        text=True,
    )
    assert o.returncode == 0, o.stderr
    models = {}
    for ops in ["standard", "custom"]:
        src, out = d / f"lite-{ops}.onnx", d / f"lite-{ops}-int8.onnx"
        o = subprocess.run(
            [str(RELEASE / "phasor-export"), str(src), "--variant", "lite", "--ops", ops],
            capture_output=True,
            text=True,
        )
        assert o.returncode == 0, o.stderr
        extra = ["--plugin", plugin] if ops == "custom" else []
        o = run(src, out, "--calibration", d / "scenes", "--scenes", "2", *extra)
        assert o.returncode == 0, o.stderr
        models[ops] = (src, out)
    return d, models


def producers(model):
    return {o: n for n in model.graph.node for o in n.output}


@pytest.mark.parametrize("ops", ["standard", "custom"])
def test_convs_are_int8_per_channel_except_the_volume_the_soft_argmin_and_the_exact_lowerings(setup, ops):
    _, models = setup
    m = onnx.load(str(models[ops][1]))
    prod = producers(m)
    init = {i.name: i for i in m.graph.initializer}
    quantized, kept = [], []
    for n in m.graph.node:
        if n.op_type != "Conv":
            continue
        w = prod.get(n.input[1])
        if w is not None and w.op_type == "DequantizeLinear":
            quantized.append(n.name)
            # per output channel: one scale per filter
            scale = onnx.numpy_helper.to_array(init[w.input[1]])
            weight = onnx.numpy_helper.to_array(init[w.input[0]])
            assert weight.dtype == np.int8 and scale.shape == (weight.shape[0],), n.name
            x = prod.get(n.input[0])
            assert x is not None and x.op_type == "DequantizeLinear", f"{n.name}: activation not quantized"
        else:
            kept.append(n.name)
    assert len(quantized) > 50, quantized
    for name in quantized:
        assert not name.startswith(("cost_volume", "c2f")), name
        assert ".dwt2/" not in name and ".idwt2/" not in name and ".phase_only/" not in name, name
    assert any(k.startswith("c2f") for k in kept), kept
    # nothing of the volume or after it is rounded to 8 bits: no QuantizeLinear reads it
    for n in m.graph.node:
        if n.op_type == "QuantizeLinear" and n.input[0] in prod:
            assert not prod[n.input[0]].name.startswith(("cost_volume", "c2f")), n.name
    if ops == "standard":
        assert any(".dwt2/" in k for k in kept) and any(".idwt2/" not in k for k in kept), kept
    else:
        assert sum(n.domain == "ai.phasornet" for n in m.graph.node) > 0
    meta = {p.key: p.value for p in m.metadata_props}
    label = json.loads(meta["phasornet.quantization"])
    assert label["convs_quantized"] == len(quantized) and label["convs_float"] == len(kept), label
    assert meta["phasornet.ops"] == ops and "phasornet.config" in meta


def test_the_int8_export_runs_and_stays_near_the_float_one(setup, plugin):
    d, models = setup
    from PIL import Image

    scene = d / "scenes" / "scene_002"  # not among the 2 calibration scenes
    feed = {
        k: np.asarray(Image.open(scene / f).convert("RGB"), np.float32).transpose(2, 0, 1)[None].copy()
        for k, f in [("left", "im0.png"), ("right", "im1.png")]
    }
    outs = {}
    for ops, (src, out) in models.items():
        lib = plugin if ops == "custom" else None
        outs[ops] = [session(p, lib).run(["disparity"], feed)[0] for p in (src, out)]
    for ops, (f, q) in outs.items():
        assert np.all(np.isfinite(q)), ops
        diff = np.abs(q - f)
        # int8 activations move a disparity by a fraction of a pixel where the float one is sure,
        # and by more at edges: the median holds the bulk, the mean catches a broken scale
        # (a wrong zero point shifts every pixel by pixels)
        assert np.median(diff) < 0.5 and diff.mean() < 1.5, (ops, np.median(diff), diff.mean())
        assert not np.array_equal(q, f), f"{ops}: the int8 model computed the float one"
    # the two forms quantize the same convs with ranges from the same scenes: they agree as
    # closely as each does with its float model
    gap = np.abs(outs["standard"][1] - outs["custom"][1])
    assert np.median(gap) < 0.5, np.median(gap)


def test_errors_name_the_argument(setup, tmp_path):
    d, models = setup
    custom = models["custom"][0]
    o = run(custom, tmp_path / "x.onnx", "--calibration", d / "scenes")
    assert o.returncode == 2 and "ai.phasornet nodes: give --plugin" in o.stderr, o.stderr
    std = models["standard"][0]
    o = run(std, tmp_path / "x.onnx", "--calibration", tmp_path / "nowhere")
    assert o.returncode == 2 and "nowhere: no such folder" in o.stderr, o.stderr
    o = run(std, tmp_path / "x.onnx", "--calibration", d / "scenes", "--scenes", "9")
    assert o.returncode == 2 and "3 scenes" in o.stderr and "asks 9" in o.stderr, o.stderr
    o = run(std, std, "--calibration", d / "scenes")
    assert o.returncode == 2 and "would replace the input" in o.stderr, o.stderr
    assert not (tmp_path / "x.onnx").exists()
    assert "Traceback" not in o.stderr


def test_uint8_activations_give_u8s8(setup, tmp_path):
    d, models = setup
    out = tmp_path / "u8.onnx"
    o = run(models["standard"][0], out, "--calibration", d / "scenes", "--scenes", "1", "--activations", "uint8")
    assert o.returncode == 0, o.stderr
    m = onnx.load(str(out))
    init = {i.name: i for i in m.graph.initializer}
    zero_points = {
        onnx.numpy_helper.to_array(init[n.input[2]]).dtype for n in m.graph.node if n.op_type == "QuantizeLinear"
    }
    assert zero_points == {np.dtype(np.uint8)}, zero_points
    meta = {p.key: p.value for p in m.metadata_props}
    assert json.loads(meta["phasornet.quantization"])["activations"].startswith("uint8")
