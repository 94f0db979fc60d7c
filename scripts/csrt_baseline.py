#!/usr/bin/env python3
"""OpenCV CSRT on OTB-layout sequences: the baseline the improved tracker is judged by.

One-pass evaluation from frame 1 (initialised with its ground truth), OTB conventions
as `covtrack eval-all` computes them (src/metrics.rs): centre x + (w-1)/2, precision
at 20 px, success AUC over IoU thresholds 0, 0.05, ..., 1 (fraction with IoU > t),
TrackingNet's normalised precision (Pnorm, thresholds 0, 0.01, ..., 0.5),
unlabelled frames (zeros / NaN) skipped. Frames are decoded before the clock starts;
frames/s times `tracker.update` only, as eval-all times only the tracker.

    python3 -m venv /tmp/cv && /tmp/cv/bin/pip install opencv-contrib-python-headless
    /tmp/cv/bin/python scripts/csrt_baseline.py ../shared/datasets/{Crossing,Tiger1} [--threads 1] [--repeat N] [--json out.json] [--boxes DIR]

Prints one row per sequence and the mean AUC / P@20 / Pnorm / median frames/s, in the layout of
eval-all, so the two tables can be read side by side. `--boxes DIR` writes each sequence's boxes
to DIR/SEQ.txt (one x,y,w,h line per frame, 0,0,0,0 where CSRT lost the target), the layout
`covtrack report` reads (`--json DIR/csrt.json` beside them gives it the frames/s).
"""
import argparse
import json
import math
import os
import re
import sys
import time

import cv2


def read_gt(path):
    boxes = []
    with open(path) as f:
        for ln, line in enumerate(f, 1):
            t = line.strip()
            if not t:
                continue
            vals = [v for v in re.split(r"[,\t ;]+", t) if v]
            if len(vals) != 4:
                sys.exit(f"{path}:{ln}: expected 4 values x,y,w,h, found {len(vals)}")
            v = [float(x) for x in vals]
            boxes.append(None if any(math.isnan(x) for x in v) or v[2] <= 0 or v[3] <= 0 else v)
    return boxes


def frames_of(seq):
    d = os.path.join(seq, "img") if os.path.isdir(os.path.join(seq, "img")) else seq
    names = sorted(n for n in os.listdir(d) if n.lower().endswith((".jpg", ".jpeg", ".png", ".bmp")))
    return [os.path.join(d, n) for n in names]


def iou(a, b):
    iw = max(0.0, min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]))
    inter = iw * ih
    uni = a[2] * a[3] + b[2] * b[3] - inter
    return inter / uni if uni > 0 else 0.0


def centre_error(a, b):
    return math.hypot(a[0] + (a[2] - 1) / 2 - b[0] - (b[2] - 1) / 2, a[1] + (a[3] - 1) / 2 - b[1] - (b[3] - 1) / 2)


def norm_centre_error(a, g):
    # TrackingNet: the centre error divided per axis by the ground-truth box's width / height
    dx = (a[0] + (a[2] - 1) / 2 - g[0] - (g[2] - 1) / 2) / g[2]
    dy = (a[1] + (a[3] - 1) / 2 - g[1] - (g[3] - 1) / 2) / g[3]
    return math.hypot(dx, dy)


def evaluate(results, gt):
    errs, ious, norm = [], [], []
    for r, g in zip(results, gt):
        if g is None:
            continue
        if r is None or r[2] <= 0 or r[3] <= 0:
            errs.append(math.inf)
            ious.append(0.0)
            norm.append(math.inf)
        else:
            errs.append(centre_error(r, g))
            ious.append(iou(r, g))
            norm.append(norm_centre_error(r, g))
    n = len(errs)
    p20 = sum(e <= 20 for e in errs) / n
    auc = sum(sum(v > t / 20 for v in ious) / n for t in range(21)) / 21
    pnorm = sum(sum(d <= t / 100 for d in norm) / n for t in range(51)) / 51
    return auc, p20, pnorm


def track(seq, repeat=1):
    paths = frames_of(seq)
    gt = read_gt(os.path.join(seq, "groundtruth_rect.txt"))
    if len(gt) != len(paths):
        sys.exit(f"{seq}: {len(gt)} ground-truth lines for {len(paths)} frames")
    imgs = []
    for p in paths:
        im = cv2.imread(p, cv2.IMREAD_COLOR)
        if im is None:
            sys.exit(f"{p}: cannot decode frame")
        imgs.append(im)
    init = gt[0]
    if init is None:
        sys.exit(f"{seq}: frame 1 is not labelled")
    best = None
    for _ in range(max(1, repeat)):
        tr = cv2.TrackerCSRT.create()
        tr.init(imgs[0], tuple(int(round(v)) for v in init))
        results = [init]
        secs = 0.0
        for im in imgs[1:]:
            t = time.perf_counter()
            ok, b = tr.update(im)
            secs += time.perf_counter() - t
            results.append([float(v) for v in b] if ok else None)
        if best is None or secs < best[1]:
            best = (results, secs)
    results, secs = best
    auc, p20, pnorm = evaluate(results, gt)
    return results, {"sequence": os.path.basename(os.path.normpath(seq)), "frames": len(imgs), "success_auc": auc,
            "precision_at_20": p20, "norm_precision": pnorm, "fps": (len(imgs) - 1) / secs}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("seqs", nargs="+")
    ap.add_argument("--threads", type=int, default=1, help="OpenCV threads (default 1, as the issue's figures)")
    ap.add_argument("--repeat", type=int, default=1, help="runs per sequence, the fastest reported (as eval-all --repeat)")
    ap.add_argument("--json")
    ap.add_argument("--boxes", help="write DIR/SEQ.txt, one x,y,w,h line per frame")
    a = ap.parse_args()
    cv2.setNumThreads(a.threads)
    print(f"OpenCV {cv2.__version__} CSRT, {cv2.getNumThreads()} thread(s)")
    print(f"{'sequence':<12} {'frames':>6} {'AUC':>7} {'P@20':>7} {'Pnorm':>7} {'frames/s':>9}")
    rows = []
    for s in a.seqs:
        boxes, r = track(s, a.repeat)
        rows.append(r)
        if a.boxes:
            os.makedirs(a.boxes, exist_ok=True)
            with open(os.path.join(a.boxes, r["sequence"] + ".txt"), "w") as f:
                for b in boxes:
                    f.write(",".join(f"{v:g}" for v in (b if b is not None else [0, 0, 0, 0])) + "\n")
        print(f"{r['sequence']:<12} {r['frames']:>6} {r['success_auc']:>7.3f} {r['precision_at_20']:>7.3f} {r['norm_precision']:>7.3f} {r['fps']:>9.1f}", flush=True)
    n = len(rows)
    fps = sorted(r["fps"] for r in rows)
    med = fps[n // 2] if n % 2 else (fps[n // 2 - 1] + fps[n // 2]) / 2
    mean_auc = sum(r["success_auc"] for r in rows) / n
    mean_p20 = sum(r["precision_at_20"] for r in rows) / n
    mean_pnorm = sum(r["norm_precision"] for r in rows) / n
    print(f"{'MEAN':<12} {'':>6} {mean_auc:>7.3f} {mean_p20:>7.3f} {mean_pnorm:>7.3f} {med:>9.1f}  (means; median frames/s)")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"tracker": "CSRT", "opencv": cv2.__version__, "threads": cv2.getNumThreads(), "rows": rows,
                       "mean_success_auc": mean_auc, "mean_precision_at_20": mean_p20,
                       "mean_norm_precision": mean_pnorm, "median_fps": med}, f, indent=2)


if __name__ == "__main__":
    main()
