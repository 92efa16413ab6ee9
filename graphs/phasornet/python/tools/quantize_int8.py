"""Post-training int8 of a PhasorNet export with onnxruntime's static quantizer, and the scores
that decide whether it ships:

    .venv/bin/python graphs/phasornet/python/tools/quantize_int8.py MODEL.onnx OUT.onnx \\
        --calibration data/val-photo [--scenes 8] [--plugin target/release/libphasornet_ops.so]

- QDQ format, int8 activations (asymmetric, per tensor, MinMax over the calibration scenes) and
  int8 weights (symmetric, per output channel): onnxruntime's default pairing (S8S8).
  `--activations uint8` gives U8S8, the pairing x86's VNNI and AMX-INT8 multiply natively.
- Only `Conv` is quantized, and not all of them. Kept in float, by node name:
  - the cost volume (`cost_volume/...`) and everything after it in `c2f` (the volume's
    refinement, the 192-hypothesis upsampling and the soft-argmin): a disparity is an
    expectation over hypotheses, and an 8-bit step in the volume moves it by whole pixels;
  - the standard lowerings of the custom ops (`.dwt2/`, `.idwt2/`, `.phase_only/`): their taps
    and DFT matrices are exact constants, and the inverse wavelet must cancel the forward one;
  - the convs that read the volume or `d_init` (GCFRM's inputs): a quantized reader would put a
    Q/DQ pair on that tensor, and onnxruntime's QDQ form gives every reader the rounded values;
  - convs whose weight is computed at run time (ODConv's attention-scaled kernel).
  The custom-op form keeps its `ai.phasornet` nodes as they are (they run in float in the plugin).
- Before quantizing, onnxruntime's basic optimizations fold the graph's weight `Slice`s (the split
  q/k/v projections) into initializers, so those convs get per-channel weights too.
- Calibration: the first `--scenes` scenes of a `phasor eval --dataset middlebury` folder, in
  name order. Give it held-out-photo scenes (`phasornet.training.photo_scenes write`); score the
  result on scenes it did not see.
- The output keeps the input's `phasornet.*` metadata and adds `phasornet.quantization`.
  It is written atomically.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from phasornet.training import datasets
from phasornet.training.files import atomic_write_bytes

CUSTOM_DOMAIN = "ai.phasornet"
FLOAT_PREFIXES = ("cost_volume/", "c2f/", "c2f.")
FLOAT_PARTS = (".dwt2/", ".idwt2/", ".phase_only/")


class QuantizeError(Exception):
    pass


def calibration_scenes(root: Path, count: int) -> list[datasets.Sample]:
    if not root.is_dir():
        raise QuantizeError(f"--calibration {root}: no such folder")
    try:
        scenes = datasets.samples("middlebury", root)
    except datasets.LayoutError as e:
        raise QuantizeError(f"--calibration {root}: {e}") from None
    if len(scenes) < count:
        raise QuantizeError(
            f"--calibration {root}: {len(scenes)} scenes with im0.png and im1.png, --scenes asks {count}"
        )
    return scenes[:count]


def options_class(ort, plugin: Path | None):
    """SessionOptions that know the plugin's ops. A class, not an instance: the quantizer's
    calibration session calls a plain `SessionOptions()`, which this class stands in for."""

    class PluginOptions(ort.SessionOptions):
        def __init__(self):
            super().__init__()
            self.log_severity_level = 3
            if plugin:
                self.register_custom_ops_library(str(plugin))

    return PluginOptions


def fold_constants(ort, model: Path, out: Path, options) -> None:
    """onnxruntime's basic (provider-independent) optimizations, constant folding among them."""
    so = options()
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_BASIC
    so.optimized_model_filepath = str(out)
    try:
        ort.InferenceSession(str(model), so, providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime's own error types
        raise QuantizeError(f"{model}: onnxruntime cannot load it: {e}") from None


def type_custom_outputs(model) -> int:
    """Declares the `ai.phasornet` nodes' outputs float32. onnx's shape inference cannot type a
    custom op's outputs, and the quantizer leaves an untyped tensor in float: a conv reading a
    PhaseOnly would then get int8 weights but float activations, a float conv with extra work."""
    from onnx import TensorProto, helper

    known = {v.name for v in model.graph.value_info}
    added = 0
    for n in model.graph.node:
        if n.domain != CUSTOM_DOMAIN:
            continue
        for o in n.output:
            if o and o not in known:
                model.graph.value_info.append(helper.make_tensor_value_info(o, TensorProto.FLOAT, None))
                added += 1
    return added


def float_nodes(model) -> list[str]:
    """The Conv nodes kept in float (see the module's docstring)."""
    init = {i.name for i in model.graph.initializer}
    made_by = {o: n.name for n in model.graph.node for o in n.output}
    keep = []
    for n in model.graph.node:
        if n.op_type != "Conv":
            continue
        inside = n.name.startswith(FLOAT_PREFIXES) or any(p in n.name for p in FLOAT_PARTS)
        # a quantized reader of the volume or of d_init would put one Q/DQ pair on that tensor
        # for every reader, the soft-argmin and the final residual add among them
        reads_the_volume = made_by.get(n.input[0], "").startswith(FLOAT_PREFIXES)
        if inside or reads_the_volume or n.input[1] not in init:
            keep.append(n.name)
    return keep


def quantize(a) -> dict:
    import onnx
    import onnxruntime as ort
    from onnxruntime import quantization as q

    if not a.model.is_file():
        raise QuantizeError(f"{a.model}: no such model file")
    try:
        source = onnx.load(str(a.model))
    except Exception as e:  # DecodeError and friends
        raise QuantizeError(f"{a.model}: not a readable ONNX model ({e})") from None
    custom = any(n.domain == CUSTOM_DOMAIN for n in source.graph.node)
    if custom and not a.plugin:
        raise QuantizeError(f"{a.model} has {CUSTOM_DOMAIN} nodes: give --plugin (target/release/libphasornet_ops.so)")
    if a.plugin and not a.plugin.is_file():
        raise QuantizeError(f"--plugin {a.plugin}: no such file")
    scenes = calibration_scenes(a.calibration, a.scenes)

    class Reader(q.CalibrationDataReader):
        def __init__(self):
            self.left = iter(scenes)

        def get_next(self):
            scene = next(self.left, None)
            if scene is None:
                return None
            try:
                return {"left": datasets.read_image(scene.left)[None], "right": datasets.read_image(scene.right)[None]}
            except datasets.LayoutError as e:
                raise QuantizeError(f"--calibration: {e}") from None

    options = options_class(ort, a.plugin)

    with tempfile.TemporaryDirectory(prefix="phasor-int8-") as tmp:
        folded = Path(tmp) / "folded.onnx"
        fold_constants(ort, a.model, folded, options)
        model = onnx.load(str(folded))
        typed = type_custom_outputs(model)
        onnx.save(model, str(folded))
        keep = float_nodes(model)
        quantized = sum(n.op_type == "Conv" for n in model.graph.node) - len(keep)
        real_options = ort.SessionOptions
        ort.SessionOptions = options
        try:
            q.quantize_static(
                str(folded),
                str(Path(tmp) / "int8.onnx"),
                Reader(),
                quant_format=q.QuantFormat.QDQ,
                op_types_to_quantize=["Conv"],
                per_channel=True,
                activation_type=q.QuantType.QUInt8 if a.activations == "uint8" else q.QuantType.QInt8,
                weight_type=q.QuantType.QInt8,
                nodes_to_exclude=keep,
                calibrate_method=q.CalibrationMethod.MinMax,
            )
        finally:
            ort.SessionOptions = real_options
        out = onnx.load(str(Path(tmp) / "int8.onnx"))
        label = {
            "format": "QDQ",
            "activations": f"{a.activations} per tensor, MinMax",
            "weights": "int8 symmetric per channel",
            "convs_quantized": quantized,
            "convs_float": len(keep),
            "custom_outputs_typed": typed,
            "calibration": f"{a.scenes} scenes of {a.calibration.name}",
            "onnxruntime": ort.__version__,
        }
        del out.metadata_props[:]
        for p in source.metadata_props:
            out.metadata_props.add(key=p.key, value=p.value)
        out.metadata_props.add(key="phasornet.quantization", value=json.dumps(label))
        data = out.SerializeToString()
    try:
        atomic_write_bytes(a.out, data)
    except OSError as e:
        raise QuantizeError(f"cannot write {a.out}: {e.strerror}") from None
    return label


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("model", type=Path)
    p.add_argument("out", type=Path)
    p.add_argument("--calibration", type=Path, required=True, help="a middlebury-layout folder of scenes")
    p.add_argument("--scenes", type=int, default=8)
    p.add_argument("--plugin", type=Path, help="libphasornet_ops.so, for a custom-op export")
    p.add_argument(
        "--activations",
        choices=["int8", "uint8"],
        default="int8",
        help="int8 (onnxruntime's default, S8S8) or uint8 (U8S8, the pairing x86's VNNI multiplies natively)",
    )
    a = p.parse_args(argv)
    if a.scenes < 1:
        p.error(f"--scenes {a.scenes}: expected at least 1")
    if a.out.resolve() == a.model.resolve():
        p.error(f"{a.out}: the output would replace the input")
    try:
        label = quantize(a)
    except QuantizeError as e:
        print(f"quantize_int8: {e}", file=sys.stderr)
        return 2
    print(f"wrote {a.out}: {label['convs_quantized']} convs int8, {label['convs_float']} kept in float")
    return 0


if __name__ == "__main__":
    sys.exit(main())
