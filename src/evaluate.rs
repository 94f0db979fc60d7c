//! Evaluation over many sequences (`covtrack eval-all`): each sequence tracked with the same
//! settings, one-pass (OPE) or from several start frames (OTB's TRE), summarised as one row
//! per sequence (success AUC, precision@20, frames/s, lost frames, confidence) and means.
//! Frames are decoded in blocks between stretches of tracking, so no decoder shares the
//! cores while tracking is timed (as a tracker benchmark times only the tracker).

use crate::engine::CovEngine;
use crate::error::{Error, Result};
use crate::metrics::median;
use crate::runner::{run_sequence, RunOptions};
use crate::sequence::Sequence;
use crate::tracker::TrackerConfig;
use serde::Serialize;
use std::path::Path;

/// Start frames of `tre` runs over `n` frames with labels `gt`: 0, then evenly spaced
/// over the first 80%, each moved to the next labelled frame (duplicates dropped).
pub fn tre_starts(gt: &[Option<crate::geometry::BBox>], tre: usize) -> Vec<usize> {
    let n = gt.len();
    let mut v: Vec<usize> = Vec::new();
    for i in 0..tre.max(1) {
        let s0 = i * (n * 8 / 10) / tre.max(1);
        if let Some(s) = (s0..n.saturating_sub(2)).find(|&s| gt[s].is_some_and(|b| b.is_valid())) {
            if !v.contains(&s) {
                v.push(s);
            }
        }
    }
    if v.is_empty() {
        v.push(0);
    }
    v
}

#[derive(Clone, Debug, Serialize)]
pub struct EvalRow {
    pub sequence: String,
    pub frames: usize,
    pub success_auc: f64,
    pub precision_at_20: f64,
    pub fps: f64,
    pub lost_frames: usize,
    pub recoveries: usize,
    pub mean_confidence: f64,
    pub candidates_per_frame: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct EvalSummary {
    pub mode: String,
    pub backend: String,
    pub device: String,
    pub rows: Vec<EvalRow>,
    pub mean_success_auc: f64,
    pub mean_precision_at_20: f64,
    pub median_fps: f64,
}

/// Tracks the sequence at `path` from `tre` start frames (1: one pass), each run `repeat`
/// times (the fastest kept; boxes are identical across runs), and summarises the runs.
pub fn evaluate_sequence(
    path: &Path,
    cfg: &TrackerConfig,
    engine: &mut dyn CovEngine,
    tre: usize,
    repeat: usize,
) -> Result<EvalRow> {
    let p = path;
    let seq = Sequence::open(p)?;
    if seq.ground_truth.is_none() {
        return Err(Error::input(format!(
            "{}: no ground truth (groundtruth_rect.txt) to evaluate against",
            p.display()
        )));
    }
    let starts = tre_starts(seq.ground_truth.as_deref().unwrap_or(&[]), tre);
    let mut runs = Vec::new();
    for &start in &starts {
        let mut sub = seq.clone();
        sub.truncate(start, None);
        let mut best = None;
        for _ in 0..repeat.max(1) {
            let r = run_sequence(&sub, cfg, &mut *engine, RunOptions { preload: true, ..Default::default() })?;
            if let Some(e) = &r.error {
                return Err(Error::Tracking(format!("{} (from frame {}): {e}", p.display(), start + 1)));
            }
            if best.as_ref().is_none_or(|b: &crate::runner::TrackReport| r.fps > b.fps) {
                best = Some(r);
            }
        }
        runs.push(best.unwrap());
    }
    let k = runs.len() as f64;
    let mean = |f: &dyn Fn(&crate::runner::TrackReport) -> f64| runs.iter().map(f).sum::<f64>() / k;
    let frames: usize = runs.iter().map(|r| r.frames).sum();
    let secs: f64 = runs.iter().map(|r| r.frames as f64 / r.fps.max(1e-12)).sum();
    let cand = runs.iter().flat_map(|r| r.per_frame.iter().skip(1)).map(|f| f.candidates as f64).sum::<f64>()
        / (frames as f64 - k).max(1.0);
    let r0 = &runs[0];
    let row = EvalRow {
        sequence: r0.sequence.clone(),
        frames: r0.frames,
        success_auc: mean(&|r| r.metrics.as_ref().map_or(0.0, |m| m.success_auc)),
        precision_at_20: mean(&|r| r.metrics.as_ref().map_or(0.0, |m| m.precision_at_20)),
        fps: frames as f64 / secs.max(1e-12),
        lost_frames: runs.iter().map(|r| r.lost_frames).sum(),
        recoveries: runs.iter().map(|r| r.recoveries).sum(),
        mean_confidence: mean(&|r| r.mean_confidence),
        candidates_per_frame: cand,
    };
    Ok(row)
}

/// The summary of `rows`: mean AUC and P@20, median frames/s.
pub fn summarise(rows: Vec<EvalRow>, cfg: &TrackerConfig, engine: &dyn CovEngine) -> EvalSummary {
    let n = rows.len().max(1) as f64;
    EvalSummary {
        mode: format!("{:?}", cfg.mode).to_lowercase(),
        backend: engine.backend().to_string(),
        device: engine.device(),
        mean_success_auc: rows.iter().map(|r| r.success_auc).sum::<f64>() / n,
        mean_precision_at_20: rows.iter().map(|r| r.precision_at_20).sum::<f64>() / n,
        median_fps: median(&rows.iter().map(|r| r.fps).collect::<Vec<_>>()),
        rows,
    }
}
