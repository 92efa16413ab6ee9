#!/usr/bin/env bash
# The real-image benchmark: a model and OpenCV SGBM on the real pairs with ground truth, at
# full, half and third size; prints the table and writes it beside the model as
# MODEL.real.md and MODEL.real.json. Usage: scripts/real_benchmark.sh MODEL.onnx [--backend B]
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 1 ] || { echo "usage: scripts/real_benchmark.sh MODEL.onnx [--backend tract|ort|openvino]" >&2; exit 2; }
model=$1; shift
[ -f "$model" ] || { echo "real_benchmark: $model: no such file" >&2; exit 2; }
scripts/fetch_data.sh real
.venv/bin/python graphs/phasornet/python/tools/real_pairs.py score data/real --model "$model" \
  --json "${model%.onnx}.real.json" --markdown "${model%.onnx}.real.md" "$@"
