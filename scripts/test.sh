#!/usr/bin/env bash
# Runs every test: the Rust tests (tract and onnxruntime in-process), then the Python tests
# (onnx.checker, onnxruntime with the plugin, numpy and PyWavelets references). Every suite runs
# even when an earlier one fails; the exit status is non-zero if any failed.
set -uo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || { echo "test: .venv is missing; run scripts/setup.sh first" >&2; exit 1; }
set -e
cargo build --release --locked --workspace
# the benches are run by hand (cargo bench); building them here keeps them compiling
cargo build --release --locked --workspace --benches
set +e
failed=()
cargo test --release --locked --workspace --no-fail-fast || failed+=("cargo test")
.venv/bin/python -m pytest -q tests/python || failed+=("pytest")
if [ ${#failed[@]} -gt 0 ]; then
  echo "test: failed: ${failed[*]}" >&2
  exit 1
fi
