//! MCT (cost mode `measured`): the standalone per-frame tracking time on the chosen
//! backend. At `samples` frames spread over each sequence a fresh tracker is set on the
//! chromosome's own box of the previous frame and one step of a copy of it is timed per
//! repeat; the MCT is the median over `repeats` repeats of the mean over samples,
//! measured one chromosome at a time (never concurrently with other work of the
//! optimiser), and cached per genotype by the caller.

use super::load::LoadedSeq;
use super::pass::{tracker_cfg, Track};
use crate::engine::prep::KeptFrames;
use crate::engine::CovEngine;
use crate::error::Result;
use crate::tracker::{Tracker, TrackerConfig};

/// Standalone per-frame tracking time of `track.set` in ms (see the module header).
pub fn measure_mct(
    seq: &LoadedSeq,
    base: &TrackerConfig,
    track: &Track,
    engine: &mut dyn CovEngine,
    samples: usize,
    repeats: usize,
) -> Result<f64> {
    let n = seq.frames.len();
    let samples = samples.clamp(1, n - 1);
    let ks: Vec<usize> = (0..samples).map(|i| 1 + i * (n - 1) / samples).collect();
    let cfg = tracker_cfg(base, track.set);
    // the fresh trackers, set once: every repeat steps a copy of each
    let fresh = ks
        .iter()
        .map(|&k| {
            // the chromosome's own box of the previous frame (the initial box after a failure)
            let b = track.boxes[k - 1].unwrap_or(seq.init);
            let mut e = KeptFrames { inner: &mut *engine, prep: seq.prep.frame(k - 1) };
            match Tracker::new(cfg.clone(), &mut e, &seq.frames[k - 1], b) {
                Ok(t) => Ok(t),
                Err(_) => Tracker::new(
                    cfg.clone(),
                    &mut KeptFrames { inner: &mut *engine, prep: seq.prep.frame(0) },
                    &seq.frames[0],
                    seq.init,
                ),
            }
        })
        .collect::<Result<Vec<Tracker>>>()?;
    let mut per_repeat = Vec::new();
    for _ in 0..repeats.max(1) {
        let mut total = 0.0;
        let mut count = 0usize;
        for (&k, t) in ks.iter().zip(&fresh) {
            if let Ok(r) = t.clone().step(engine, &seq.frames[k]) {
                total += r.seconds;
                count += 1;
            }
        }
        if count > 0 {
            per_repeat.push(total / count as f64 * 1e3);
        }
    }
    if per_repeat.is_empty() {
        return Ok(f64::NAN);
    }
    per_repeat.sort_by(f64::total_cmp);
    Ok(per_repeat[per_repeat.len() / 2])
}
