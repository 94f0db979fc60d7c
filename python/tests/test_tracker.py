"""covtrack.Tracker and covtrack.track against the CLI, on testdata/Crossing."""

import subprocess

import numpy as np
import pytest

import covtrack
from conftest import CROSSING, cli_binary, frame_files, read_boxes

FRAMES = 40  # of Crossing's 120: enough for the comparison, cheap in the test profile


def first_box():
    return read_boxes(CROSSING / "groundtruth_rect.txt")[0]


def loop(tracker, frames, box):
    """The OpenCV-style loop: init on the first frame, update on the rest."""
    tracker.init(frames[0], box)
    boxes = [tuple(float(v) for v in box)]
    for f in frames[1:]:
        ok, b, conf = tracker.update(f)
        assert isinstance(ok, bool) and 0.0 < conf <= 1.0
        boxes.append(b)
    return boxes


@pytest.fixture(scope="module")
def frames():
    return [covtrack.read_image(p) for p in frame_files(CROSSING)[:FRAMES]]


@pytest.fixture(scope="module")
def report():
    return covtrack.track(str(CROSSING), frames=FRAMES)


def report_boxes(r):
    return [(f["bbox"]["x"], f["bbox"]["y"], f["bbox"]["w"], f["bbox"]["h"]) for f in r["per_frame"]]


def test_tracker_loop_gives_the_cli_boxes(tmp_path, frames, report):
    out = tmp_path / "boxes.txt"
    subprocess.run(
        [cli_binary(), "track", str(CROSSING), "--frames", str(FRAMES), "--out", str(out)],
        check=True,
        capture_output=True,
    )
    cli = read_boxes(out)
    assert len(cli) == FRAMES
    # the first line is the tracker's initial box (the first ground-truth box)
    assert loop(covtrack.Tracker(), frames, first_box())[1:] == cli[1:]
    assert report_boxes(report) == cli


def test_track_report_is_the_cli_json(report):
    assert report["frames"] == FRAMES and report["complete"]
    assert report["config"]["mode"] == "improved" and report["features"]
    m = report["metrics"]
    gt = read_boxes(CROSSING / "groundtruth_rect.txt")[:FRAMES]
    assert covtrack.metrics(gt, report_boxes(report)) == m


def test_bgr_frames_track_as_rgb(frames):
    rgb = loop(covtrack.Tracker(), frames[:10], first_box())
    bgr = loop(covtrack.Tracker(color="bgr"), [f[:, :, ::-1].copy() for f in frames[:10]], first_box())
    assert bgr == rgb
    # a strided view (not C-contiguous) is read as well as a copy
    view = loop(covtrack.Tracker(color="bgr"), [f[:, :, ::-1] for f in frames[:10]], first_box())
    assert view == rgb


def test_pil_images_and_origin_0(frames):
    PIL = pytest.importorskip("PIL.Image")
    a = loop(covtrack.Tracker(), frames[:6], first_box())
    b = loop(covtrack.Tracker(), [PIL.fromarray(np.asarray(f)) for f in frames[:6]], first_box())
    assert a == b
    x, y, w, h = first_box()
    c = loop(covtrack.Tracker(origin=0), frames[:6], (x - 1, y - 1, w, h))
    assert [(bx + 1, by + 1, bw, bh) for bx, by, bw, bh in c] == a


def test_settings_reach_the_tracker():
    t = covtrack.Tracker(features="R,G,B,X,Y", mode="improved", parts=False, scale_steps=5)
    cfg = t.config
    assert cfg["features"] == "R,G,B,X,Y" or "R" in str(cfg["features"])
    assert cfg["improved"]["parts"] is False and cfg["improved"]["scale_steps"] == 5
    o = covtrack.Tracker(mode="original", scales=[0.9, 1.0, 1.1], predict="none")
    assert o.config["mode"] == "original" and o.config["scales"] == [0.9, 1.0, 1.1]


def test_deterministic(frames):
    assert loop(covtrack.Tracker(), frames[:8], first_box()) == loop(covtrack.Tracker(), frames[:8], first_box())


def test_features_lists_the_catalogue():
    fs = covtrack.features()
    names = [f["name"] for f in fs]
    assert [f["bit"] for f in fs] == list(range(len(fs)))
    for n in ["R", "G", "B", "X", "Y", "Ix", "Iy", "Ixx", "Iyy", "Mag", "Dir"]:
        assert n in names
    assert all(f["description"] for f in fs)
    out = subprocess.run([cli_binary(), "features"], check=True, capture_output=True, text=True).stdout
    rows = [line.split()[:2] for line in out.splitlines()[1:] if line.strip()]
    assert [(int(b), n) for b, n in rows] == [(f["bit"], f["name"]) for f in fs]
