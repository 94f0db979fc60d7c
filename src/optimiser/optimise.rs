//! One optimisation from its settings to its reports ([`optimise`]: the scorer, the
//! algorithm's run, generational or exhaustive, the front's MCTs confirmed, the final
//! reports), and the merge of exhaustive shards ([`merge_shards`]).

use super::algorithms::exhaustive;
use super::checkpoint;
use super::compare::run_compare;
use super::driver::{run_ga, GaOptions};
use super::objectives::{MctSource, Record};
use super::problem::{PassShape, Scorer};
use super::report;
use super::scoring::cache::Cache;
use super::settings::{Algorithm, Settings};
use super::summary::{finish, hv_report, write_json, ReportOptions};
use super::table;
use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use std::path::{Path, PathBuf};

/// How a run reports and is cut, beyond its [`Settings`] (none of it changes a record).
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// reports and checkpoints go here
    pub out: Option<PathBuf>,
    pub plots: bool,
    /// comparison mode with this many seeds (see [`super::compare`])
    pub compare: Option<usize>,
    /// most chromosomes per population pass, and GPU pass groups
    pub pass_size: usize,
    pub pass_groups: usize,
    /// `i/n`: score only shard `i` of `n` (exhaustive)
    pub shard: Option<String>,
    /// the picks and their evaluation
    pub report: ReportOptions,
}

/// Most descriptors an exhaustive run scores (all 1981 of the 11 colour features; the
/// 4194050 of the 22 RGB-D features are refused with the count).
pub const EXHAUSTIVE_MAX: u64 = 100_000;

/// The chromosome length of run `s`: the whole catalogue (22) when every training
/// sequence is RGB-D, else the 11 colour features; an objectives table gives its own
/// (the width of its bit strings).
pub fn run_genes(s: &Settings) -> Result<usize> {
    if let Some(t) = &s.table {
        let map = table::read_map(t)?;
        let wide = map.keys().any(|k| k.has_depth());
        return Ok(if wide { FeatureSet::catalogue_len() } else { crate::features::COLOUR_FEATURES });
    }
    let mut all = !s.seqs.is_empty();
    for p in &s.seqs {
        all &= crate::sequence::Sequence::open(p)?.has_depth();
    }
    Ok(if all { FeatureSet::catalogue_len() } else { crate::features::COLOUR_FEATURES })
}

/// Runs the optimisation `s` (resuming from `resume`), writing reports as `a` says.
pub fn optimise(s: &Settings, resume: Option<(checkpoint::Checkpoint, Cache)>, a: &RunOptions) -> Result<()> {
    let out = a.out.clone();
    if let Some(d) = &out {
        std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
    }
    let plots = a.plots;
    // the chromosome: all 22 features when every sequence is RGB-D, else the colour 11
    let n = run_genes(s)?;
    let _genes = super::chromosome::use_genes(n);
    if s.algorithm == Algorithm::Exhaustive {
        let count = super::chromosome::count_descriptors(n, super::chromosome::MIN_GENES);
        if count > EXHAUSTIVE_MAX {
            return Err(Error::input(format!(
                "--algorithm exhaustive over {n} features would score 2^{n} - 1 = {} descriptors ({count} of at \
                 least {} features), more than the {EXHAUSTIVE_MAX} it can finish; use a GA (npga, nsga2), psa or \
                 random",
                (1u64 << n) - 1,
                super::chromosome::MIN_GENES
            )));
        }
    }
    if let Some(k) = a.compare {
        return run_compare(s, k, out.as_deref());
    }
    let mut scorer = s.scorer()?;
    let pass = PassShape { size: a.pass_size.max(1), groups: a.pass_groups.max(1) };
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
        let recs = exhaustive::run(s, shard, scorer.as_mut(), cache, out.as_deref(), pass.size, true)?;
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
        return finish(s, &recs, out.as_deref(), plots, &a.report, &header, None, |sm| {
            sm.timing = timing;
            Ok(())
        });
    }
    if a.shard.is_some() {
        return Err(Error::input("--shard applies to --algorithm exhaustive"));
    }
    let t0 = std::time::Instant::now();
    let o =
        run_ga(s, scorer.as_mut(), GaOptions { out: out.as_deref(), resume, progress: true, plots, stop_after: None })?;
    let mut cache = o.cache;
    confirm_front(s, scorer.as_mut(), &mut cache, &a.report)?;
    if let Some(dir) = &out {
        table::write(&dir.join("cache.csv"), &cache.records())?;
    }
    let secs = t0.elapsed().as_secs_f64();
    let recs = cache.records();
    let header = format!(
        "{}: {} generations, {} distinct evaluations ({:.4}% of the 2^{} - 1 descriptors), {:.1} s{}",
        s.algorithm.name(),
        o.generations,
        cache.order.len(),
        100.0 * cache.order.len() as f64 / ((1u64 << n) - 1) as f64,
        n,
        secs,
        if o.stopped_by_quality { " (quality point reached)" } else { "" }
    );
    let hv = hv_report(s, &recs)?;
    let timing = scorer.timing();
    if let Some(t) = &timing {
        println!("{}", t.line());
    }
    finish(s, &recs, out.as_deref(), plots, &a.report, &header, scorer.cost_model(), |sm| {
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
pub fn confirm_front(s: &Settings, scorer: &mut dyn Scorer, cache: &mut Cache, a: &ReportOptions) -> Result<()> {
    loop {
        let recs = cache.records();
        let ff = report::final_front(&recs, &s.objectives, a.cost_budget, a.error_budget);
        let todo: Vec<FeatureSet> = ff.front.iter().filter(|r| r.mct_src == MctSource::Model).map(|r| r.set).collect();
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
            if r.mct_src == MctSource::Measured {
                *old = Record { mct_ms: r.mct_ms, mct_src: r.mct_src, ..old.clone() };
            } else {
                old.mct_ms = f64::NAN;
                old.mct_src = MctSource::None;
            }
        }
    }
}

/// Combines the outputs of exhaustive shard runs `dirs` into `out` (table, shard
/// description, front, plot unless `!plots`).
pub fn merge_shards(dirs: &[PathBuf], out: &Path, plots: bool) -> Result<()> {
    let (s, recs) = exhaustive::merge(dirs)?;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    table::write(&out.join("objectives.csv"), &recs)?;
    let info =
        exhaustive::ShardInfo { settings: s.clone(), shard: exhaustive::Shard::whole(), descriptors: recs.len() };
    write_json(&out.join("shard.json"), &info)?;
    let obj = s.objectives;
    let ff = report::final_front(&recs, &obj, None, None);
    report::write_front_csv(&out.join("front.csv"), &ff.front, &obj)?;
    if plots {
        let knee = ff
            .picks
            .first()
            .and_then(|p| ff.front.iter().find(|r| crate::optimiser::chromosome::bits(r.set) == p.bits));
        report::plot_front(&out.join("front.png"), &recs, &ff.front, knee, &obj, "exact Pareto front (merged shards)")?;
    }
    println!("merged {} shards: {} descriptors -> {}", dirs.len(), recs.len(), out.join("objectives.csv").display());
    print!("{}", report::front_table(&ff.front, &obj));
    Ok(())
}
