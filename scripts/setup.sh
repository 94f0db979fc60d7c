#!/usr/bin/env bash
# Installs what covtrack's tests and GPU path need on a Debian/Ubuntu machine:
# lavapipe (Mesa's software Vulkan) when no Vulkan driver is present, ffmpeg for video
# input, a font for plot labels, and python3's venv and pip for the Python package
# (python/). Safe to run again; uses sudo when not root.
set -euo pipefail
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
need=()
ls /usr/share/vulkan/icd.d/*.json >/dev/null 2>&1 || need+=(mesa-vulkan-drivers)
# video input and its tests (ffprobe counts a video's frames; it comes in the ffmpeg package)
{ command -v ffmpeg && command -v ffprobe; } >/dev/null 2>&1 || need+=(ffmpeg)
# text in the optimiser's plots (without it they are drawn without labels)
[ -e /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf ] || need+=(fonts-dejavu-core)
# the Python package's venv (.ci/run, README): venv and pip for the system python3
if command -v python3 >/dev/null 2>&1; then
  python3 -c "import ensurepip, venv" >/dev/null 2>&1 || need+=(python3-venv)
  python3 -m pip --version >/dev/null 2>&1 || need+=(python3-pip)
else
  need+=(python3 python3-venv python3-pip)
fi
if [ ${#need[@]} -gt 0 ]; then
  if command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing ${need[*]}"
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get update -qq
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}"
  else
    echo "setup: please install: ${need[*]} (no apt-get here)" >&2
  fi
fi
command -v cargo >/dev/null 2>&1 || { echo "setup: cargo not found: install Rust from https://rustup.rs" >&2; exit 1; }
