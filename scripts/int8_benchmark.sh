#!/usr/bin/env bash
# int8 against float, on one export: quantizes it (tools/quantize_int8.py, calibrated on the first
# 8 held-out-photo scenes), then scores both on the real pairs (with SGBM, scripts/real_benchmark.sh),
# on the other held-out-photo scenes, and times both in onnxruntime at 384x1248 with 2 threads.
# Stop training first: the timings share the CPU.
#   scripts/int8_benchmark.sh MODEL.onnx OUTDIR [quantize_int8.py options, e.g. --activations uint8]
# A custom-op export is quantized with the plugin (target/release/libphasornet_ops.so).
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 2 ] || { echo "usage: scripts/int8_benchmark.sh MODEL.onnx OUTDIR [quantize_int8.py options]" >&2; exit 2; }
model=$1 out=$2; shift 2
[ -f "$model" ] || { echo "int8_benchmark: $model: no such file" >&2; exit 2; }
[ -d data/val-photo ] || { echo "int8_benchmark: data/val-photo missing: run scripts/fetch_data.sh" >&2; exit 2; }
calibration_scenes=8
mkdir -p "$out"
name=$(basename "${model%.onnx}")
cp "$model" "$out/$name.onnx"
.venv/bin/python graphs/phasornet/python/tools/quantize_int8.py "$model" "$out/$name-int8.onnx" \
  --calibration data/val-photo --scenes "$calibration_scenes" --plugin target/release/libphasornet_ops.so "$@"
# the scenes the calibration did not see
rm -rf "$out/held-out" && mkdir "$out/held-out"
for s in $(ls data/val-photo | grep '^scene_' | sort | tail -n +$((calibration_scenes + 1))); do
  ln -s "$(realpath data/val-photo/$s)" "$out/held-out/$s"
done
for m in "$name" "$name-int8"; do
  scripts/real_benchmark.sh "$out/$m.onnx"
  target/release/phasor eval --model "$out/$m.onnx" --dataset middlebury --root "$out/held-out" \
    --threads 2 --json "$out/$m.held-out.json" | tail -2
  target/release/phasor bench --model "$out/$m.onnx" --backend ort --threads 2 --runs 3 \
    --no-profile --json "$out/$m.bench.json" | grep -E "host|median|reference|throughput"
done
