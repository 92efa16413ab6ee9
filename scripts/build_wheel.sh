#!/usr/bin/env bash
# Builds the phasornet-ops wheel (custom_ops/python) around the release build's plugin:
#   scripts/build_wheel.sh [OUT_DIR]      # default target/wheels
# The package is copied to a staging folder with libphasornet_ops.so beside its __init__.py, so
# the source tree never holds the library. Needs `cargo build --release` and .venv (setuptools,
# wheel) from scripts/setup.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-target/wheels}"
lib=target/release/libphasornet_ops.so
[ -f "$lib" ] || { echo "build_wheel: $lib is missing: run cargo build --release first" >&2; exit 2; }
[ -x .venv/bin/python ] || { echo "build_wheel: .venv is missing: run scripts/setup.sh first" >&2; exit 2; }
stage="$(mktemp -d)"
trap 'rm -rf "$stage"' EXIT
cp -r custom_ops/python/. "$stage/"
rm -rf "$stage/build" "$stage"/*.egg-info
cp "$lib" "$stage/phasornet_ops/"
mkdir -p "$out"
.venv/bin/python -m pip wheel --quiet --disable-pip-version-check --no-deps --no-build-isolation \
  -w "$out" "$stage"
ls "$out"/phasornet_ops-*.whl
