"""covtrack in the got10k toolkit (``pip install got10k``, 0.1.3).

``CovTracker`` is a got10k ``Tracker``: got10k's experiments call ``init(image, box)`` and
``update(image) -> box`` with PIL images and OTB boxes (1-based ``x, y, w, h``, as read
from ``groundtruth_rect.txt``), which is covtrack's own convention.

``ExperimentOTB`` is got10k's OTB experiment (its ``run``, ``report``, ``show`` and the
success/precision computation unchanged) on the OTB sequences that are present under
``root_dir`` (or those named): got10k's own ``ExperimentOTB`` constructs its dataset with
``download=True``, which fetches the whole OTB set from the internet as soon as one of
its 100 sequences is missing. Here the dataset is got10k's ``OTB`` class built with
``download=False`` and restricted to the sequences asked for; a sequence got10k cuts to
part of its frames (David: frames 300-770) is taken whole when its copy is already cut
(as many frames as ground-truth lines, as in the shared datasets).

Command line (a got10k run on an OTB folder)::

    python -m covtrack.got10k ROOT [--sequences Crossing,Couple] [--result-dir results]
                                   [--report-dir reports] [--name covtrack] [TRACKER SETTINGS]
"""

import argparse
import glob
import io
import json
import os
import re

import numpy as np

try:
    from got10k.datasets import OTB as _OTB
    from got10k.experiments import ExperimentOTB as _ExperimentOTB
    from got10k.trackers import Tracker as _Tracker
except ImportError as e:  # pragma: no cover - depends on the environment
    raise ImportError("covtrack.got10k needs the got10k toolkit: pip install got10k") from e

from ._covtrack import Tracker

__all__ = ["CovTracker", "ExperimentOTB", "OTBPresent"]


class CovTracker(_Tracker):
    """got10k tracker running ``covtrack.Tracker`` (keyword arguments: its settings)."""

    def __init__(self, name="covtrack", **settings):
        super().__init__(name=name, is_deterministic=True)
        settings.setdefault("color", "rgb")
        settings.setdefault("origin", 1)
        self.settings = settings
        self.tracker = Tracker(**settings)

    def init(self, image, box):
        self.tracker.init(_rgb(image), [float(v) for v in box])

    def update(self, image):
        _ok, box, _confidence = self.tracker.update(_rgb(image))
        return np.array(box, dtype=float)


def _rgb(image):
    """A PIL image or array as something covtrack reads (PIL RGB images directly)."""
    mode = getattr(image, "mode", None)
    if mode is not None and mode != "RGB":
        image = image.convert("RGB")
    return image


class OTBPresent(_OTB):
    """got10k's OTB dataset of ``version``, limited to the sequences present under
    ``root_dir`` (or to ``sequences``), never downloading."""

    def __init__(self, root_dir, version=2015, sequences=None):
        self._wanted = list(sequences) if sequences is not None else None
        super().__init__(root_dir, version, download=False)
        # got10k globs groundtruth*.txt; keep OTB's names (groundtruth_rect.txt, and
        # groundtruth_rect.N.txt for a sequence with several targets), not copies such
        # as the shared datasets' groundtruth_rect_original.txt
        self.anno_files = [f for f in self.anno_files if re.match(r"groundtruth_rect(\.\d+)?\.txt$", os.path.basename(f))]
        self.seq_dirs = [os.path.dirname(f) for f in self.anno_files]
        self.seq_names = self._rename_seqs([os.path.basename(d) for d in self.seq_dirs])
        if self._wanted is not None:
            missing = [s for s in self._wanted if s not in self.seq_names]
            if missing:
                raise ValueError(
                    "sequences %s are not OTB-%s sequences with ground truth under %s"
                    % (", ".join(missing), version, root_dir)
                )
            keep = [i for i, s in enumerate(self.seq_names) if s in self._wanted]
            self.anno_files = [self.anno_files[i] for i in keep]
            self.seq_dirs = [self.seq_dirs[i] for i in keep]
            self.seq_names = [self.seq_names[i] for i in keep]
        if not self.seq_names:
            raise ValueError("no OTB-%s sequence under %s" % (version, root_dir))

    def __getitem__(self, index):
        try:
            return super().__getitem__(index)
        except AssertionError:
            # got10k cuts David to OTB frames 300-770 (and Football1, Freeman3, Freeman4,
            # Diving likewise); a copy already cut to those frames (the shared David) has
            # as many frames as ground-truth lines: take all of them
            name = index if isinstance(index, str) else self.seq_names[index]
            i = self.seq_names.index(name)
            files = sorted(glob.glob(os.path.join(self.seq_dirs[i], "img/*.jpg")))
            with open(self.anno_files[i]) as f:
                anno = np.loadtxt(io.StringIO(f.read().replace(",", " ")))
            if len(files) != len(anno) or anno.ndim != 2 or anno.shape[1] != 4:
                raise
            return files, anno

    def _check_integrity(self, root_dir, version):
        if not os.path.isdir(root_dir):
            raise ValueError("OTB folder %s does not exist" % root_dir)


class ExperimentOTB(_ExperimentOTB):
    """got10k's OTB experiment on the sequences present under ``root_dir`` (see the
    module's notes); ``run``, ``report`` and ``show`` are got10k's."""

    def __init__(self, root_dir, version=2015, result_dir="results", report_dir="reports", sequences=None):
        # got10k's __init__ is not called: it builds OTB(..., download=True). These are the
        # attributes it sets, with the same values.
        self.dataset = OTBPresent(root_dir, version, sequences)
        self.result_dir = os.path.join(result_dir, "OTB" + str(version))
        self.report_dir = os.path.join(report_dir, "OTB" + str(version))
        self.nbins_iou = 21
        self.nbins_ce = 51


def _setting(s):
    k, sep, v = s.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError("expected NAME=VALUE, got %r" % s)
    low = v.strip().lower()
    if low in ("true", "false"):
        return k, low == "true"
    try:
        return k, float(v)
    except ValueError:
        raise argparse.ArgumentTypeError("%s: %r is not a number" % (k, v))


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m covtrack.got10k", description=__doc__.split("\n\n")[0])
    p.add_argument("root", help="OTB folder (one sub-folder per sequence: img/ + groundtruth_rect.txt)")
    p.add_argument("--sequences", help="comma-separated names (default: every OTB sequence present)")
    p.add_argument("--version", default="2015", help="OTB version got10k lists sequences of (2013, 2015, tb50, tb100)")
    p.add_argument("--result-dir", default="results")
    p.add_argument("--report-dir", default="reports")
    p.add_argument("--name", default="covtrack", help="tracker name in got10k's results and report")
    p.add_argument("--features", default="all")
    p.add_argument("--mode", default="improved")
    p.add_argument("--backend", default="cpu")
    p.add_argument("--set", action="append", default=[], type=_setting, metavar="NAME=VALUE")
    a = p.parse_args(argv)
    version = int(a.version) if a.version.isdigit() else a.version
    seqs = a.sequences.split(",") if a.sequences else None
    e = ExperimentOTB(a.root, version, a.result_dir, a.report_dir, sequences=seqs)
    t = CovTracker(name=a.name, features=a.features, mode=a.mode, backend=a.backend, **dict(a.set))
    e.run(t)
    perf = e.report([t.name])
    overall = perf[t.name]["overall"]
    print(json.dumps({k: overall[k] for k in ("success_score", "precision_score", "success_rate", "speed_fps")}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
