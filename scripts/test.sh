#!/usr/bin/env bash
# Runs every test: the Rust tests (tract and onnxruntime in-process), then the Python tests
# (onnx.checker, onnxruntime with the plugin, numpy and PyWavelets references).
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || { echo "test: .venv is missing; run scripts/setup.sh first" >&2; exit 1; }
cargo build --release --locked --workspace
# the benches are run by hand (cargo bench); building them here keeps them compiling
cargo build --release --locked --workspace --benches
cargo test --release --locked --workspace
.venv/bin/python -m pytest -q tests/python
