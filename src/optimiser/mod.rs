//! Descriptor optimiser (`covtrack optimize`, `covtrack merge`): which features form the
//! covariance descriptor, as a two-objective problem (cost per frame vs tracking error)
//! solved with the original work's Niched Pareto GA, checked against the exact front
//! (exhaustive scoring) and compared with NSGA-II, Pareto simulated annealing and
//! random search.
//!
//! Files: [`chromosome`] (genotypes, objectives, dominance, hypervolume), [`scoring`]
//! (tracker runs, population-parallel pass, MCT, caching), [`gpu_pass`] (the population
//! pass on a GPU: the trackers' calls coalesced), [`npga`], [`nsga2`], [`psa`],
//! [`exhaustive`] (exact front, shards, merge), [`table`] (objectives CSV),
//! [`checkpoint`], [`report`] (CSV, PNG, front, picks). This file holds the command
//! line, the generational driver shared by all algorithms, and the comparison mode.

pub mod calibrate;
pub mod checkpoint;
pub mod chromosome;
pub mod exhaustive;
pub mod gpu_pass;
pub mod npga;
pub mod nsga2;
pub mod psa;
pub mod report;
pub mod scoring;
pub mod table;

use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use crate::tracker::TrackerConfig;
use chromosome::{
    all_descriptors, hypervolume, nondominated, random_chromosome, random_population, AccuracyKind, CostMode,
    Objectives, Record, MIN_GENES,
};
use clap::{Args, Subcommand};
use npga::NpgaParams;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use scoring::{Cache, Scorer, Study, TableScorer};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Algorithm {
    Npga,
    Nsga2,
    Psa,
    Exhaustive,
    Random,
}

impl Algorithm {
    pub fn name(self) -> &'static str {
        match self {
            Algorithm::Npga => "npga",
            Algorithm::Nsga2 => "nsga2",
            Algorithm::Psa => "psa",
            Algorithm::Exhaustive => "exhaustive",
            Algorithm::Random => "random",
        }
    }
}

/// Everything that determines an optimisation's result (stored in checkpoints and
/// shard descriptions).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Settings {
    pub algorithm: Algorithm,
    pub npga: NpgaParams,
    pub generations: usize,
    pub quality: Option<[f64; 4]>,
    pub seed: u64,
    pub objectives: Objectives,
    pub seqs: Vec<PathBuf>,
    pub frames: Option<usize>,
    pub table: Option<PathBuf>,
    pub backend: Backend,
    pub mct_samples: usize,
    pub mct_repeats: usize,
    /// which genotypes the calibrated cost model measures (`--cost calibrated`)
    #[serde(default)]
    pub calibration: calibrate::CalibrationParams,
    pub independent: bool,
    pub tracker: TrackerConfig,
}

impl Settings {
    /// Settings for an optimisation against an objectives table (tests, comparisons).
    pub fn for_table(
        algorithm: Algorithm,
        npga: NpgaParams,
        generations: usize,
        seed: u64,
        objectives: Objectives,
        table: &Path,
    ) -> Settings {
        Settings {
            algorithm,
            npga,
            generations,
            quality: None,
            seed,
            objectives,
            seqs: vec![],
            frames: None,
            table: Some(table.to_path_buf()),
            backend: Backend::Cpu,
            mct_samples: 8,
            mct_repeats: 3,
            calibration: calibrate::CalibrationParams::default(),
            independent: false,
            tracker: TrackerConfig::default(),
        }
    }

    /// The scorer these settings describe (loads and decodes the sequences).
    pub fn scorer(&self) -> Result<Box<dyn Scorer>> {
        if let Some(t) = &self.table {
            return Ok(Box::new(TableScorer { table: table::read_map(t)?, source: t.clone() }));
        }
        let seqs = load_all(&self.seqs, self.frames)?;
        let mut st = Study::new(seqs, self.tracker.clone(), self.backend, self.objectives.cost.is_mct());
        if self.objectives.cost == CostMode::Calibrated {
            st = st.with_calibration(self.calibration);
        }
        st.mct_samples = self.mct_samples;
        st.mct_repeats = self.mct_repeats;
        st.independent = self.independent;
        Ok(Box::new(st))
    }
}

fn load_all(paths: &[PathBuf], frames: Option<usize>) -> Result<Vec<scoring::LoadedSeq>> {
    if paths.is_empty() {
        return Err(Error::input("give at least one sequence (or --objectives-table FILE)"));
    }
    paths.iter().map(|p| scoring::load_sequence(p, frames)).collect()
}

#[derive(Subcommand)]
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
    /// Elite size E for selection 1 and 3 (default 8).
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
    #[arg(long, default_value_t = calibrate::CalibrationParams::default().first)]
    pub mct_first: usize,
    /// ...then one in N.
    #[arg(long, default_value_t = calibrate::CalibrationParams::default().every)]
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
    #[arg(long, default_value_t = scoring::DEFAULT_PASS_SIZE)]
    pub pass_size: usize,
    /// GPU population passes: groups of trackers whose engine calls are made
    /// separately, so one group's GPU call overlaps the others' CPU work (more calls in
    /// all). Changes speed only, never a result.
    #[arg(long, default_value_t = 1)]
    pub pass_groups: usize,
    /// Memory for what population passes keep of each frame between generations
    /// (working frames, whole-frame feature images), MiB; 0 recomputes them every pass.
    /// Changes speed only, never a result.
    #[arg(long, default_value_t = scoring::DEFAULT_PREP_BUDGET >> 20)]
    pub prep_mb: usize,
    /// Grid step of candidate windows, px (tracker setting).
    #[arg(long, default_value_t = 2)]
    pub step: u32,
    /// Tracker whose descriptor is optimised: `improved` (default, what `track` runs)
    /// or `original` (the original work's tracker, as in its study).
    #[arg(long, default_value = "improved")]
    pub mode: crate::tracker::Mode,
    /// Improved-mode tracker gene NAME=VALUE held fixed during the study (repeatable).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub set: Vec<String>,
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
            p.population = n;
        }
        if let Some(e) = self.elite {
            p.elite = e;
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
            calibration: calibrate::CalibrationParams { first: self.mct_first.max(1), every: self.mct_every.max(1) },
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

/// Result of a generational run.
#[derive(Clone, Debug)]
pub struct GaOutcome {
    pub cache: Cache,
    pub population: Vec<FeatureSet>,
    /// generations evaluated
    pub generations: usize,
    /// distinct evaluations after each generation
    pub history: Vec<usize>,
    pub stopped_by_quality: bool,
}

/// The random stream of generation `gen` (depends only on seed and generation).
pub fn gen_rng(seed: u64, gen: usize) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ ((gen as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15)))
}

/// Options of [`run_ga`] beyond the settings.
#[derive(Default)]
pub struct GaOptions<'a> {
    pub out: Option<&'a Path>,
    pub resume: Option<(checkpoint::Checkpoint, Cache)>,
    pub progress: bool,
    pub plots: bool,
    /// stop after this generation has been checkpointed (simulates an interruption)
    pub stop_after: Option<usize>,
}

/// Runs NPGA, NSGA-II, PSA or random search for `s.generations` generations (or until
/// the quality point is met), evaluating through the cache.
pub fn run_ga(s: &Settings, scorer: &mut dyn Scorer, o: GaOptions) -> Result<GaOutcome> {
    let obj = s.objectives;
    let n = s.npga.population;
    let (mut gen, mut pop, mut psa_state, mut cache, mut history, mut skip_eval) = match o.resume {
        Some((cp, cache)) => {
            if let Some(t) = cp.timing {
                scorer.resume_timing(t);
            }
            (cp.generation, cp.population, cp.psa, cache, cp.history, true)
        }
        None => {
            let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
            let pop = random_population(n, &mut rng);
            let psa = (s.algorithm == Algorithm::Psa).then(|| psa::PsaState::new(pop.len(), &mut rng));
            (0, pop, psa, Cache::default(), Vec::new(), false)
        }
    };
    let bar = if o.progress {
        crate::progress_bar(Some(s.generations as u64), s.algorithm.name())
    } else {
        indicatif::ProgressBar::hidden()
    };
    if skip_eval {
        scorer.restore(&cache.records());
    }
    bar.set_position(gen as u64 + skip_eval as u64);
    let mut stopped_by_quality = false;
    loop {
        let recs = cache.evaluate(scorer, &pop, &mut |_| {})?;
        let pts: Vec<[f64; 2]> = recs.iter().map(|r| obj.point(r)).collect();
        let an = npga::analyse(&pts, s.npga.niche_radius);
        if !skip_eval {
            history.push(cache.order.len());
            if let Some(dir) = o.out {
                report::write_generation_csv(&dir.join(format!("gen_{gen:03}.csv")), &recs, &an, &obj)?;
                if o.plots {
                    report::plot_nos(&dir.join(format!("gen_{gen:03}.png")), gen, &an, s.npga.niche_radius, &obj)?;
                }
            }
            bar.inc(1);
            bar.set_message(format!("{} ({} evaluations)", s.algorithm.name(), cache.order.len()));
        }
        let quality = s.quality.map_or(false, |q| npga::quality_met(&an, q));
        let done = gen + 1 >= s.generations || quality;
        if !skip_eval {
            if let Some(dir) = o.out {
                let cp = checkpoint::Checkpoint {
                    version: checkpoint::VERSION,
                    settings: s.clone(),
                    generation: gen,
                    population: pop.clone(),
                    psa: psa_state.clone(),
                    history: history.clone(),
                    finished: done,
                    shard: None,
                    timing: scorer.timing(),
                };
                checkpoint::save(dir, &cp, &cache)?;
            }
            if o.stop_after == Some(gen) {
                break;
            }
        }
        skip_eval = false;
        if done {
            stopped_by_quality = quality;
            break;
        }
        let mut rng = gen_rng(s.seed, gen);
        pop = {
            let mut eval = |sets: &[FeatureSet]| -> Result<Vec<[f64; 2]>> {
                Ok(cache.evaluate(scorer, sets, &mut |_| {})?.iter().map(|r| obj.point(r)).collect())
            };
            match s.algorithm {
                Algorithm::Npga => npga::next_generation(&s.npga, &pop, &pts, &mut rng),
                Algorithm::Nsga2 => nsga2::step(&pop, &mut eval, &mut rng)?,
                Algorithm::Psa => {
                    let st = psa_state
                        .get_or_insert_with(|| psa::PsaState::new(pop.len(), &mut gen_rng(s.seed ^ 0x5053_4100, 0)));
                    let scale_pts: Vec<[f64; 2]> = pts.clone();
                    let scale = move || {
                        let mut r = [1e-12f64; 2];
                        for k in 0..2 {
                            let lo = scale_pts.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min);
                            let hi = scale_pts.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max);
                            r[k] = (hi - lo).max(1e-12);
                        }
                        r
                    };
                    psa::step(&pop, st, &mut eval, &scale, &mut rng)?
                }
                Algorithm::Random => {
                    let total = all_descriptors(MIN_GENES).len();
                    let mut next = Vec::with_capacity(n);
                    while next.len() < n && cache.map.len() + next.len() < total {
                        let c = random_chromosome(&mut rng);
                        if !cache.map.contains_key(&c) && !next.contains(&c) {
                            next.push(c);
                        }
                    }
                    if next.is_empty() {
                        next = pop.clone();
                    }
                    next
                }
                Algorithm::Exhaustive => return Err(Error::input("exhaustive is not a generational algorithm")),
            }
        };
        gen += 1;
    }
    bar.finish_and_clear();
    Ok(GaOutcome { cache, population: pop, generations: gen + 1, history, stopped_by_quality })
}

/// Distinct evaluations until every member of `exact` had been evaluated (None if some never was).
pub fn evaluations_to_find(order: &[FeatureSet], exact: &[FeatureSet]) -> Option<usize> {
    let mut last = 0;
    for e in exact {
        last = last.max(order.iter().position(|s| s == e)? + 1);
    }
    Some(last)
}

/// The reference point used for hypervolumes against a table: the worst cost and the
/// worst accuracy over the whole table (its nadir over all descriptors).
pub fn table_reference(all: &[Record], obj: &Objectives) -> [f64; 2] {
    let pts: Vec<[f64; 2]> = all.iter().map(|r| obj.point(r)).filter(|p| p[0] < 1e299 && p[1] < 1e299).collect();
    [
        pts.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max),
        pts.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max),
    ]
}

pub fn front_hypervolume(recs: &[Record], obj: &Objectives, r: [f64; 2]) -> f64 {
    let pts: Vec<[f64; 2]> = recs.iter().map(|x| obj.point(x)).collect();
    hypervolume(&pts, r)
}

/// One algorithm's results in comparison mode.
#[derive(Clone, Debug, Serialize)]
pub struct CompareRow {
    pub algorithm: String,
    pub seed: u64,
    pub evaluations: usize,
    pub evaluations_to_full_front: Option<usize>,
    pub front_found: usize,
    pub hypervolume: f64,
    pub hypervolume_fraction: f64,
}

/// Runs every comparison algorithm with `seeds` seeds on the table of `base`.
pub fn compare(base: &Settings, seeds: usize) -> Result<(Vec<CompareRow>, f64, [f64; 2], usize)> {
    let tpath = base.table.clone().ok_or_else(|| Error::input("--compare needs --objectives-table FILE"))?;
    let tab = table::read_map(&tpath)?;
    let all: Vec<Record> = tab.values().cloned().collect();
    let obj = base.objectives;
    let pts: Vec<[f64; 2]> = all.iter().map(|r| obj.point(r)).collect();
    let exact: Vec<FeatureSet> = nondominated(&pts).into_iter().map(|i| all[i].set).collect();
    let rp = table_reference(&all, &obj);
    let exact_hv = hypervolume(&pts, rp);
    let mut rows = Vec::new();
    for alg in [Algorithm::Npga, Algorithm::Nsga2, Algorithm::Psa, Algorithm::Random] {
        for seed in 0..seeds as u64 {
            let s = Settings { algorithm: alg, seed, ..base.clone() };
            let mut sc = TableScorer { table: tab.clone(), source: tpath.clone() };
            let out = run_ga(&s, &mut sc, GaOptions::default())?;
            let recs = out.cache.records();
            let hv = front_hypervolume(&recs, &obj, rp);
            let found = exact.iter().filter(|e| out.cache.map.contains_key(e)).count();
            rows.push(CompareRow {
                algorithm: alg.name().into(),
                seed,
                evaluations: out.cache.order.len(),
                evaluations_to_full_front: evaluations_to_find(&out.cache.order, &exact),
                front_found: found,
                hypervolume: hv,
                hypervolume_fraction: if exact_hv > 0.0 { hv / exact_hv } else { 1.0 },
            });
        }
    }
    Ok((rows, exact_hv, rp, exact.len()))
}

fn median_opt(mut v: Vec<Option<usize>>) -> Option<usize> {
    // None (never found) sorts last, as infinity
    v.sort_by_key(|x| x.unwrap_or(usize::MAX));
    v.get(v.len() / 2).copied().flatten()
}

fn write_json<T: Serialize>(p: &Path, v: &T) -> Result<()> {
    let s = serde_json::to_string_pretty(v).map_err(|e| Error::Other(e.to_string()))?;
    std::fs::write(p, s).map_err(|e| Error::io(p, e))
}

#[derive(Serialize)]
struct Summary<'a> {
    algorithm: &'a str,
    settings: &'a Settings,
    mct: &'a str,
    generations: usize,
    evaluations: usize,
    stopped_by_quality: bool,
    front: Vec<report::PickRow>,
    picks: &'a [report::PickRow],
    hypervolume: Option<serde_json::Value>,
    evaluation_set: Vec<serde_json::Value>,
    #[serde(skip_serializing_if = "Option::is_none")]
    cost_model: Option<serde_json::Value>,
    #[serde(skip_serializing_if = "Option::is_none")]
    timing: Option<scoring::StudyTiming>,
}

const MCT_MODEL_NOTE: &str = "MCT = calibrated cost model: a linear model (constant, per-feature costs, d^2, counted work) fitted to the MCTs measured (standalone per-frame tracking time, as under --cost measured) for the first genotypes and then one in several, predicting the others; every member of the final front is measured; summary.json's cost_model has its coefficients and errors";
const MCT_NOTE: &str = "MCT = standalone per-frame tracking time on the chosen backend: median over repeats of the mean step time at frames sampled evenly over each sequence, the tracker set on the descriptor's own previous box; measured one descriptor at a time and cached per genotype";

/// Writes the final reports and prints the front; returns the picks.
fn finish(
    s: &Settings,
    all: &[Record],
    out: Option<&Path>,
    plots: bool,
    a: &OptimizeArgs,
    header: &str,
    cost_model: Option<&calibrate::Calibration>,
    mut summary_extra: impl FnMut(&mut Summary) -> Result<()>,
) -> Result<()> {
    let obj = s.objectives;
    let ff = report::final_front(all, &obj, a.cost_budget, a.error_budget);
    println!("{header}");
    println!("Pareto front ({} of {} evaluated descriptors):", ff.front.len(), all.len());
    print!("{}", report::front_table(&ff.front, &obj));
    for p in &ff.picks {
        println!(
            "pick ({}): {}  cost {:.4}  accuracy {:.4}  CLE {:.2}  AUC {:.3}{}",
            p.why,
            p.features,
            p.cost,
            p.accuracy,
            p.cle,
            p.auc,
            if p.collapsed { "  COLLAPSED" } else { "" }
        );
    }
    if s.objectives.cost == CostMode::Measured && s.table.is_none() {
        println!("note: {MCT_NOTE}");
    }
    if let Some(c) = cost_model {
        println!("note: {MCT_MODEL_NOTE}");
        println!("note: {}; the front's MCTs are measured", c.summary_line());
    }
    let mut evals = Vec::new();
    if !a.eval.is_empty() && !ff.picks.is_empty() {
        let seqs = load_all(&a.eval, a.frames)?;
        let names: Vec<String> = seqs.iter().map(|q| q.name.clone()).collect();
        let mut st = Study::new(seqs, s.tracker.clone(), s.backend, s.objectives.cost.is_mct());
        st.mct_samples = s.mct_samples;
        st.mct_repeats = s.mct_repeats;
        let sets: Vec<FeatureSet> = ff.picks.iter().map(|p| FeatureSet::parse(&p.bits)).collect::<Result<_>>()?;
        let mut uniq = sets.clone();
        uniq.sort();
        uniq.dedup();
        let recs = st.score(&uniq, &mut |_| {})?;
        println!("evaluation set ({}):", names.join(", "));
        for p in &ff.picks {
            let r = recs.iter().find(|r| r.set.bit_string() == p.bits).unwrap();
            println!(
                "  {} ({}): train accuracy {:.4} -> eval accuracy {:.4}, eval cost {:.4}, CLE {:.2}, P@20 {:.3}, AUC {:.3}{}",
                p.features,
                p.why,
                p.accuracy,
                obj.accuracy(r),
                obj.cost(r),
                r.cle,
                r.p20,
                r.auc,
                if r.collapsed { " COLLAPSED" } else { "" }
            );
            evals.push(serde_json::json!({"pick": p.why, "features": p.features, "sequences": names, "eval": report::pick_row("eval", r, &obj)}));
        }
    }
    if let Some(dir) = out {
        report::write_front_csv(&dir.join("front.csv"), &ff.front, &obj)?;
        if plots {
            let knee = ff.picks.first().and_then(|p| ff.front.iter().find(|r| r.set.bit_string() == p.bits));
            report::plot_front(
                &dir.join("front.png"),
                all,
                &ff.front,
                knee,
                &obj,
                &format!("{}: Pareto front", s.algorithm.name()),
            )?;
        }
        let mut sm = Summary {
            algorithm: s.algorithm.name(),
            settings: s,
            mct: if s.objectives.cost == CostMode::Calibrated {
                MCT_MODEL_NOTE
            } else if s.objectives.cost.is_mct() {
                MCT_NOTE
            } else {
                "counted work units (candidates x d^2 + region pixels x d(d+1)/2 per frame)"
            },
            generations: 0,
            evaluations: all.len(),
            stopped_by_quality: false,
            front: ff.front.iter().map(|r| report::pick_row("front", r, &obj)).collect(),
            picks: &ff.picks,
            hypervolume: None,
            evaluation_set: evals,
            cost_model: cost_model.map(|c| c.report()),
            timing: None,
        };
        summary_extra(&mut sm)?;
        write_json(&dir.join("summary.json"), &sm)?;
        println!("reports in {}", dir.display());
    }
    Ok(())
}

fn hv_report(s: &Settings, recs: &[Record]) -> Result<Option<serde_json::Value>> {
    let Some(t) = &s.table else { return Ok(None) };
    let all: Vec<Record> = table::read_map(t)?.into_values().collect();
    let obj = s.objectives;
    let rp = table_reference(&all, &obj);
    let exact = front_hypervolume(&all, &obj, rp);
    let got = front_hypervolume(recs, &obj, rp);
    println!(
        "hypervolume {:.6e} of the exact front's {:.6e} ({:.4}), reference point ({}, {}) = the table's worst {} and worst {}",
        got,
        exact,
        if exact > 0.0 { got / exact } else { 1.0 },
        rp[0],
        rp[1],
        obj.cost_label(),
        obj.accuracy_label()
    );
    Ok(Some(
        serde_json::json!({"found": got, "exact": exact, "fraction": if exact > 0.0 { got / exact } else { 1.0 }, "reference": rp}),
    ))
}

pub fn cmd_optimize(a: &OptimizeArgs) -> Result<()> {
    scoring::set_prep_budget(a.prep_mb.saturating_mul(1 << 20));
    let (s, resume) = match &a.resume {
        Some(dir) => {
            let (cp, cache) = checkpoint::load(dir)?;
            (cp.settings.clone(), Some((cp, cache)))
        }
        None => (a.settings()?, None),
    };
    let out: Option<PathBuf> = a.resume.clone().or_else(|| a.out.clone());
    if let Some(d) = &out {
        std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
    }
    let plots = !a.no_plots;
    if let Some(k) = a.compare {
        let (rows, exact_hv, rp, nfront) = compare(&s, k.max(1))?;
        println!("comparison on {} ({} seeds, N {}, {} generations; exact front {} members, HV {:.6e}, reference point ({}, {}))", s.table.as_ref().unwrap().display(), k, s.npga.population, s.generations, nfront, exact_hv, rp[0], rp[1]);
        println!(
            "{:<8} {:>22} {:>14} {:>12} {:>10}",
            "alg", "median evals to front", "found (all)", "median HV", "HV frac"
        );
        for alg in ["npga", "nsga2", "psa", "random"] {
            let r: Vec<&CompareRow> = rows.iter().filter(|x| x.algorithm == alg).collect();
            let med = median_opt(r.iter().map(|x| x.evaluations_to_full_front).collect());
            let mut hv: Vec<f64> = r.iter().map(|x| x.hypervolume).collect();
            hv.sort_by(f64::total_cmp);
            let full = r.iter().filter(|x| x.evaluations_to_full_front.is_some()).count();
            println!(
                "{:<8} {:>22} {:>14} {:>12.6e} {:>10.4}",
                alg,
                med.map(|m| m.to_string()).unwrap_or("not found".into()),
                format!("{full}/{}", r.len()),
                hv[hv.len() / 2],
                hv[hv.len() / 2] / exact_hv.max(1e-300)
            );
        }
        if let Some(d) = &out {
            write_json(&d.join("compare.json"), &rows)?;
        }
        return Ok(());
    }
    let mut scorer = s.scorer()?;
    let pass = scoring::PassShape { size: a.pass_size.max(1), groups: a.pass_groups.max(1) };
    if pass.groups > 1 && (s.backend == Backend::Cpu || s.independent || s.table.is_some()) {
        eprintln!("note: --pass-groups {} applies to GPU population passes; this run has none", pass.groups);
    }
    scorer.set_pass(pass);
    if s.algorithm == Algorithm::Exhaustive {
        let resumed_shard = resume.as_ref().and_then(|r| r.0.shard);
        let shard = match (&a.shard, resumed_shard) {
            (Some(x), _) => exhaustive::Shard::parse(x)?,
            (None, Some(sh)) => sh,
            (None, None) => exhaustive::Shard::whole(),
        };
        if let (Some(x), Some(sh)) = (&a.shard, resumed_shard) {
            if exhaustive::Shard::parse(x)? != sh {
                return Err(Error::input(format!(
                    "--shard {x} differs from the checkpoint's shard {}/{}",
                    sh.index, sh.count
                )));
            }
        }
        let cache = match resume {
            Some((cp, cache)) => {
                if let Some(t) = cp.timing {
                    scorer.resume_timing(t);
                }
                cache
            }
            None => Cache::default(),
        };
        let t0 = std::time::Instant::now();
        let recs = exhaustive::run(&s, shard, scorer.as_mut(), cache, out.as_deref(), pass.size, true)?;
        let secs = t0.elapsed().as_secs_f64();
        let timing = scorer.timing();
        if let Some(t) = &timing {
            println!("{}", t.line());
        }
        let header = format!(
            "exhaustive: shard {}/{}, {} descriptors scored in {:.1} s",
            shard.index,
            shard.count,
            recs.len(),
            secs
        );
        if shard.count > 1 {
            println!("{header}; merge the shards with `covtrack merge DIR... --out DIR`");
            return Ok(());
        }
        return finish(&s, &recs, out.as_deref(), plots, a, &header, None, |sm| {
            sm.timing = timing;
            Ok(())
        });
    }
    if a.shard.is_some() {
        return Err(Error::input("--shard applies to --algorithm exhaustive"));
    }
    let t0 = std::time::Instant::now();
    let o = run_ga(
        &s,
        scorer.as_mut(),
        GaOptions { out: out.as_deref(), resume, progress: true, plots, stop_after: None },
    )?;
    let mut cache = o.cache;
    confirm_front(&s, scorer.as_mut(), &mut cache, a)?;
    if let Some(dir) = &out {
        table::write(&dir.join("cache.csv"), &cache.records())?;
    }
    let secs = t0.elapsed().as_secs_f64();
    let recs = cache.records();
    let header = format!(
        "{}: {} generations, {} distinct evaluations, {:.1} s{}",
        s.algorithm.name(),
        o.generations,
        cache.order.len(),
        secs,
        if o.stopped_by_quality { " (quality point reached)" } else { "" }
    );
    let hv = hv_report(&s, &recs)?;
    let timing = scorer.timing();
    if let Some(t) = &timing {
        println!("{}", t.line());
    }
    finish(&s, &recs, out.as_deref(), plots, a, &header, scorer.cost_model(), |sm| {
        sm.timing = timing;
        sm.generations = o.generations;
        sm.stopped_by_quality = o.stopped_by_quality;
        sm.hypervolume = hv.clone();
        Ok(())
    })
}

/// Measures the MCT of the final front's members whose MCT the cost model predicted,
/// until the front (where the knee and budget picks lie) holds measured members only: a
/// measured member may drop off the front and let a predicted one on.
pub fn confirm_front(s: &Settings, scorer: &mut dyn Scorer, cache: &mut Cache, a: &OptimizeArgs) -> Result<()> {
    loop {
        let recs = cache.records();
        let ff = report::final_front(&recs, &s.objectives, a.cost_budget, a.error_budget);
        let todo: Vec<FeatureSet> =
            ff.front.iter().filter(|r| r.mct_src == chromosome::MctSource::Model).map(|r| r.set).collect();
        if todo.is_empty() {
            return Ok(());
        }
        let got = scorer.confirm(&todo)?;
        if got.is_empty() {
            return Ok(());
        }
        for r in got {
            let old = cache.map.get_mut(&r.set).expect("confirmed a cached genotype");
            // a member none of whose steps could be timed has no MCT (as when measured)
            if r.mct_src == chromosome::MctSource::Measured {
                *old = Record { mct_ms: r.mct_ms, mct_src: r.mct_src, ..old.clone() };
            } else {
                old.mct_ms = f64::NAN;
                old.mct_src = chromosome::MctSource::None;
            }
        }
    }
}

pub fn cmd_merge(m: &MergeArgs) -> Result<()> {
    let (s, recs) = exhaustive::merge(&m.dirs)?;
    std::fs::create_dir_all(&m.out).map_err(|e| Error::io(&m.out, e))?;
    table::write(&m.out.join("objectives.csv"), &recs)?;
    let info =
        exhaustive::ShardInfo { settings: s.clone(), shard: exhaustive::Shard::whole(), descriptors: recs.len() };
    write_json(&m.out.join("shard.json"), &info)?;
    let obj = s.objectives;
    let ff = report::final_front(&recs, &obj, None, None);
    report::write_front_csv(&m.out.join("front.csv"), &ff.front, &obj)?;
    if !m.no_plots {
        let knee = ff.picks.first().and_then(|p| ff.front.iter().find(|r| r.set.bit_string() == p.bits));
        report::plot_front(
            &m.out.join("front.png"),
            &recs,
            &ff.front,
            knee,
            &obj,
            "exact Pareto front (merged shards)",
        )?;
    }
    println!(
        "merged {} shards: {} descriptors -> {}",
        m.dirs.len(),
        recs.len(),
        m.out.join("objectives.csv").display()
    );
    print!("{}", report::front_table(&ff.front, &obj));
    Ok(())
}

/// Entry point from the CLI.
pub fn run(c: &OptCmd) -> Result<()> {
    match c {
        OptCmd::Optimize(a) => cmd_optimize(a),
        OptCmd::Merge(m) => cmd_merge(m),
    }
}
