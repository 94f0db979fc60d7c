#!/usr/bin/env bash
# Per-sequence table of the tracker on every shared sequence (release build), then the means
# per attribute (eval/attributes.tsv) and per half of the fixed split (eval/split.tsv).
# Usage: scripts/eval_tracker.sh [eval-all options...], e.g. --mode original, --sre, --tre 3,
# --json out.json
set -euo pipefail
cd "$(dirname "$0")/.."
D=${COVTRACK_DATASETS:-../shared/datasets}
cargo build --release --quiet
./target/release/covtrack eval-all --all "$D" --attributes eval/attributes.tsv --split eval/split.tsv "$@"
