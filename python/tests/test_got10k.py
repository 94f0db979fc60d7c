"""got10k's OTB experiment runs covtrack (covtrack.got10k.CovTracker) on a shared
sequence, and its success and precision scores are covtrack's own metrics.

got10k computes the success curve as covtrack does (21 IoU thresholds 0, 0.05, ..., 1,
IoU > t, its mean the score) and the precision score as the fraction of frames with a
centre error (centre x + (w-1)/2) <= 20 px; its IoU adds 1e-16 (eps) to the union.
Two things differ from `covtrack track`: got10k writes the boxes with 3 decimals
(`%.3f`), and it decodes the JPEGs with PIL, whose pixels may differ from covtrack's
decoder by a few grey levels (Couple: 19% of the pixels, by at most 4), and then so may
the boxes. So:
* on the boxes got10k recorded, covtrack.metrics gives got10k's scores to 1e-9;
* against `covtrack.track` on the same sequence, the scores agree to 1/N (N frames) when
  both decoders give the same pixels (the boxes then equal to 0.0005), else to 0.02.
"""

import os

import numpy as np
import pytest

import covtrack
from conftest import missing, read_boxes, shared_sequence

SEQ = "Couple"  # 140 frames, 320x240


def got10k_or_skip():
    try:
        import got10k  # noqa: F401
    except ImportError:
        missing("the got10k toolkit (pip install got10k)")
    from covtrack import got10k as cg

    return cg


def test_got10k_experiment_gives_covtracks_metrics(tmp_path):
    cg = got10k_or_skip()
    seq = shared_sequence(SEQ)
    root = tmp_path / "otb"
    root.mkdir()
    os.symlink(seq, root / SEQ)
    e = cg.ExperimentOTB(str(root), version=2015, result_dir=str(tmp_path / "results"),
                         report_dir=str(tmp_path / "reports"))
    assert e.dataset.seq_names == [SEQ]
    t = cg.CovTracker()
    e.run(t)
    perf = e.report([t.name])[t.name]["seq_wise"][SEQ]

    gt = read_boxes(seq / "groundtruth_rect.txt")
    recorded = np.loadtxt(tmp_path / "results" / "OTB2015" / "covtrack" / ("%s.txt" % SEQ), delimiter=",")
    recorded[0] = gt[0]  # as got10k's report does
    mine = covtrack.metrics(gt, recorded)
    assert perf["success_score"] == pytest.approx(mine["success_auc"], abs=1e-9)
    assert perf["precision_score"] == pytest.approx(mine["precision_at_20"], abs=1e-9)

    r = covtrack.track(str(seq))
    m = r["metrics"]
    cli = np.array([[f["bbox"][k] for k in "xywh"] for f in r["per_frame"]])
    diff = float(np.abs(cli - recorded).max())
    print("got10k vs covtrack.track on %s: success %.4f vs %.4f, precision %.4f vs %.4f, max box diff %.4g px"
          % (SEQ, perf["success_score"], m["success_auc"], perf["precision_score"], m["precision_at_20"], diff))
    # same pixels: the boxes are equal but for got10k's 3 decimals, which can move a frame
    # across a threshold (1 frame in N); other pixels (PIL's decoder): other boxes
    tol = 1.0 / len(gt) if diff <= 5e-4 else 0.02
    assert perf["success_score"] == pytest.approx(m["success_auc"], abs=tol)
    assert perf["precision_score"] == pytest.approx(m["precision_at_20"], abs=tol)


def test_otb_present_names_what_is_missing(tmp_path):
    cg = got10k_or_skip()
    (tmp_path / "otb").mkdir()
    with pytest.raises(ValueError):
        cg.OTBPresent(str(tmp_path / "otb"), 2015, sequences=["Basketball"])
