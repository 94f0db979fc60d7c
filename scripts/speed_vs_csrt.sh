#!/usr/bin/env bash
# Frames/s of the default tracker against OpenCV's CSRT, paired per sequence: for each
# round and sequence, `covtrack eval-all --repeat 2` (one pass, the faster of two runs)
# then `scripts/csrt_baseline.py --repeat 2` right after it, so both are warm and see the
# same minute of a machine whose speed drifts; prints
# each pair and its ratio, then the median ratio per sequence.
# Usage: PY=/path/to/python-with-cv2 scripts/speed_vs_csrt.sh [--rounds N] SEQ...
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-python3}
rounds=3
if [ "${1:-}" = "--rounds" ]; then rounds=$2; shift 2; fi
[ $# -gt 0 ] || { echo "usage: $0 [--rounds N] SEQ..." >&2; exit 2; }
"$PY" -c "import cv2" 2>/dev/null || { echo "$PY has no cv2: pip install opencv-contrib-python-headless (set PY)" >&2; exit 2; }
cargo build --release --quiet
out=$(mktemp)
for r in $(seq "$rounds"); do
  for s in "$@"; do
    n=$(basename "$s")
    a=$(./target/release/covtrack eval-all "$s" --repeat 2 | awk -v n="$n" '$1 == n {print $6}')
    b=$("$PY" scripts/csrt_baseline.py "$s" --repeat 2 | awk -v n="$n" '$1 == n {print $6}')
    echo "$n $a $b" | tee -a "$out" | awk '{printf "round '"$r"' %-12s covtrack %8.1f  CSRT %6.1f  ratio %5.1f\n", $1, $2, $3, $2 / $3}'
  done
done
echo "median ratio per sequence:"
sort -k1,1 "$out" | awk '{r[$1] = r[$1] " " $2 / $3} END {for (k in r) print k, r[k]}' | while read -r n rest; do
  echo "$n $(echo "$rest" | tr ' ' '\n' | sort -g | awk '{v[NR] = $1} END {printf "%.1f", (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2}')"
done | sort
rm -f "$out"
