"""covtrack: region-covariance tracking (Tuzel, Porikli, Meer) from Python.

The tracking is the Rust library's (the same code and results as the ``covtrack`` CLI):

* ``Tracker(features="all", mode="improved", backend="cpu", *, color="rgb", origin=1, **settings)``
  with OpenCV's interface: ``init(frame, box)``, ``update(frame) -> (ok, box, confidence)``;
  frames are ``H x W x 3`` uint8 arrays (RGB, or ``color="bgr"`` for OpenCV's frames),
  boxes ``(x, y, w, h)``, 1-based as in OTB ground truth (``origin=0``: OpenCV's 0-based).
* ``track(path, **options) -> dict``: a whole sequence, the CLI's JSON report.
* ``metrics(gt, boxes) -> dict``: OTB metrics as ``covtrack eval`` computes them.
* ``features() -> list``: the feature catalogue.
* ``read_image(path) -> array``: an image decoded as the CLI decodes frames (RGB).
* ``covtrack.got10k``: a got10k ``Tracker`` (``CovTracker``) and its OTB experiment.

Bad frames, boxes and settings raise ``ValueError`` (``TypeError`` for a wrong type) with
the library's message; a file that cannot be read ``OSError``; tracking or GPU failures
``RuntimeError``.
"""

import numpy as _np

from ._covtrack import Tracker, __version__, _read_image, features, metrics, track

__all__ = ["Tracker", "track", "metrics", "features", "read_image", "__version__"]


def read_image(path):
    """The image at ``path`` as an ``H x W x 3`` uint8 RGB array, decoded by covtrack's
    decoder: the pixels the CLI tracks on (other decoders, e.g. PIL's or OpenCV's, may
    differ by a few grey levels in places, and then so may the boxes)."""
    data, h, w = _read_image(str(path))
    return _np.frombuffer(data, dtype=_np.uint8).reshape(h, w, 3)
