"""The project's ONNX messages decode a file written by the onnx package and re-encode it to the
same bytes."""

import subprocess

import numpy as np
import onnx
from conftest import RELEASE
from onnx import TensorProto, helper, numpy_helper


def test_roundtrip_is_byte_identical(tmp_path, zoo):
    w = numpy_helper.from_array(np.arange(12, dtype=np.float32).reshape(3, 4), "w")
    ints = helper.make_tensor("ints", TensorProto.INT64, [3], [1, -2, 3])
    nodes = [
        helper.make_node("MatMul", ["x", "w"], ["y"], name="mm", doc_string="matmul"),
        helper.make_node("Constant", [], ["c"], value=ints),
        helper.make_node("LeakyRelu", ["y"], ["z"], alpha=0.25),
        helper.make_node("Transpose", ["z"], ["t"], perm=[1, 0]),
        helper.make_node("Resize", ["t", "", "s"], ["r"], mode="linear", coordinate_transformation_mode="half_pixel"),
        helper.make_node(
            "Custom", ["r"], ["o"], domain="my.domain", floats_attr=[0.5, 1.5], strings_attr=["a", "b"], zero=0
        ),
    ]
    graph = helper.make_graph(
        nodes,
        "g",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["N", 3])],
        [helper.make_tensor_value_info("o", TensorProto.FLOAT, [None, "M"])],
        initializer=[w, numpy_helper.from_array(np.array([1.0, 2.0], np.float32), "s")],
        value_info=[helper.make_tensor_value_info("y", TensorProto.FLOAT, ["N", 4])],
        doc_string="graph doc",
    )
    ext = onnx.TensorProto(name="ext", data_type=TensorProto.FLOAT, dims=[2], data_location=TensorProto.EXTERNAL)
    ext.external_data.add(key="location", value="weights.bin")
    graph.initializer.append(ext)
    model = helper.make_model(
        graph,
        producer_name="pytest",
        producer_version="1",
        doc_string="model doc",
        opset_imports=[helper.make_opsetid("", 20), helper.make_opsetid("my.domain", 3)],
    )
    helper.set_model_props(model, {"a": "1", "b": "2"})
    func = onnx.FunctionProto(name="f", domain="my.domain", input=["a"], output=["b"])
    func.node.append(helper.make_node("Relu", ["a"], ["b"]))
    func.opset_import.append(helper.make_opsetid("", 20))
    model.functions.append(func)
    src = tmp_path / "in.onnx"
    src.write_bytes(model.SerializeToString())
    dst = tmp_path / "out.onnx"
    subprocess.run([str(RELEASE / "phasor-test-graphs"), "--roundtrip", str(src), str(dst)], check=True)
    assert dst.read_bytes() == src.read_bytes()


def test_zoo_files_roundtrip_through_the_onnx_package(zoo):
    for path in sorted(zoo.glob("*.onnx")):
        data = path.read_bytes()
        assert onnx.load_from_string(data).SerializeToString() == data, path.name
