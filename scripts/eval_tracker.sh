#!/usr/bin/env bash
# Per-sequence table of the tracker on the eight shared sequences (release build).
# Usage: scripts/eval_tracker.sh [covtrack track options...], e.g. --mode original
set -euo pipefail
cd "$(dirname "$0")/.."
D=${COVTRACK_DATASETS:-../shared/datasets}
cargo build --release --quiet
./target/release/covtrack eval-all "$D"/{Crossing,Couple,Tiger1,Girl,Woman,Dog1,Subway,vot15_bag} "$@"
