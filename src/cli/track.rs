//! `track`, `eval`, `bench` and `annotate-interpolate`: one sequence at a time.

use super::opts::{write_json, SeqOpts, TrackerOpts};
use crate::backend::make_engine;
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use crate::geometry::BBox;
use crate::metrics::{centre_error, evaluate};
use crate::runner::{run_sequence, RunOptions, TrackReport};
use crate::sequence::{interpolate, parse_ground_truth, write_boxes};
use crate::tracker::TrackerConfig;
use clap::Args;
use std::path::{Path, PathBuf};

#[derive(Args)]
pub struct TrackArgs {
    #[command(flatten)]
    pub seq: SeqOpts,
    #[command(flatten)]
    pub tracker: TrackerOpts,
    /// Write one x,y,w,h line per frame here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write the JSON report here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write frames with the box drawn into this folder.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
}

#[derive(Args)]
pub struct BenchArgs {
    #[command(flatten)]
    pub seq: SeqOpts,
    #[command(flatten)]
    pub tracker: TrackerOpts,
    /// Runs per feature set (the best is reported).
    #[arg(long, default_value_t = 3)]
    pub repeat: usize,
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Args)]
pub struct InterpArgs {
    /// Sparse annotation: one line per frame, unlabelled frames as 0,0,0,0.
    #[arg(long, conflicts_with = "every")]
    pub sparse: Option<PathBuf>,
    /// Dense ground truth: reported against; with --every, also the source of labels.
    #[arg(long)]
    pub dense: Option<PathBuf>,
    /// Keep every k-th frame of --dense as the sparse labels (simulated annotation).
    #[arg(long, requires = "dense")]
    pub every: Option<usize>,
    #[arg(long)]
    pub out: PathBuf,
}

fn print_summary(r: &TrackReport) {
    println!("{}: {} frames, features {}, backend {} ({})", r.sequence, r.frames, r.features, r.backend, r.device);
    println!(
        "  tracking {:.1} frames/s, MCT {:.3} ms/frame, decode {:.3} s total",
        r.fps,
        r.mct_seconds * 1e3,
        r.decode_seconds
    );
    if let Some(m) = &r.metrics {
        println!(
            "  centre error {:.2} px, precision@20 {:.3}, success AUC {:.3}, mean IoU {:.3} ({} labelled frames)",
            m.mean_centre_error, m.precision_at_20, m.success_auc, m.mean_iou, m.frames
        );
    }
}

pub fn cmd_track(a: &TrackArgs) -> Result<()> {
    let cfg = a.tracker.config()?;
    let (seq, init) = a.seq.open()?;
    let mut engine = make_engine(a.tracker.backend)?;
    if let Some(dir) = &a.overlay {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let gt = seq.ground_truth.clone();
    let overlay_dir = a.overlay.clone();
    let mut cb = |i: usize, f: &crate::image::Frame, b: &BBox| -> Result<()> {
        if let Some(dir) = &overlay_dir {
            let g = gt.as_ref().and_then(|g| g.get(i).copied().flatten());
            crate::overlay::write_overlay(dir, i, f, b, g.as_ref())?;
        }
        Ok(())
    };
    let opts = RunOptions { init, on_frame: Some(&mut cb), progress: true, ..Default::default() };
    let r = run_sequence(&seq, &cfg, engine.as_mut(), opts)?;
    if let Some(p) = &a.out {
        write_boxes(p, &r.boxes())?;
    }
    if let Some(p) = &a.json {
        write_json(p, &r)?;
    }
    print_summary(&r);
    if let Some(e) = &r.error {
        return Err(Error::Tracking(format!(
            "stopped after {} frames: {e} (the {} frames tracked were written{})",
            r.frames,
            r.frames,
            if a.out.is_some() || a.json.is_some() { "" } else { " nowhere: no --out/--json given" }
        )));
    }
    Ok(())
}

pub fn cmd_eval(gt: &Path, results: &Path) -> Result<()> {
    let g = parse_ground_truth(gt)?;
    let r = parse_ground_truth(results)?;
    if r.len() != g.len() {
        return Err(Error::file(
            results,
            None,
            format!("{} result lines for {} ground-truth lines in {}", r.len(), g.len(), gt.display()),
        ));
    }
    let m = evaluate(&r, &g);
    println!("{}", serde_json::to_string_pretty(&m).unwrap());
    Ok(())
}

#[derive(serde::Serialize)]
struct BenchRow {
    set: String,
    features: String,
    d: usize,
    fps: f64,
    mct_ms: f64,
    candidates_per_frame: f64,
    success_auc: Option<f64>,
    precision_at_20: Option<f64>,
}

pub fn cmd_bench(a: &BenchArgs) -> Result<()> {
    let base = a.tracker.config()?;
    let (seq, init) = a.seq.open()?;
    let mut engine = make_engine(a.tracker.backend)?;
    println!(
        "bench {} ({} frames), step {} px, scales {:?}, backend {} ({})",
        seq.name,
        seq.len().unwrap_or(0),
        base.step,
        base.scales,
        engine.backend(),
        engine.device()
    );
    println!(
        "{:<10} {:>3} {:>12} {:>10} {:>10} {:>7} {:>7}",
        "set", "d", "frames/s", "MCT ms", "cand/fr", "AUC", "P@20"
    );
    // decoded once: every set and repeat tracks the same frames from memory
    let decoded: Vec<crate::sequence::DecodedFrame> = seq.reader()?.collect::<Result<_>>()?;
    let mut rows = Vec::new();
    for (name, set) in FeatureSet::table1() {
        let cfg = TrackerConfig { features: set, ..base.clone() };
        let mut best: Option<TrackReport> = None;
        for _ in 0..a.repeat.max(1) {
            let r = run_sequence(
                &seq,
                &cfg,
                engine.as_mut(),
                RunOptions { init, decoded: Some(&decoded), ..Default::default() },
            )?;
            if best.as_ref().is_none_or(|b| r.fps > b.fps) {
                best = Some(r);
            }
        }
        let r = best.unwrap();
        let cand = r.per_frame.iter().skip(1).map(|f| f.candidates as f64).sum::<f64>() / (r.frames.max(2) - 1) as f64;
        println!(
            "{:<10} {:>3} {:>12.1} {:>10.4} {:>10.0} {:>7} {:>7}",
            name,
            set.len(),
            r.fps,
            r.mct_seconds * 1e3,
            cand,
            r.metrics.as_ref().map(|m| format!("{:.3}", m.success_auc)).unwrap_or("-".into()),
            r.metrics.as_ref().map(|m| format!("{:.3}", m.precision_at_20)).unwrap_or("-".into())
        );
        rows.push(BenchRow {
            set: name.into(),
            features: set.to_string(),
            d: set.len(),
            fps: r.fps,
            mct_ms: r.mct_seconds * 1e3,
            candidates_per_frame: cand,
            success_auc: r.metrics.as_ref().map(|m| m.success_auc),
            precision_at_20: r.metrics.as_ref().map(|m| m.precision_at_20),
        });
    }
    if let Some(p) = &a.json {
        write_json(p, &rows)?;
    }
    Ok(())
}

pub fn cmd_interp(a: &InterpArgs) -> Result<()> {
    let dense = a.dense.as_deref().map(parse_ground_truth).transpose()?;
    let sparse: Vec<Option<BBox>> = match (&a.sparse, a.every, &dense) {
        (Some(p), _, _) => parse_ground_truth(p)?,
        (None, Some(k), Some(d)) => {
            if k == 0 {
                return Err(Error::input("--every must be at least 1"));
            }
            let mut s: Vec<Option<BBox>> =
                d.iter().enumerate().map(|(i, b)| if i % k == 0 { *b } else { None }).collect();
            // the last frame is labelled too, so the tail is interpolated, not held
            if let (Some(l), Some(db)) = (s.last_mut(), d.last()) {
                *l = *db;
            }
            s
        }
        _ => return Err(Error::input("give --sparse FILE, or --dense FILE with --every K")),
    };
    let filled = interpolate(&sparse)?;
    let out: Vec<Option<BBox>> = filled.iter().map(|b| Some(*b)).collect();
    write_boxes(&a.out, &out)?;
    let labelled = sparse.iter().filter(|b| b.is_some()).count();
    println!(
        "{} frames, {} labelled, {} interpolated -> {}",
        filled.len(),
        labelled,
        filled.len() - labelled,
        a.out.display()
    );
    if let Some(d) = &dense {
        if d.len() != filled.len() {
            return Err(Error::input(format!("dense ground truth has {} lines, sparse {}", d.len(), filled.len())));
        }
        let mut errs = Vec::new();
        let mut ious = Vec::new();
        for (i, (f, g)) in filled.iter().zip(d).enumerate() {
            if let (Some(g), None) = (g, sparse[i]) {
                errs.push(centre_error(f, g));
                ious.push(f.iou(g));
            }
        }
        if !errs.is_empty() {
            let n = errs.len() as f64;
            let report = serde_json::json!({
                "interpolated_frames": errs.len(),
                "mean_centre_error": errs.iter().sum::<f64>() / n,
                "max_centre_error": errs.iter().cloned().fold(0.0, f64::max),
                "mean_iou": ious.iter().sum::<f64>() / n,
                "min_iou": ious.iter().cloned().fold(1.0, f64::min),
                "metrics_vs_dense": evaluate(&out, d),
            });
            println!("{}", serde_json::to_string_pretty(&report).unwrap());
        }
    }
    Ok(())
}
