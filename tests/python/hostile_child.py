"""One hostile case against the plugin, run in its own process by test_hostile_plugin.py, so that a
crash (SIGABRT, SIGSEGV) is observed by the test instead of killing it.

Usage: hostile_child.py PLUGIN CASE_JSON. Prints one JSON line: {"ok": bool, "error": str|null,
"shape": [...] | null}. A case is an op, its attributes, the domain version it imports, and either
an input given as numpy arrays or a size that an Expand node fills inside onnxruntime (so that the
big tensors are onnxruntime's, and only the kernel's own scratch can fail). `as_limit` caps the
address space above what the process has mapped once the session exists.
"""

import json
import resource
import sys

import numpy as np
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper


def attr(v):
    kind, value = v
    if kind == "tensor":
        return helper.make_tensor("t", TensorProto.FLOAT, [len(value)], value)
    if kind == "bytes":
        return value.encode("latin-1")
    return value


def build(case):
    op = case["op"]
    n_in = len(case.get("inputs", case.get("expand", [])))
    n_out = 4 if op == "Dwt2" else 1
    nodes, inits, inputs = [], [], []
    names = [f"x{i}" for i in range(n_in)]
    if "expand" in case:
        # a 1x1x1x1 constant expanded to the given shape inside onnxruntime
        for i, shape in enumerate(case["expand"]):
            inits.append(numpy_helper.from_array(np.array([[[[0.5 + i]]]], np.float32), f"one{i}"))
            inits.append(numpy_helper.from_array(np.array(shape, np.int64), f"shape{i}"))
            nodes.append(helper.make_node("Expand", [f"one{i}", f"shape{i}"], [names[i]]))
    else:
        for i, a in enumerate(case["inputs"]):
            dtype = {"float32": TensorProto.FLOAT, "float64": TensorProto.DOUBLE}[a["dtype"]]
            inputs.append(helper.make_tensor_value_info(names[i], dtype, a["shape"]))
    attrs = {k: attr(v) for k, v in case.get("attrs", {}).items()}
    outs = [f"y{j}" for j in range(n_out)]
    nodes.append(helper.make_node(op, names, outs, domain=case.get("domain", "ai.phasornet"), **attrs))
    graph = helper.make_graph(
        nodes,
        "hostile",
        inputs,
        [helper.make_tensor_value_info(o, TensorProto.FLOAT, None) for o in outs],
        initializer=inits,
    )
    opsets = [helper.make_opsetid("", 20)]
    if case.get("version", 1) is not None:
        opsets.append(helper.make_opsetid("ai.phasornet", case.get("version", 1)))
    return helper.make_model(graph, opset_imports=opsets, ir_version=9).SerializeToString()


def mapped_bytes():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmSize")


def main():
    plugin, case = sys.argv[1], json.loads(sys.argv[2])
    result = {"ok": False, "error": None, "shape": None}
    try:
        opts = ort.SessionOptions()
        opts.register_custom_ops_library(plugin)
        opts.log_severity_level = 4
        opts.intra_op_num_threads = 1
        # exact allocations for onnxruntime's tensors, so the limit falls inside the kernel
        opts.enable_cpu_mem_arena = False
        if case.get("warm_up"):
            # the kernels' thread pool and FFT plans exist before the limit, so that the limit
            # meets a scratch allocation (thread creation under the limit is its own case)
            small = dict(case, expand=[[1, 1, 16, 16]] * len(case["expand"]))
            ort.InferenceSession(build(small), opts, providers=["CPUExecutionProvider"]).run(None, {})
        s = ort.InferenceSession(build(case), opts, providers=["CPUExecutionProvider"])
        feeds = {}
        for i, a in enumerate(case.get("inputs", [])):
            x = np.random.default_rng(i).uniform(-1, 1, a["shape"]).astype(a["dtype"])
            if a.get("fill") is not None:
                x[...] = float(a["fill"])
            feeds[f"x{i}"] = x
        soft, hard = resource.getrlimit(resource.RLIMIT_AS)
        if "as_limit" in case:
            limit = mapped_bytes() + int(case["as_limit"])
            resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
        try:
            outs = s.run(None, feeds)
            result.update(ok=True, shape=list(outs[0].shape), finite=bool(np.isfinite(outs[0]).all()))
        finally:
            resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
    except Exception as e:  # a clean error is what the test wants to see
        result["error"] = str(e)
        if case.get("retry"):
            # the same session once the limit is lifted: a failure must not poison the plugin
            try:
                result["retry_shape"] = list(s.run(None, feeds)[0].shape)
            except Exception as e2:
                result["retry_error"] = str(e2)
    print(json.dumps(result), flush=True)


main()
