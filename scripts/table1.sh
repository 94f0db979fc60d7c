#!/usr/bin/env bash
# Accuracy and throughput of the original work's Table 1 feature sets on every shared
# sequence: `bash scripts/table1.sh [DATASETS_DIR] [extra covtrack bench flags]`.
# Writes table1-out/NAME.json and prints one table per sequence.
set -euo pipefail
cd "$(dirname "$0")/.."
dir="${1:-../shared/datasets}"; shift || true
cargo build --release -q
mkdir -p table1-out
for s in "$dir"/*/; do
  [ -d "$s/img" ] || continue
  n=$(basename "$s")
  ./target/release/covtrack bench "$s" --repeat 1 --json "table1-out/$n.json" "$@"
done
