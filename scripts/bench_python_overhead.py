"""Per-frame overhead of the Python binding: covtrack.Tracker.update against the Rust
tracker's own time for the same frame.

    python scripts/bench_python_overhead.py [SEQ] [--frames N] [--repeat R]

SEQ defaults to the shared Tiger1 (640x480). Frames are decoded beforehand (covtrack's
decoder), so decoding is not timed; each is copied (untimed) just before its `update`, so
it arrives as a capture loop's frame does, just written (`--cold`: the pre-decoded array
as it is, out of the cache). For each frame, `update` is timed around the call
(perf_counter) and the Rust tracker's time for the frame is `last_step()["seconds"]`
(measured inside `Tracker::step`: features, search, distances). The overhead is what the
binding adds: reading and copying the frame out of the array, releasing and taking back
the GIL, building the result tuple. Also printed: the CLI runner's own mean time per
frame (`covtrack.track(...)["mct_seconds"]`, decode on another thread) on the same frames.
"""

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import covtrack

REPO = Path(__file__).resolve().parents[1]


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("seq", nargs="?", default=str(Path(os.environ.get("COVTRACK_DATASETS", REPO.parent / "shared" / "datasets")) / "Tiger1"))
    p.add_argument("--frames", type=int, default=120)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--cold", action="store_true",
                   help="hand update the pre-decoded frames as they are (out of cache), not a fresh copy as a capture loop would")
    a = p.parse_args()
    seq = Path(a.seq)
    files = sorted((seq / "img").glob("*.jpg"))[: a.frames]
    if not files:
        sys.exit("no frames in %s/img" % seq)
    gt = [float(v) for v in (seq / "groundtruth_rect.txt").read_text().splitlines()[0].replace(" ", ",").split(",") if v]
    frames = [covtrack.read_image(f) for f in files]
    h, w, _ = frames[0].shape
    print("%s: %d frames, %dx%d" % (seq.name, len(frames), w, h))
    rows = []
    for r in range(a.repeat):
        t = covtrack.Tracker()
        t.init(frames[0], gt)
        py, rust = [], []
        for f in frames[1:]:
            if not a.cold:
                # as cap.read() hands a frame: just written, in cache (not timed)
                f = f.copy()
            t0 = time.perf_counter()
            t.update(f)
            t1 = time.perf_counter()
            py.append(t1 - t0)
            rust.append(t.last_step()["seconds"])
        over = sum(py) - sum(rust)
        rows.append((sum(py) / len(py), sum(rust) / len(rust), over / len(py), 100.0 * over / sum(rust)))
        print("run %d: update %.3f ms/frame, Rust step %.3f ms/frame, overhead %.1f us/frame = %.2f%%"
              % (r + 1, rows[-1][0] * 1e3, rows[-1][1] * 1e3, rows[-1][2] * 1e6, rows[-1][3]))
    med = statistics.median(x[3] for x in rows)
    med_us = statistics.median(x[2] for x in rows) * 1e6
    rep = covtrack.track(str(seq), frames=len(frames))
    print("runner (covtrack track): %.3f ms/frame tracking (decode excluded)" % (rep["mct_seconds"] * 1e3))
    print("overhead: median %.1f us/frame, %.2f%% of the Rust tracker's time" % (med_us, med))


if __name__ == "__main__":
    main()
