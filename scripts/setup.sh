#!/usr/bin/env bash
# Sets up a new machine for this checkout, idempotently: the Python environments (pinned), which
# also carry the onnxruntime shared library the Rust runtime loads, then the release build.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}

# venv DIR PACKAGE...: (re)creates DIR unless it already holds exactly these packages.
venv() {
  local dir=$1; shift
  local want="$*"
  if [ -x "$dir/bin/python" ] && [ "$(cat "$dir/.phasor-packages" 2>/dev/null)" = "$want" ]; then
    return
  fi
  echo "setup: creating $dir ($want)"
  rm -rf "$dir"
  "$PY" -m venv "$dir"
  "$dir/bin/pip" install --quiet --disable-pip-version-check "$@"
  echo "$want" > "$dir/.phasor-packages"
}

# The main environment: the references for the tests, and libonnxruntime for the Rust runtime.
# torch is the training side (the PhasorNet twin); its default wheel brings CUDA libraries and runs
# on CPU too. OpenCV gives the StereoSGBM baseline; onnxscript is torch.onnx's dynamo exporter,
# for graphs/phasornet/python/tools/torch_onnx_report.py. OpenVINO runs the standard-op export in
# tests/python/test_twin.py. scikit-image segments the photos the training scenes are made from, and
# it and scikit-learn carry some of those photos (and Middlebury's Motorcycle, a test pair).
venv .venv onnx==1.23.2 onnxruntime==1.32.0 numpy==2.4.6 PyWavelets==1.9.0 pytest==9.2.0 pillow==12.0.0 \
  torch==2.15.0 safetensors==0.8.0 tqdm==4.70.1 opencv-python-headless==5.1.0.95 onnxscript==0.7.2 \
  openvino==2026.5.0 scikit-image==0.26.0 scikit-learn==1.9.1
# The twin (graphs/phasornet/python) as an editable package: `import phasornet`, `phasor-train`.
.venv/bin/pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation \
  -e graphs/phasornet/python
# The oldest onnxruntime the plugin is claimed to support, for its test.
venv .venv-ort120 onnxruntime==1.20.1 numpy==2.1.3 PyWavelets==1.8.0
# The Python lint gate of scripts/test.sh, apart so that a ruff upgrade never rebuilds .venv.
venv .venv-lint ruff==0.17.5

if ! ls .venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.* >/dev/null 2>&1; then
  echo "setup: the onnxruntime wheel in .venv has no libonnxruntime.so; remove .venv and run scripts/setup.sh again" >&2
  exit 1
fi

# The real stereo pairs the tests re-score the shipped checkpoints on (test data only).
scripts/fetch_data.sh real

cargo build --release --locked --workspace
echo "setup: done (binaries and libphasornet_ops.so in target/release)"
