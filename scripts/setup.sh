#!/usr/bin/env bash
# Sets up a new machine for this checkout, idempotently.
#
#   scripts/setup.sh         what the export and `phasor infer|check|bench|eval` need: a small
#                            .venv holding the onnxruntime wheel (whose libonnxruntime.so the Rust
#                            runtime loads), then the release build of the tools and the plugin.
#   scripts/setup.sh --dev   also the test and training side: torch (the PhasorNet twin and
#                            phasor-train), OpenVINO, OpenCV, onnxscript, PyWavelets, pytest and
#                            the rest in .venv, .venv-ort120 (the oldest onnxruntime tested),
#                            .venv-lint (ruff), the real test pairs, Chromium and the browser
#                            demo's npm packages, and the whole workspace.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
dev=0
case "${1:-}" in
  "") ;;
  --dev) dev=1 ;;
  *) echo "usage: scripts/setup.sh [--dev]" >&2; exit 2 ;;
esac

# venv DIR PACKAGE...: (re)creates DIR unless it already holds every one of these packages. A
# superset will do, so that the plain set-up keeps a --dev environment as it is.
venv() {
  local dir=$1; shift
  if [ -x "$dir/bin/python" ] && [ -f "$dir/.phasor-packages" ]; then
    local have=" $(cat "$dir/.phasor-packages") " missing=0 p
    for p in "$@"; do
      case "$have" in *" $p "*) ;; *) missing=1 ;; esac
    done
    [ "$missing" = 0 ] && return
  fi
  echo "setup: creating $dir ($*)"
  rm -rf "$dir"
  "$PY" -m venv "$dir"
  "$dir/bin/pip" install --quiet --disable-pip-version-check "$@"
  echo "$*" > "$dir/.phasor-packages"
}

# The runtime's library: the onnxruntime wheel (with numpy, which it imports) is all the tools
# need from Python.
RUNTIME="onnxruntime==1.32.0 numpy==2.4.6"
# The test and training side. torch is the PhasorNet twin and phasor-train; its default wheel
# brings CUDA libraries and runs on CPU too. OpenCV gives the StereoSGBM baseline; onnxscript is
# torch.onnx's dynamo exporter, for graphs/phasornet/python/tools/torch_onnx_report.py. OpenVINO
# runs the standard-op export in tests/python/test_twin.py. scikit-image segments the photos the
# training scenes are made from, and it and scikit-learn carry some of those photos (and
# Middlebury's Motorcycle, a test pair). plyfile reads the point clouds in the tests. Ray runs
# the cluster batch job (examples/ray) in tests/python/test_ray.py, on a local cluster.
DEV="onnx==1.23.2 PyWavelets==1.9.0 pytest==9.2.0 pillow==12.0.0 torch==2.15.0 safetensors==0.8.0 \
tqdm==4.70.1 opencv-python-headless==5.1.0.95 onnxscript==0.7.2 openvino==2026.5.0 \
scikit-image==0.26.0 scikit-learn==1.9.1 plyfile==1.1.5 ray==2.61.0"

if [ "$dev" = 1 ]; then
  # shellcheck disable=SC2086 # the lists are words
  venv .venv $RUNTIME $DEV
  # The twin (graphs/phasornet/python) as an editable package: `import phasornet`, `phasor-train`.
  .venv/bin/pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation \
    -e graphs/phasornet/python
  # The oldest onnxruntime the plugin is claimed to support, for its test.
  venv .venv-ort120 onnxruntime==1.20.1 numpy==2.1.3 PyWavelets==1.8.0
  # The Python lint gate of scripts/test.sh, apart so that a ruff upgrade never rebuilds .venv.
  venv .venv-lint ruff==0.17.5
else
  # shellcheck disable=SC2086
  venv .venv $RUNTIME
fi

if ! ls .venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.* >/dev/null 2>&1; then
  echo "setup: the onnxruntime wheel in .venv has no libonnxruntime.so; remove .venv and run scripts/setup.sh again" >&2
  exit 1
fi

if [ "$dev" = 1 ]; then
  # The real stereo pairs the tests re-score the shipped checkpoints on (test data only), and
  # the chessboard pairs of the rectification tests.
  scripts/fetch_data.sh real
  # The browser test (tests/python/test_web.py): Debian's Chromium, and the page's npm packages
  # (onnxruntime-web, playwright-core) as package-lock.json pins them.
  if ! command -v chromium >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ]; then
      echo "setup: installing chromium (apt)"
      DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
    else
      echo "setup: chromium is missing and this is not root: tests/python/test_web.py will be skipped" >&2
    fi
  fi
  if [ ! -d examples/web/node_modules/playwright-core ] || [ examples/web/package-lock.json -nt examples/web/node_modules ]; then
    npm ci --prefix examples/web --no-audit --no-fund --loglevel=error
  fi
  cargo build --release --locked --workspace
else
  # phasor-export, phasor, and the plugin library for onnxruntime hosts
  cargo build --release --locked -p phasor-cli -p phasornet-ops-plugin
fi
echo "setup: done (binaries and libphasornet_ops.so in target/release)"
