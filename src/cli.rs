//! The `covtrack` command line: argument parsing and the subcommands' glue. All the
//! work is done by the library modules; this file only reads options, calls them and
//! prints or writes their results.

use crate::backend::{make_engine, Backend};
use crate::distance::Metric;
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use crate::geometry::BBox;
use crate::metrics::{centre_error, evaluate};
use crate::runner::{run_sequence, RunOptions, TrackReport};
use crate::sequence::{interpolate, parse_ground_truth, write_boxes, Sequence};
use crate::tracker::{ImprovedConfig, Mode, Predict, TrackerConfig};
use clap::{Args, Parser, Subcommand};
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(name = "covtrack", version, about = "Region-covariance tracking, descriptor optimisation and PTZ control")]
pub struct Cli {
    #[command(subcommand)]
    pub cmd: Cmd,
}

#[derive(Subcommand)]
pub enum Cmd {
    /// Track a target through a sequence (OTB folder, folder of frames, or video file).
    Track(TrackArgs),
    /// Metrics of a results file against ground truth, as JSON.
    Eval {
        #[arg(long)]
        gt: PathBuf,
        #[arg(long)]
        results: PathBuf,
    },
    /// Tracking throughput of the original work's Table 1 feature sets on a sequence.
    Bench(BenchArgs),
    /// Fill a sparse annotation (every k-th frame labelled) by linear interpolation.
    AnnotateInterpolate(InterpArgs),
    /// Print the feature catalogue (names, bits, meaning).
    Features,
    /// GPU figures: per-stage kernel times, windows/s, integral bandwidth vs buffer copy.
    GpuBench(crate::gpu::bench::GpuBenchArgs),
    /// Track several sequences and print a per-sequence accuracy/speed table.
    EvalAll(crate::tracker::eval::EvalAllArgs),
    #[command(flatten)]
    Opt(crate::optimiser::OptCmd),
    #[command(flatten)]
    Camera(crate::camera::cli::CameraCmd),
}

#[derive(Args, Clone)]
pub struct TrackerOpts {
    /// Features: a list (R,G,B,X,Y,Ix,Iy,Ixx,Iyy,Mag,Dir), a bit string, or `all`.
    #[arg(long, default_value = "all")]
    pub features: String,
    #[arg(long, default_value = "jbld")]
    pub distance: Metric,
    /// Grid step of candidate windows, px.
    #[arg(long, default_value_t = 2)]
    pub step: u32,
    #[arg(long, default_value = "linear")]
    pub predict: Predict,
    /// Scale factors of candidate windows, comma separated.
    #[arg(long, default_value = "0.95,1,1.05")]
    pub scales: String,
    /// Search region size relative to the last box.
    #[arg(long, default_value_t = 2.0)]
    pub search_factor: f64,
    #[arg(long, default_value = "cpu")]
    pub backend: Backend,
    /// Tracker: `improved` (model update, parts, multi-scale, re-detection) or
    /// `original` (the original work's reference tracker). Default: improved
    /// (`follow`: improved with one scale unless `--scale-steps` is given: the loop
    /// rescales the box from the zoom).
    #[arg(long)]
    pub mode: Option<Mode>,
    /// Improved mode: accepted descriptors averaged into the model (0: fixed model).
    #[arg(long)]
    pub model_window: Option<usize>,
    /// Improved mode: part-based distance (whole box + 4 halves, worst dropped).
    #[arg(long)]
    pub parts: Option<bool>,
    /// Improved mode: number of scales tried per frame.
    #[arg(long)]
    pub scale_steps: Option<usize>,
    /// Improved mode: ratio between neighbouring scales.
    #[arg(long)]
    pub scale_ratio: Option<f64>,
    /// Lost when the match distance exceeds this multiple of the recent median.
    #[arg(long)]
    pub lost_ratio: Option<f64>,
    /// Improved mode: largest search region (x box) while re-detecting.
    #[arg(long)]
    pub max_search_factor: Option<f64>,
    /// Any tracker gene NAME=VALUE (repeatable), see `tracker::improved::GENES`.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub set: Vec<String>,
}

impl TrackerOpts {
    pub fn config(&self) -> Result<TrackerConfig> {
        self.config_over(ImprovedConfig::default())
    }

    /// [`Self::config`] with the improved-mode settings the options do not name taken
    /// from `improved` (a command's own defaults) instead of `ImprovedConfig::default()`.
    pub fn config_over(&self, improved: ImprovedConfig) -> Result<TrackerConfig> {
        let scales = self
            .scales
            .split(',')
            .map(|s| s.trim().parse::<f64>().map_err(|_| Error::input(format!("bad scale '{s}' in --scales"))))
            .collect::<Result<Vec<_>>>()?;
        if !(self.search_factor >= 1.0) {
            return Err(Error::input(format!("--search-factor {} must be at least 1", self.search_factor)));
        }
        let mut improved = improved;
        let named = [
            ("model_window", self.model_window.map(|v| v as f64)),
            ("parts", self.parts.map(|b| if b { 1.0 } else { 0.0 })),
            ("scale_steps", self.scale_steps.map(|v| v as f64)),
            ("scale_ratio", self.scale_ratio),
            ("lost_ratio", self.lost_ratio),
            ("max_search_factor", self.max_search_factor),
        ];
        for (n, v) in named {
            if let Some(v) = v {
                improved.set_gene(n, v).map_err(|e| Error::input(format!("--{}: {e}", n.replace('_', "-"))))?;
            }
        }
        for kv in &self.set {
            improved.set_assignment(kv)?;
        }
        let cfg = TrackerConfig {
            features: FeatureSet::parse(&self.features)?,
            metric: self.distance,
            step: self.step.max(1),
            predict: self.predict,
            scales,
            search_factor: self.search_factor,
            mode: self.mode.unwrap_or(Mode::Improved),
            improved,
        };
        cfg.validate()?;
        Ok(cfg)
    }
}

#[derive(Args, Clone)]
pub struct SeqOpts {
    /// Sequence: OTB folder (img/ + groundtruth_rect.txt), folder of frames, or video.
    pub seq: PathBuf,
    /// Initial box x,y,w,h (OTB convention, 1-based); default: first ground-truth box.
    #[arg(long, allow_hyphen_values = true)]
    pub init: Option<String>,
    /// Ground-truth file (for a folder of frames or a video).
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// Use only the first N frames.
    #[arg(long)]
    pub frames: Option<usize>,
}

impl SeqOpts {
    pub fn open(&self) -> Result<(Sequence, Option<BBox>)> {
        let mut seq = Sequence::open(&self.seq)?;
        if let Some(gt) = &self.gt {
            seq = seq.with_ground_truth(gt)?;
        }
        if self.frames.is_some() {
            seq.truncate(0, self.frames);
        }
        let init = self.init.as_deref().map(parse_box).transpose()?;
        Ok((seq, init))
    }
}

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

pub fn parse_box(s: &str) -> Result<BBox> {
    let v: Vec<f64> = s
        .split(|c| c == ',' || c == ' ')
        .filter(|p| !p.is_empty())
        .map(|p| p.trim().parse::<f64>().map_err(|_| Error::input(format!("bad box value '{p}' in '{s}'"))))
        .collect::<Result<_>>()?;
    if v.len() != 4 {
        return Err(Error::input(format!("box '{s}' must be x,y,w,h")));
    }
    let b = BBox::new(v[0], v[1], v[2], v[3]);
    if !b.is_valid() {
        return Err(Error::input(format!("box '{s}' has zero or negative size")));
    }
    Ok(b)
}

fn write_json<T: serde::Serialize>(p: &Path, v: &T) -> Result<()> {
    let s = serde_json::to_string_pretty(v).map_err(|e| Error::Other(e.to_string()))?;
    std::fs::write(p, s).map_err(|e| Error::io(p, e))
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

fn cmd_track(a: &TrackArgs) -> Result<()> {
    let cfg = a.tracker.config()?;
    let (seq, init) = a.seq.open()?;
    let mut engine = make_engine(a.tracker.backend)?;
    if let Some(dir) = &a.overlay {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let gt = seq.ground_truth.clone();
    let overlay_dir = a.overlay.clone();
    let mut cb = |i: usize, f: &crate::features::Frame, b: &BBox| -> Result<()> {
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
        return Err(Error::Other(format!(
            "stopped after {} frames: {e} (the {} frames tracked were written{})",
            r.frames,
            r.frames,
            if a.out.is_some() || a.json.is_some() { "" } else { " nowhere: no --out/--json given" }
        )));
    }
    Ok(())
}

fn cmd_eval(gt: &Path, results: &Path) -> Result<()> {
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

fn cmd_bench(a: &BenchArgs) -> Result<()> {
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
            if best.as_ref().map_or(true, |b| r.fps > b.fps) {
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

fn cmd_interp(a: &InterpArgs) -> Result<()> {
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

pub fn run(cli: Cli) -> Result<()> {
    match &cli.cmd {
        Cmd::Track(a) => cmd_track(a),
        Cmd::Eval { gt, results } => cmd_eval(gt, results),
        Cmd::Bench(a) => cmd_bench(a),
        Cmd::AnnotateInterpolate(a) => cmd_interp(a),
        Cmd::Features => {
            println!("{:<4} {:<5} description", "bit", "name");
            for (i, f) in crate::features::Feature::ALL.iter().enumerate() {
                println!("{:<4} {:<5} {}", i, f.name(), f.description());
            }
            Ok(())
        }
        Cmd::GpuBench(a) => crate::gpu::bench::run(a),
        Cmd::EvalAll(a) => crate::tracker::eval::cmd_eval_all(a),
        Cmd::Opt(c) => crate::optimiser::run(c),
        Cmd::Camera(c) => crate::camera::cli::run(c),
    }
}

/// Entry point of the binary; returns the exit code.
pub fn main() -> i32 {
    let cli = Cli::parse();
    crate::init_thread_pool();
    match run(cli) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {e}");
            1
        }
    }
}
