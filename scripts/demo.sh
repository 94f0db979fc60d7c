#!/usr/bin/env bash
# Sets up, builds, and tracks the pedestrian in testdata/Crossing; writes boxes, a JSON
# report and overlay frames to demo-out/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
cargo build --release
mkdir -p demo-out
./target/release/covtrack track testdata/Crossing --backend auto \
  --out demo-out/boxes.txt --json demo-out/report.json --overlay demo-out/overlay
echo "demo: boxes in demo-out/boxes.txt, report in demo-out/report.json, frames in demo-out/overlay/"
