"""Bad frames, boxes and settings raise Python exceptions carrying the library's message."""

import numpy as np
import pytest

import covtrack
from conftest import CROSSING


def frame(h=240, w=360):
    return np.zeros((h, w, 3), np.uint8) + np.arange(w, dtype=np.uint8)[None, :, None]


BOX = (100, 80, 40, 60)


@pytest.mark.parametrize(
    "bad, msg",
    [
        (np.zeros((240, 360, 3), np.float32), "dtype float32"),
        (np.zeros((240, 360), np.uint8), "shape [240, 360]"),
        (np.zeros((240, 360, 4), np.uint8), "shape [240, 360, 4]"),
        (np.zeros((0, 360, 3), np.uint8), "empty image"),
    ],
)
def test_bad_frames_raise_value_error(bad, msg):
    t = covtrack.Tracker()
    with pytest.raises(ValueError, match=msg.replace("[", r"\[").replace("]", r"\]")):
        t.init(bad, BOX)
    t.init(frame(), BOX)
    with pytest.raises(ValueError):
        t.update(bad)


def test_not_an_array_raises_type_error():
    with pytest.raises(TypeError, match="numpy array"):
        covtrack.Tracker().init([[1, 2, 3]], BOX)


def test_frame_of_another_size_raises():
    t = covtrack.Tracker()
    t.init(frame(), BOX)
    with pytest.raises(ValueError, match="360x240"):
        t.update(frame(200, 300))


@pytest.mark.parametrize(
    "box, exc, msg",
    [
        ((float("nan"), 80, 40, 60), ValueError, "not finite"),
        ((100, 80, float("inf"), 60), ValueError, "not finite"),
        ((100, 80, 0, 60), ValueError, "positive"),
        ((100, 80, 40, -5), ValueError, "positive"),
        ((1000, 80, 40, 60), ValueError, "outside the 360x240 image"),
        ((100, 80, 40), ValueError, "four numbers"),
        ("100,80,40,60", TypeError, "four numbers"),
    ],
)
def test_bad_boxes_raise(box, exc, msg):
    with pytest.raises(exc, match=msg):
        covtrack.Tracker().init(frame(), box)


def test_update_before_init_raises():
    with pytest.raises(RuntimeError, match="before init"):
        covtrack.Tracker().update(frame())


@pytest.mark.parametrize(
    "kw, msg",
    [
        ({"mode": "fast"}, "unknown mode 'fast'"),
        ({"backend": "tpu"}, "unknown backend 'tpu'"),
        ({"features": "R,Q"}, "Q"),
        ({"no_such_setting": 1}, "no_such_setting"),
        ({"scale_ratio": 0.9}, "0.9"),
        ({"color": "hsv"}, "color 'hsv'"),
        ({"predict": "poly2"}, "--predict applies to --mode original only"),
    ],
)
def test_bad_settings_raise_value_error(kw, msg):
    with pytest.raises(ValueError, match=msg):
        covtrack.Tracker(**kw)


def test_track_errors():
    with pytest.raises((ValueError, OSError), match="no_such_sequence"):
        covtrack.track(str(CROSSING.parent / "no_such_sequence"))
    with pytest.raises(ValueError, match="outside"):
        covtrack.track(str(CROSSING), init=(5000, 5000, 10, 10), frames=3)


def test_metrics():
    gt = [(10, 10, 20, 20), (12, 10, 20, 20), (0, 0, 0, 0), None]
    m = covtrack.metrics(gt, gt)
    assert m["frames"] == 2 and m["success_auc"] == pytest.approx(20 / 21) and m["precision_at_20"] == 1.0
    m = covtrack.metrics(np.array([(10, 10, 20, 20)] * 2), [None, (10, 10, 20, 20)])
    assert m["frames"] == 2 and m["precision_at_20"] == 0.5
    with pytest.raises(ValueError, match="2 result boxes for 3"):
        covtrack.metrics(gt[:3], gt[:2])
    with pytest.raises(ValueError, match="non-positive size"):
        covtrack.metrics([(1, 1, -3, 4)], [(1, 1, 3, 4)])
    assert covtrack.metrics(str(CROSSING / "groundtruth_rect.txt"), [None] * 120)["precision_at_20"] == 0.0
