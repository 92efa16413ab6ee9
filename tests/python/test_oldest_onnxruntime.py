"""The plugin in the oldest onnxruntime the README claims (1.20), in its own venv."""

import subprocess

from conftest import PLUGIN, ROOT

OLD_VENV = ROOT / ".venv-ort120"

SCRIPT = r"""
import sys, numpy as np, onnxruntime as ort, pywt
assert ort.__version__.startswith("1.20"), ort.__version__
o = ort.SessionOptions(); o.register_custom_ops_library(sys.argv[1])
zoo = sys.argv[2]
x = np.random.default_rng(5).uniform(-1, 1, (2, 3, 37, 53)).astype(np.float32)
y = ort.InferenceSession(zoo + "/phase_only_custom.onnx", o, providers=["CPUExecutionProvider"]).run(None, {"x": x})[0]
f = np.fft.fft2(x.astype(np.float64)); ref = np.fft.ifft2(f / (np.abs(f) + 1e-5)).real
e1 = np.abs(y - ref).max() / np.abs(ref).max()
rel = lambda a, b: np.abs(a - b).max() / np.abs(b).max()
s = ort.InferenceSession(zoo + "/wavelet_db3_custom.onnx", o, providers=["CPUExecutionProvider"])
bands = s.run(["ll", "lh", "hl", "hh", "y"], {"x": x})
ca, (ch, cv, cd) = pywt.dwt2(x.astype(np.float64), "db3", mode="zero", axes=(-2, -1))
y_ref = pywt.idwt2((bands[0].astype(np.float64), tuple(bands[1:4])), "db3", mode="zero", axes=(-2, -1))
e2 = max(rel(got, want) for got, want in zip(bands, [ca, ch, cv, cd, y_ref]))
print(ort.__version__, e1, e2)
assert e1 < 1e-5 and e2 < 1e-5
"""
# 1e-5 of each output's scale, as in test_custom_ops.py: float32 FFTs and filters of at most
# 8 taps per axis round to about 1e-6 of the scale; the same bound in the oldest host.


def test_plugin_runs_in_onnxruntime_1_20(zoo):
    py = OLD_VENV / "bin" / "python"
    assert py.exists(), f"{py} is missing: scripts/setup.sh --dev creates it"
    r = subprocess.run([str(py), "-c", SCRIPT, str(PLUGIN), str(zoo)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    assert r.stdout.startswith("1.20")
