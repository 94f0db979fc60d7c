//! `covtrack optimize` and `covtrack merge`: the clap types and the glue that turns them
//! into [`Settings`] and [`RunOptions`] and calls the library ([`optimise`],
//! [`merge_shards`]).

use crate::backend::Backend;
use crate::engine::prep::{set_prep_budget, DEFAULT_PREP_BUDGET};
use crate::error::{Error, Result};
use crate::optimiser::algorithms::npga::NpgaParams;
use crate::optimiser::checkpoint;
use crate::optimiser::cost_model::CalibrationParams;
use crate::optimiser::objectives::{AccuracyKind, CostMode, Objectives};
use crate::optimiser::optimise::{merge_shards, optimise, RunOptions};
use crate::optimiser::problem::DEFAULT_PASS_SIZE;
use crate::optimiser::settings::{Algorithm, Settings};
use crate::optimiser::summary::ReportOptions;
use crate::tracker::TrackerConfig;
use clap::{Args, Subcommand};
use std::path::PathBuf;

#[derive(Subcommand)]
#[allow(clippy::large_enum_variant)]
pub enum OptCmd {
    /// Choose the descriptor's features: NPGA (default), NSGA-II, Pareto simulated
    /// annealing, random search, or the exact front by exhaustive scoring.
    Optimize(OptimizeArgs),
    /// Combine the outputs of `optimize --algorithm exhaustive --shard i/n` runs.
    Merge(MergeArgs),
}

#[derive(Args, Clone, Debug)]
pub struct OptimizeArgs {
    /// Training sequences (OTB folders with ground truth); objectives are their mean.
    pub seqs: Vec<PathBuf>,
    #[arg(long, value_enum, default_value = "npga")]
    pub algorithm: Algorithm,
    /// NPGA reproduction: 1 = elitism + crossover/mutation, 2 = high elitism, 3 = Horn tournament.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=3))]
    pub selection: u8,
    /// The original's lab-video configuration: N 60, E 24, radius 0.05, pc 0.75, pm 0.05.
    #[arg(long)]
    pub lab: bool,
    /// Population size N (default 30).
    #[arg(long)]
    pub population: Option<usize>,
    /// Elite size E for selection 1 and 3 (default 8 of 30, with --lab 24 of 60: with
    /// --population N, that fraction of N).
    #[arg(long)]
    pub elite: Option<usize>,
    /// Niche radius in the normalised objective space (default 0.1).
    #[arg(long)]
    pub niche_radius: Option<f64>,
    /// Crossover probability (default 0.5).
    #[arg(long)]
    pub pc: Option<f64>,
    /// Per-gene mutation probability (default 0.05).
    #[arg(long)]
    pub pm: Option<f64>,
    #[arg(long, default_value_t = 40)]
    pub generations: usize,
    /// Quality-point termination `alpha1,alpha2,total,zone1` (fractions), e.g. 0.2,0.2,0.6,0.5.
    #[arg(long)]
    pub quality: Option<String>,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long, value_enum, default_value = "iou")]
    pub accuracy: AccuracyKind,
    /// calibrated (default; exhaustive: measured): standalone MCT measured for some
    /// genotypes (`--mct-first`, `--mct-every`), a linear model fitted to those for the
    /// rest, the final front measured; measured: every genotype's standalone MCT on the
    /// backend; counted: deterministic work units.
    #[arg(long, value_enum)]
    pub cost: Option<CostMode>,
    /// With --cost calibrated: the first N genotypes are all measured...
    #[arg(long, default_value_t = CalibrationParams::default().first)]
    pub mct_first: usize,
    /// ...then one in N.
    #[arg(long, default_value_t = CalibrationParams::default().every)]
    pub mct_every: usize,
    /// Frames sampled per sequence for the MCT measurement.
    #[arg(long, default_value_t = 8)]
    pub mct_samples: usize,
    /// Repeats of the MCT measurement (the median is kept).
    #[arg(long, default_value_t = 3)]
    pub mct_repeats: usize,
    /// Look objectives up in this table (an exhaustive run's objectives.csv) instead of tracking.
    #[arg(long)]
    pub objectives_table: Option<PathBuf>,
    /// Write reports and checkpoints here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue the run checkpointed in this folder (its settings are used).
    #[arg(long, conflicts_with = "out")]
    pub resume: Option<PathBuf>,
    /// Score only shard i of n (exhaustive); combine with `covtrack merge`.
    #[arg(long)]
    pub shard: Option<String>,
    /// Evaluation sequences: the picked descriptors are judged on these.
    #[arg(long, num_args = 1..)]
    pub eval: Vec<PathBuf>,
    #[arg(long, default_value = "cpu")]
    pub backend: Backend,
    /// Use only the first N frames of each sequence.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Also pick the most accurate descriptor with cost <= this (cost units).
    #[arg(long)]
    pub cost_budget: Option<f64>,
    /// Also pick the fastest descriptor with error <= this (accuracy units).
    #[arg(long)]
    pub error_budget: Option<f64>,
    /// With --objectives-table: run npga, nsga2, psa and random with this many seeds and compare.
    #[arg(long)]
    pub compare: Option<usize>,
    /// Score each chromosome alone on the backend's engine (no population pass, on the
    /// CPU or the GPU).
    #[arg(long)]
    pub independent: bool,
    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Most chromosomes per population pass (an exhaustive run checkpoints after each).
    /// Changes speed and memory only, never a result.
    #[arg(long, default_value_t = DEFAULT_PASS_SIZE)]
    pub pass_size: usize,
    /// GPU population passes: groups of trackers whose engine calls are made
    /// separately, so one group's GPU call overlaps the others' CPU work (more calls in
    /// all). Changes speed only, never a result.
    #[arg(long, default_value_t = 1)]
    pub pass_groups: usize,
    /// Memory for what population passes keep of each frame between generations
    /// (working frames, whole-frame feature images), MiB; 0 recomputes them every pass.
    /// Changes speed only, never a result.
    #[arg(long, default_value_t = DEFAULT_PREP_BUDGET >> 20)]
    pub prep_mb: usize,
    /// Grid step of candidate windows, px (tracker setting).
    #[arg(long, default_value_t = 2)]
    pub step: u32,
    /// Tracker whose descriptor is optimised: `improved` (default, what `track` runs)
    /// or `original` (the original work's tracker, as in its study).
    #[arg(long, default_value = "improved")]
    pub mode: crate::tracker::Mode,
    /// Improved-mode tracker setting NAME=VALUE, held fixed during the study (the
    /// optimiser varies the 11 feature bits only; repeatable).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub set: Vec<String>,
    /// The options given on the command line (clap ids), filled in by [`crate::cli::main`];
    /// `--resume` refuses those it cannot apply.
    #[arg(skip)]
    pub given: Vec<String>,
}

/// What `--resume` may change: when to stop, what to report and judge the picks on, and
/// speed-only options. Everything else is the checkpoint's (it determines the records).
const RESUME_MAY_CHANGE: [&str; 11] = [
    "resume",
    "generations",
    "quality",
    "cost_budget",
    "error_budget",
    "eval",
    "no_plots",
    "pass_size",
    "pass_groups",
    "prep_mb",
    "shard",
];

/// `--flag-name` of a clap id (the positional training sequences by what they are).
fn flag_name(id: &str) -> String {
    match id {
        "seqs" => "training sequences".into(),
        _ => format!("--{}", id.replace('_', "-")),
    }
}

#[derive(Args, Clone, Debug)]
pub struct MergeArgs {
    /// Output folders of the shard runs.
    pub dirs: Vec<PathBuf>,
    /// Write the merged table, front and plot here.
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long)]
    pub no_plots: bool,
}

fn parse_quality(s: &str) -> Result<[f64; 4]> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>().map_err(|_| Error::input(format!("bad value '{p}' in --quality '{s}'"))))
        .collect::<Result<_>>()?;
    if v.len() != 4 || v.iter().any(|x| !(0.0..=1.0).contains(x)) {
        return Err(Error::input(format!("--quality '{s}' must be four fractions alpha1,alpha2,total,zone1 in [0,1]")));
    }
    Ok([v[0], v[1], v[2], v[3]])
}

impl OptimizeArgs {
    pub fn settings(&self) -> Result<Settings> {
        let mut p = if self.lab { NpgaParams::lab() } else { NpgaParams::default() };
        p.selection = self.selection;
        if let Some(n) = self.population {
            // the default elite scaled to the population (8 of 30 -> 2 of 8)
            p.elite = ((p.elite * n) as f64 / p.population as f64).round() as usize;
            p.elite = p.elite.min(n.saturating_sub(1));
            p.population = n;
        }
        if let Some(e) = self.elite {
            p.elite = e;
        }
        let distinct = crate::optimiser::chromosome::all_descriptors(crate::optimiser::chromosome::MIN_GENES).len();
        if p.population > distinct {
            return Err(Error::input(format!(
                "--population {} exceeds the {distinct} distinct descriptors (of at least {} features)",
                p.population,
                crate::optimiser::chromosome::MIN_GENES
            )));
        }
        if let Some(r) = self.niche_radius {
            p.niche_radius = r;
        }
        if let Some(v) = self.pc {
            p.pc = v;
        }
        if let Some(v) = self.pm {
            p.pm = v;
        }
        if p.population < 2 {
            return Err(Error::input(format!("--population {} must be at least 2", p.population)));
        }
        if p.elite >= p.population {
            return Err(Error::input(format!(
                "--elite {} must be below the population size {}",
                p.elite, p.population
            )));
        }
        if !(p.niche_radius > 0.0) {
            return Err(Error::input(format!("--niche-radius {} must be positive", p.niche_radius)));
        }
        for (n, v) in [("--pc", p.pc), ("--pm", p.pm)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(Error::input(format!("{n} {v} must be a probability in [0,1]")));
            }
        }
        if self.generations == 0 {
            return Err(Error::input("--generations must be at least 1"));
        }
        if self.seqs.is_empty() && self.objectives_table.is_none() {
            return Err(Error::input("give training sequences, or --objectives-table FILE"));
        }
        let cost = self.cost.unwrap_or(if self.algorithm == Algorithm::Exhaustive {
            CostMode::Measured
        } else {
            CostMode::Calibrated
        });
        if cost == CostMode::Calibrated && self.algorithm == Algorithm::Exhaustive {
            return Err(Error::input(
                "--cost calibrated models the MCT of most genotypes; the exhaustive front \
                 measures every one: use --cost measured (or counted)",
            ));
        }
        if self.frames == Some(0) || self.frames == Some(1) {
            return Err(Error::input("--frames must be at least 2"));
        }
        let seqs = self.seqs.iter().map(|p| std::fs::canonicalize(p).unwrap_or_else(|_| p.clone())).collect();
        Ok(Settings {
            algorithm: self.algorithm,
            npga: p,
            generations: self.generations,
            quality: self.quality.as_deref().map(parse_quality).transpose()?,
            seed: self.seed,
            objectives: Objectives { accuracy: self.accuracy, cost },
            seqs,
            frames: self.frames,
            table: self.objectives_table.clone(),
            backend: self.backend,
            mct_samples: self.mct_samples.max(1),
            mct_repeats: self.mct_repeats.max(1),
            calibration: CalibrationParams { first: self.mct_first.max(1), every: self.mct_every.max(1) },
            independent: self.independent,
            tracker: self.tracker_config()?,
        })
    }

    /// The tracker settings of the study (`--mode`, `--step`, `--set`).
    fn tracker_config(&self) -> Result<TrackerConfig> {
        let mut improved = crate::tracker::ImprovedConfig::default();
        for kv in &self.set {
            improved.set_assignment(kv)?;
        }
        let cfg = TrackerConfig { step: self.step.max(1), mode: self.mode, improved, ..TrackerConfig::default() };
        cfg.validate()?;
        Ok(cfg)
    }
}

impl OptimizeArgs {
    /// The run's reporting and cutting options (`out`: where its reports go; `frames`:
    /// the run's, also for the evaluation sequences).
    fn run_options(&self, out: Option<PathBuf>, frames: Option<usize>) -> RunOptions {
        RunOptions {
            out,
            plots: !self.no_plots,
            compare: self.compare,
            pass_size: self.pass_size,
            pass_groups: self.pass_groups,
            shard: self.shard.clone(),
            report: ReportOptions {
                cost_budget: self.cost_budget,
                error_budget: self.error_budget,
                eval: self.eval.clone(),
                frames,
            },
        }
    }
}

/// `covtrack optimize`.
pub fn cmd_optimize(a: &OptimizeArgs) -> Result<()> {
    set_prep_budget(a.prep_mb.saturating_mul(1 << 20));
    let (s, resume) = match &a.resume {
        Some(dir) => {
            let (cp, cache) = checkpoint::load(dir)?;
            (resumed_settings(a, &cp.settings)?, Some((cp, cache)))
        }
        None => (a.settings()?, None),
    };
    let out: Option<PathBuf> = a.resume.clone().or_else(|| a.out.clone());
    optimise(&s, resume, &a.run_options(out, s.frames))
}

/// The checkpoint's settings with what `a` may change on resume (`--generations`,
/// `--quality`) applied; any other setting given is refused by name, not ignored.
fn resumed_settings(a: &OptimizeArgs, cp: &Settings) -> Result<Settings> {
    let refused: Vec<String> =
        a.given.iter().filter(|id| !RESUME_MAY_CHANGE.contains(&id.as_str())).map(|id| flag_name(id)).collect();
    if !refused.is_empty() {
        return Err(Error::input(format!(
            "--resume continues a run with the settings it was started with; {} cannot be given with it (what may \
             change: {})",
            refused.join(", "),
            RESUME_MAY_CHANGE[1..].iter().map(|id| flag_name(id)).collect::<Vec<_>>().join(", ")
        )));
    }
    let mut s = cp.clone();
    let given = |id: &str| a.given.iter().any(|g| g == id);
    if given("generations") {
        if a.generations == 0 {
            return Err(Error::input("--generations must be at least 1"));
        }
        s.generations = a.generations;
    }
    if given("quality") {
        s.quality = a.quality.as_deref().map(parse_quality).transpose()?;
    }
    Ok(s)
}

/// `covtrack merge`.
pub fn cmd_merge(m: &MergeArgs) -> Result<()> {
    merge_shards(&m.dirs, &m.out, !m.no_plots)
}

/// Entry point from the CLI.
pub fn run(c: &OptCmd) -> Result<()> {
    match c {
        OptCmd::Optimize(a) => cmd_optimize(a),
        OptCmd::Merge(m) => cmd_merge(m),
    }
}
