#!/usr/bin/env bash
# A headless Chromium screenshot of a `covtrack report` page, failing on any console error.
#   bash scripts/report-screenshot.sh REPORT.html OUT.png [WIDTHxHEIGHT]   (default 1400x2000)
# Needs /usr/bin/chromium (apt-get install -y chromium). Runs offline: no network, no sync,
# no first-run pages, a throw-away profile.
set -euo pipefail
[ $# -ge 2 ] || { echo "usage: $0 REPORT.html OUT.png [WIDTHxHEIGHT]" >&2; exit 2; }
html=$(realpath "$1")
out=$(realpath -m "$2")
size=${3:-1400x2000}
chromium=${CHROMIUM:-/usr/bin/chromium}
[ -f "$html" ] || { echo "error: $1: no such file" >&2; exit 1; }
[ -x "$chromium" ] || { echo "error: $chromium not found (apt-get install -y chromium)" >&2; exit 1; }
profile=$(mktemp -d)
log=$(mktemp)
trap 'rm -rf "$profile" "$log"' EXIT
sandbox=()
[ "$(id -u)" = 0 ] && sandbox=(--no-sandbox)
timeout 120 "$chromium" --headless "${sandbox[@]}" --disable-gpu --disable-background-networking \
  --disable-component-update --disable-sync --no-first-run --no-default-browser-check \
  --hide-scrollbars --user-data-dir="$profile" --enable-logging=stderr --v=0 \
  --screenshot="$out" --window-size="${size/x/,}" "file://$html" >"$log" 2>&1 || {
  cat "$log" >&2
  echo "error: chromium failed on $html" >&2
  exit 1
}
if grep -E "Uncaught|ERROR:CONSOLE|CONSOLE\([0-9]+\).*(Error|error)" "$log" >&2; then
  echo "error: console errors in $html (above)" >&2
  exit 1
fi
[ -s "$out" ] || { cat "$log" >&2; echo "error: no screenshot written to $out" >&2; exit 1; }
echo "wrote $out"
