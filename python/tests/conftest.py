"""Shared helpers of the Python tests: where the repository, its test data, the shared
datasets and the CLI binary are, and the skip rule of the Rust tests (a missing dataset
or tool skips with a printed note, and fails under CI=true)."""

import os
import shutil
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
CROSSING = REPO / "testdata" / "Crossing"


def datasets_dir():
    return Path(os.environ.get("COVTRACK_DATASETS", REPO.parent / "shared" / "datasets"))


def missing(what):
    """Skip (or fail under CI=true) for something the test needs and cannot find."""
    msg = "%s missing" % what
    if os.environ.get("CI") == "true":
        pytest.fail(msg + " (CI=true: required)")
    print("note: skipping: " + msg, file=sys.stderr)
    pytest.skip(msg)


def shared_sequence(name):
    p = datasets_dir() / name
    if not (p / "groundtruth_rect.txt").is_file():
        missing("shared dataset %s (looked in %s; set COVTRACK_DATASETS)" % (name, p))
    return p


def cli_binary():
    """The `covtrack` binary: $COVTRACK_BIN, else the one `cargo test` / `cargo build` left
    in the target folder ($CARGO_TARGET_DIR or target/), else on PATH."""
    env = os.environ.get("COVTRACK_BIN")
    if env:
        return env
    target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    for prof in ("debug", "release"):
        b = target / prof / "covtrack"
        if b.is_file():
            return str(b)
    b = shutil.which("covtrack")
    if b:
        return b
    missing("the covtrack CLI binary (build it with cargo build, or set COVTRACK_BIN)")


def read_boxes(path):
    out = []
    for line in Path(path).read_text().splitlines():
        if line.strip():
            out.append(tuple(float(v) for v in line.replace(" ", ",").split(",") if v))
    return out


def frame_files(seq):
    return sorted((Path(seq) / "img").glob("*.jpg"))
