#!/usr/bin/env bash
# Fetches what training and the real-image benchmark use into data/ (git-ignored), from Debian's
# and PyPI's packages only, idempotently:
#   data/real/    the real stereo pairs with ground truth (Aloe, Motorcycle) at full, half and
#                 third size: TEST DATA ONLY (tools/real_pairs.py)
#   data/photos/  the photographs the training scenes are made from, split into train and held
#                 out (phasornet/training/photos.json)
# `scripts/fetch_data.sh real` fetches the pairs alone (scripts/setup.sh --dev does, for the tests).
set -euo pipefail
cd "$(dirname "$0")/.."
what=${1:-all}
case "$what" in all|real) ;; *) echo "usage: scripts/fetch_data.sh [all|real]" >&2; exit 2 ;; esac
# apt-get download needs the package lists, which a new machine may not have yet
if ! apt-cache show opencv-doc >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ]; then apt-get update -qq; else
    echo "fetch_data: apt has no package lists; run 'apt-get update' as root once" >&2; exit 1; fi
fi
# calib.txt and the chessboards came later than the pairs: an older fetch is redone
if [ ! -f data/real/pairs.json ] || [ ! -f data/real/full/motorcycle/calib.txt ] || [ ! -f data/real/chessboard/intrinsics.yml ]; then
  .venv/bin/python graphs/phasornet/python/tools/real_pairs.py fetch data/real
fi
if [ "$what" = all ] && [ ! -f data/photos/manifest.json ]; then
  .venv/bin/python -m phasornet.training.photos fetch data/photos
fi
