#!/usr/bin/env bash
# Mutation testing of one crate, in two tiers (docs/architecture.md, "Mutation testing"):
#   1. every mutant against the crate's own tests: a few seconds each;
#   2. the survivors against the tests of the crates built on it (the cross-runtime tests in
#      phasor-tests, the CLI tests): about half a minute each.
# Tier 2 iterates over tier 1, so mutants.out/CRATE/mutants.out/missed.txt is what the whole
# cargo suite misses. The pytest suites (PyWavelets, the PyTorch twin, the shipped checkpoints'
# scores) do not run here.
#
# Usage: scripts/mutants.sh CRATE [cargo-mutants arguments: --in-diff FILE, --shard K/N, --file F]
#        scripts/mutants.sh geometry|cli|training [scripts/mutants.py arguments: --sample N, --in-diff REV]
# The second form runs scripts/mutants.py, this project's own driver over the same patch kinds,
# with each area's tiers of tests: the crate's, the CLI's, then the pytest files that run them.
# Needs cargo-mutants and cargo-nextest (`cargo install cargo-mutants cargo-nextest`) and the
# release build of scripts/setup.sh --dev. The mutants are written into this checkout one at a time
# (--in-place): do not edit or build here while it runs.
set -uo pipefail
cd "$(dirname "$0")/.."
crate=${1:-}
case "$crate" in
  geometry | cli | training)
    shift
    exec .venv/bin/python scripts/mutants.py "$crate" "$@"
    ;;
  phasor-geometry) dependents=phasor-geometry,phasor-cli ;;
  phasor-cli) dependents=phasor-cli ;;
  phasor-ops) dependents=phasor-ops,phasor-tests,phasornet ;;
  phasornet) dependents=phasornet,phasor-tests,phasor-cli ;;
  phasor-eval) dependents=phasor-eval,phasor-cli ;;
  phasor-graph) dependents=phasor-graph,phasor-tests,phasornet ;;
  phasor-io) dependents=phasor-io,phasor-tests,phasornet,phasor-eval ;;
  *)
    echo "usage: scripts/mutants.sh phasor-ops|phasornet|phasor-eval|phasor-graph|phasor-io|phasor-geometry|phasor-cli [cargo-mutants arguments]" >&2
    echo "       scripts/mutants.sh geometry|cli|training [scripts/mutants.py arguments]" >&2
    exit 2
    ;;
esac
shift
command -v cargo-mutants >/dev/null && command -v cargo-nextest >/dev/null || {
  echo "mutants: needs cargo-mutants and cargo-nextest: cargo install cargo-mutants cargo-nextest" >&2
  exit 2
}
out=mutants.out/$crate
mkdir -p "$out"
# Incremental builds and many codegen units for the mutated crate only: a mutant then rebuilds in
# 2-15 s instead of 25-60 s, and the dependencies' release artifacts are reused as they are.
export CARGO_INCREMENTAL=1
common=(--in-place -p "$crate" --baseline skip --build-timeout 600
  "-C=--config=profile.release.package.$crate.codegen-units=256" -o "$out" "$@")
# Tier 2 leaves out the three tests that take over 10 s each (the two forms of the whole network
# in tract and onnxruntime, 66 s; OpenVINO, 20 s; the benchmark, 10 s): they compare runtimes and
# forms with each other, and a mutant only they catch counts as missed.
slow='test(=custom_and_standard_forms_agree_in_tract_and_onnxruntime) | test(=openvino_runs_the_standard_export_and_refuses_the_custom_one) | test(=bench_reports_latency_memory_and_the_op_breakdown_per_backend)'

echo "mutants: tier 1, $crate's own tests" >&2
cargo mutants "${common[@]}" --test-package "$crate" --timeout 60
echo "mutants: tier 2, the survivors against $dependents" >&2
cargo mutants "${common[@]}" --iterate --test-tool nextest --test-package "$dependents" \
  --timeout 300 -- -E "not ($slow)"
status=$?
echo "mutants: the survivors are in $out/mutants.out/missed.txt" >&2
exit $status
