//! `covtrack eval-all SEQ...`: the per-sequence table of [`crate::evaluate`] printed, and
//! optionally written as JSON.

use super::opts::TrackerOpts;
use crate::backend::make_engine;
use crate::error::{Error, Result};
use crate::evaluate::{evaluate_sequence, summarise};
use clap::Args;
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
        let row = evaluate_sequence(p, &cfg, engine.as_mut(), a.tre, a.repeat)?;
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
    let s = summarise(rows, &cfg, engine.as_ref());
    println!(
        "{:<12} {:>6} {:>7.3} {:>7.3} {:>9.1}  (mean AUC, mean P@20, median frames/s)",
        "MEAN", "", s.mean_success_auc, s.mean_precision_at_20, s.median_fps
    );
    if let Some(p) = &a.json {
        let text = serde_json::to_string_pretty(&s)?;
        std::fs::write(p, text).map_err(|e| Error::io(p, e))?;
    }
    Ok(())
}
