#!/usr/bin/env bash
# The Python package's tests (.ci/run runs this after `cargo test`): a venv (.venv-ci/,
# git-ignored; VENV=DIR for another) with the test dependencies, the extension built with
# `cargo build --profile test` into the target folder `cargo test` filled (its covtrack
# library and dependencies are reused: no `Compiling covtrack` line), then pytest on
# python/tests. Needs python3 with venv and pip (scripts/setup.sh installs them) and PyPI.
#
# Not `maturin develop --profile test`: maturin builds with `cargo rustc --profile test`,
# which compiles the crate as a test harness (an executable Python cannot load). The
# package is put on the venv's path as maturin develop would: a .pth file naming a folder
# that links python/covtrack/*.py and the built module (nothing is written into python/).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv-ci}
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
py="$(cd "$VENV" && pwd)/bin/python"
"$py" -m pip install -q --disable-pip-version-check numpy pytest "got10k==0.1.3" six
PYO3_PYTHON="$py" cargo build --profile test -p covtrack-py
target="$(cd "${CARGO_TARGET_DIR:-target}" && pwd)"
stage="$(cd "$VENV" && pwd)/covtrack-dev"
rm -rf "$stage" && mkdir -p "$stage/covtrack"
for f in python/covtrack/*.py; do ln -s "$PWD/$f" "$stage/covtrack/"; done
ln -s "$target/debug/lib_covtrack.so" "$stage/covtrack/_covtrack.abi3.so"
echo "$stage" > "$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')/covtrack-dev.pth"
# the CLI binary `cargo test` built, for the tests comparing with it
export COVTRACK_BIN="${COVTRACK_BIN:-$target/debug/covtrack}"
MPLBACKEND=Agg "$py" -m pytest -q python/tests
