//! `covtrack eval-all SEQ...`: tracks each sequence with the same settings and prints a
//! per-sequence table (success AUC, precision@20, frames/s, lost frames, confidence)
//! with the mean AUC/P@20 and median frames/s, optionally as JSON. Frames are decoded
//! in blocks between stretches of tracking, so no decoder shares the cores while
//! tracking is timed (as a tracker benchmark times only the tracker). Used for the figures
//! of the improved tracker (see `scripts/eval_tracker.sh`).

use crate::backend::make_engine;
use crate::cli::TrackerOpts;
use crate::error::{Error, Result};
use crate::runner::{run_sequence, RunOptions};
use crate::sequence::Sequence;
use clap::Args;
use serde::Serialize;
use std::path::PathBuf;

#[derive(Args)]
pub struct EvalAllArgs {
    /// Sequences (OTB folders with ground truth).
    #[arg(required = true)]
    pub seqs: Vec<PathBuf>,
    #[command(flatten)]
    pub tracker: TrackerOpts,
    /// Runs per sequence; the fastest is reported (boxes are identical across runs).
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Write the table as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Temporal robustness (OTB's TRE): also start at K-1 later frames, evenly spaced
    /// over the first 80% of each sequence (at the first labelled frame from there,
    /// initialised with its ground truth), each run to the end; AUC and P@20 are the mean
    /// over the K runs, frames/s the pooled rate. 1: one-pass evaluation (OPE).
    #[arg(long, default_value_t = 1)]
    pub tre: usize,
}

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

pub fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

pub fn cmd_eval_all(a: &EvalAllArgs) -> Result<()> {
    let cfg = a.tracker.config()?;
    let mut engine = make_engine(a.tracker.backend)?;
    let mut rows = Vec::new();
    println!(
        "mode {:?}, features {}, backend {} ({}){}",
        cfg.mode,
        cfg.features,
        engine.backend(),
        engine.device(),
        if a.tre > 1 { format!(", TRE {} starts per sequence", a.tre) } else { String::new() }
    );
    println!(
        "{:<12} {:>6} {:>7} {:>7} {:>9} {:>6} {:>5} {:>6} {:>8}",
        "sequence", "frames", "AUC", "P@20", "frames/s", "lost", "recov", "conf", "cand/fr"
    );
    for p in &a.seqs {
        let seq = Sequence::open(p)?;
        if seq.ground_truth.is_none() {
            return Err(Error::input(format!(
                "{}: no ground truth (groundtruth_rect.txt) to evaluate against",
                p.display()
            )));
        }
        let starts = tre_starts(seq.ground_truth.as_deref().unwrap_or(&[]), a.tre);
        let mut runs = Vec::new();
        for &start in &starts {
            let mut sub = seq.clone();
            sub.truncate(start, None);
            let mut best = None;
            for _ in 0..a.repeat.max(1) {
                let r = run_sequence(&sub, &cfg, engine.as_mut(), RunOptions { preload: true, ..Default::default() })?;
                if let Some(e) = &r.error {
                    return Err(Error::Other(format!("{} (from frame {}): {e}", p.display(), start + 1)));
                }
                if best.as_ref().map_or(true, |b: &crate::runner::TrackReport| r.fps > b.fps) {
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
        println!(
            "{:<12} {:>6} {:>7.3} {:>7.3} {:>9.1} {:>6} {:>5} {:>6.3} {:>8.0}",
            row.sequence,
            row.frames,
            row.success_auc,
            row.precision_at_20,
            row.fps,
            row.lost_frames,
            row.recoveries,
            row.mean_confidence,
            row.candidates_per_frame
        );
        rows.push(row);
    }
    let n = rows.len().max(1) as f64;
    let s = EvalSummary {
        mode: format!("{:?}", cfg.mode).to_lowercase(),
        backend: engine.backend().to_string(),
        device: engine.device(),
        mean_success_auc: rows.iter().map(|r| r.success_auc).sum::<f64>() / n,
        mean_precision_at_20: rows.iter().map(|r| r.precision_at_20).sum::<f64>() / n,
        median_fps: median(&rows.iter().map(|r| r.fps).collect::<Vec<_>>()),
        rows,
    };
    println!(
        "{:<12} {:>6} {:>7.3} {:>7.3} {:>9.1}  (mean AUC, mean P@20, median frames/s)",
        "MEAN", "", s.mean_success_auc, s.mean_precision_at_20, s.median_fps
    );
    if let Some(p) = &a.json {
        let text = serde_json::to_string_pretty(&s).map_err(|e| Error::Other(e.to_string()))?;
        std::fs::write(p, text).map_err(|e| Error::io(p, e))?;
    }
    Ok(())
}
