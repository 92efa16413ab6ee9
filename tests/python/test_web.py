"""The browser demo (examples/web): the standard-ops `lite` export in onnxruntime-web, in headless
Chromium, gives onnxruntime's disparity on its sample pair, run by the page's own button. The
sample is `phasor synth --count 1 --size 128x256 --seed 5`'s scene, which the fixture makes again
to check that the shipped files are that scene. scripts/setup.sh --dev installs
Debian's chromium and the page's npm packages (onnxruntime-web, playwright-core)."""

import json
import re
import shutil
import socket
import subprocess
import sys
import time

import numpy as np
import onnxruntime
import pytest
from conftest import RELEASE, ROOT
from PIL import Image

WEB = ROOT / "examples" / "web"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    if not (shutil.which("chromium") and shutil.which("node")):
        pytest.skip("Chromium or Node.js is not installed here (scripts/setup.sh --dev installs chromium as root)")
    assert (WEB / "node_modules" / "playwright-core").is_dir(), "run scripts/setup.sh --dev (npm ci in examples/web)"
    d = tmp_path_factory.mktemp("web")
    o = subprocess.run([RELEASE / "phasor", "synth", d / "scenes", "--count", "1", "--size", "128x256", "--seed", "5"])
    assert o.returncode == 0
    for ours, shipped in (("im0", "left"), ("im1", "right")):
        made = np.asarray(Image.open(d / "scenes" / "scene_000" / f"{ours}.png"))
        assert np.array_equal(made, np.asarray(Image.open(WEB / "sample" / f"{shipped}.png"))), shipped
    model = d / "lite-standard.onnx"
    export = [RELEASE / "phasor-export", "--variant", "lite", "--ops", "standard", model]
    o = subprocess.run(export, capture_output=True)
    assert o.returncode == 0, o.stderr
    port = free_port()
    server = subprocess.Popen(
        [sys.executable, WEB / "serve.py", "--model", model, "--port", str(port)],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert server.stdout.readline().startswith("serve: http://127.0.0.1:")
    yield d, model, f"http://127.0.0.1:{port}/"
    server.terminate()
    server.wait(10)


def test_the_page_gives_onnxruntimes_disparity(served):
    d, model, url = served
    out, shot = d / "page.json", d / "page.png"
    started = time.monotonic()
    o = subprocess.run(
        ["node", WEB / "drive.mjs", url, "sample", "-", out, shot, CHROMIUM],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert o.returncode == 0, o.stderr
    page = json.loads(out.read_text())
    assert "error" not in page, page
    print(f"page: {page['status']}; {time.monotonic() - started:.1f} s with Chromium's start")
    # no WebGPU in a headless Chromium without a GPU: the WebAssembly backend, with threads
    # because serve.py makes the page cross-origin isolated
    assert page["provider"] in ("wasm", "webgpu") and page["isolated"] is True
    assert re.match(r"256x128 in \d+ ms \((wasm|webgpu)\); disparity ", page["status"]), page["status"]
    assert not [m for m in page["messages"] if m.startswith(("error", "pageerror"))], page["messages"]

    left, right = (np.asarray(Image.open(WEB / "sample" / f"{v}.png").convert("RGB")) for v in ("left", "right"))
    feed = {
        "left": left.transpose(2, 0, 1)[None].astype(np.float32),
        "right": right.transpose(2, 0, 1)[None].astype(np.float32),
    }
    reference = onnxruntime.InferenceSession(str(model), providers=["CPUExecutionProvider"]).run(["disparity"], feed)[0]
    got = np.asarray(page["disparity"], np.float32).reshape(reference.shape)
    diff = np.abs(got - reference)
    print(f"web against onnxruntime: max {diff.max():.2e} px, mean {diff.mean():.2e} px")
    # the same graph in another build of onnxruntime's kernels (WebAssembly SIMD, other GEMM
    # blocking and summation orders): float32 rounding through ~100 convolutions and the DFT
    # matrices, about 1e-6 relative a layer; measured here: max 1.9e-5 px, mean 1.7e-6 px on
    # disparities up to 33 px
    assert diff.max() < 1e-3 and diff.mean() < 1e-4, (diff.max(), diff.mean())
    # and the screenshot holds the drawn disparity: a canvas of the pair's size, not blank
    screenshot = np.asarray(Image.open(shot).convert("RGB"))
    assert screenshot.shape[0] > 128 and len(np.unique(screenshot.reshape(-1, 3), axis=0)) > 100
