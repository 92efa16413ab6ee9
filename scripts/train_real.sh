#!/usr/bin/env bash
# The real-scenes recipe (docs/training.md): fine-tunes a shipped procedural checkpoint on scenes
# made from the training photos, with procedural scenes kept in the mix, EHR + 10 x the
# cost-volume CE, camera effects on 80% of the right views. The same command on a CPU or a GPU;
# run it again to resume exactly (split a run across sittings with --until STEP).
#   scripts/train_real.sh lite|default OUT [--device cuda] [--until STEP] [other phasor-train flags]
# `default OUT --until 1100 --config PAPER.json` is the third stage of phasornet-real-v1
# (default-real-v1), where PAPER.json holds {"d_init_window": 0}: the variant of that day, before
# the variants took the shipped window of 8. `lite OUT --config PAPER.json` is the recipe of the
# run lite-real-v1, which was not shipped. The later stages and the averages that shipped are in
# docs/training.md.
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 2 ] || { echo "usage: scripts/train_real.sh lite|default OUT [phasor-train flags]" >&2; exit 2; }
variant=$1 out=$2; shift 2
# lite: its own rate, procedural scenes a third of the mix; default: half the rate and half the
# scenes procedural (a source listed twice is drawn twice as often)
case "$variant" in
  lite) init=graphs/phasornet/weights/phasornet-lite-procedural-v1.safetensors; steps=900
    recipe=(--data photo-layered:data/photos,photo-warp:data/photos,procedural --seed 11) ;;
  default) init=graphs/phasornet/weights/phasornet-procedural-v1.safetensors; steps=1200
    recipe=(--lr 1e-4 --data photo-layered:data/photos,photo-warp:data/photos,procedural,procedural --seed 12) ;;
  *) echo "train_real: variant $variant: lite or default" >&2; exit 2 ;;
esac
scripts/fetch_data.sh
# bf16 and channels-last pay on CPUs with AMX or AVX512-BF16 and on GPUs (tools/train_speed.py)
fast=()
if grep -qE 'amx_bf16|avx512_bf16' /proc/cpuinfo || [[ " $* " == *" --device cuda"* ]]; then
  fast=(--bf16 --channels-last)
fi
exec .venv/bin/phasor-train "$out" --variant "$variant" --stage 1 --cost-volume-loss 10 --init "$init" \
  --steps "$steps" --batch 4 --crop 128x320 "${recipe[@]}" --photo-max-disp 160 \
  --camera-effects 0.8 --checkpoint-every 25 "${fast[@]}" "$@"
