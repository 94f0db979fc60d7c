//! The generational driver shared by every generational algorithm ([`run_ga`]): it
//! evaluates each generation's population through the cache, writes the generation's
//! report and checkpoint, checks the quality-point termination, and hands the
//! population to the algorithm (ask/tell) for the next one.

use super::algorithms::npga::{analyse, quality_met};
use super::algorithms::state::PsaState;
use super::algorithms::{gen_rng, generational, Generation};
use super::checkpoint;
use super::chromosome::random_population;
use super::problem::Scorer;
use super::report;
use super::scoring::cache::Cache;
use super::settings::{Algorithm, Settings};
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::Path;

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

/// Runs NPGA, NSGA-II, PSA or random search (behind [`Generational`]) for `s.generations` generations (or until
/// the quality point is met), evaluating through the cache.
pub fn run_ga(s: &Settings, scorer: &mut dyn Scorer, o: GaOptions) -> Result<GaOutcome> {
    let obj = s.objectives;
    let n = s.npga.population;
    let (mut gen, mut pop, psa_state, mut cache, mut history, mut skip_eval) = match o.resume {
        Some((cp, cache)) => {
            if let Some(t) = cp.timing {
                scorer.resume_timing(t);
            }
            (cp.generation, cp.population, cp.psa, cache, cp.history, true)
        }
        None => {
            let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
            let pop = random_population(n, &mut rng);
            let psa = (s.algorithm == Algorithm::Psa).then(|| PsaState::new(pop.len(), &mut rng));
            (0, pop, psa, Cache::default(), Vec::new(), false)
        }
    };
    let mut alg = generational(s, psa_state);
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
        let an = analyse(&pts, s.npga.niche_radius);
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
        let quality = s.quality.is_some_and(|q| quality_met(&an, q));
        let done = gen + 1 >= s.generations || quality;
        if !skip_eval {
            if let Some(dir) = o.out {
                let cp = checkpoint::Checkpoint {
                    version: checkpoint::VERSION,
                    settings: s.clone(),
                    generation: gen,
                    population: pop.clone(),
                    psa: alg.as_ref().and_then(|a| a.state()),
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
        let alg = match &mut alg {
            Some(a) => a,
            None => return Err(Error::input("exhaustive is not a generational algorithm")),
        };
        alg.begin(Generation {
            pop: &pop,
            pts: &pts,
            evaluated: &|c| cache.map.contains_key(c),
            evaluations: cache.map.len(),
            rng: gen_rng(s.seed, gen),
        });
        while let Some(sets) = alg.ask() {
            let pts: Vec<[f64; 2]> = cache.evaluate(scorer, &sets, &mut |_| {})?.iter().map(|r| obj.point(r)).collect();
            alg.tell(&pts);
        }
        pop = alg.next_population();
        gen += 1;
    }
    bar.finish_and_clear();
    Ok(GaOutcome { cache, population: pop, generations: gen + 1, history, stopped_by_quality })
}
