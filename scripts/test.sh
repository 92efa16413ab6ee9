#!/usr/bin/env bash
# Runs every test: the lint gate (rustfmt, clippy with warnings denied, ruff check and format),
# the Rust tests (tract and onnxruntime in-process), then the Python tests (onnx.checker,
# onnxruntime with the plugin, numpy and PyWavelets references). Every suite runs even when an
# earlier one fails; the exit status is non-zero if any failed.
set -uo pipefail
cd "$(dirname "$0")/.."
for v in .venv .venv-ort120 .venv-lint; do
  [ -x $v/bin/python ] || { echo "test: $v is missing; run scripts/setup.sh --dev first" >&2; exit 1; }
done
set -e
cargo build --release --locked --workspace
set +e
failed=()
cargo fmt --all --check || failed+=("rustfmt")
# the release profile, as the build above: the dependencies' build scripts are shared. The
# benches are run by hand (cargo bench); clippy's --all-targets type-checks them, which keeps them
# compiling without a second optimised build of them
cargo clippy --release --locked --workspace --all-targets -- -D warnings || failed+=("clippy")
.venv-lint/bin/ruff check . || failed+=("ruff check")
.venv-lint/bin/ruff format --check . || failed+=("ruff format")
cargo test --release --locked --workspace --no-fail-fast || failed+=("cargo test")
.venv/bin/python -m pytest -q --durations=20 tests/python || failed+=("pytest")
if [ ${#failed[@]} -gt 0 ]; then
  echo "test: failed: ${failed[*]}" >&2
  exit 1
fi
