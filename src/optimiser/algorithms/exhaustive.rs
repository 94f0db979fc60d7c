//! The exact front: `--algorithm exhaustive` scores every descriptor with at least 3 of
//! the catalogue's features (1981 for 11 features), optionally only shard `i` of `n`
//! (descriptors whose index in bit order is `i mod n`), and writes `objectives.csv`
//! (sorted by bits) and `shard.json`. `covtrack merge DIR...` checks that the shards
//! come from the same settings and cover every descriptor exactly once, and writes the
//! merged table, identical to a one-run table (bit for bit in counted cost mode).

use super::ask_tell::AskTell;
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use crate::optimiser::checkpoint;
use crate::optimiser::objectives::Record;
use crate::optimiser::problem::Scorer;
use crate::optimiser::scoring::cache::Cache;
use crate::optimiser::settings::Settings;
pub use crate::optimiser::settings::Shard;
use crate::optimiser::table;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ShardInfo {
    pub settings: Settings,
    pub shard: Shard,
    pub descriptors: usize,
}

/// The exhaustive enumeration behind the ask/tell interface: asks for the descriptors
/// not evaluated yet, `chunk` at a time (one population pass each), in bit order.
pub struct Exhaustive {
    todo: Vec<FeatureSet>,
    chunk: usize,
    next: usize,
}

impl AskTell for Exhaustive {
    fn ask(&mut self) -> Option<Vec<FeatureSet>> {
        let c = self.todo.get(self.next..)?.iter().take(self.chunk).copied().collect::<Vec<_>>();
        self.next += c.len();
        (!c.is_empty()).then_some(c)
    }

    fn tell(&mut self, _pts: &[[f64; 2]]) {}
}

/// Scores the shard's descriptors in chunks (`chunk` per population pass), resuming
/// from `cache` and checkpointing to `out` after each chunk. Returns the records
/// sorted by bits.
pub fn run(
    settings: &Settings,
    shard: Shard,
    scorer: &mut dyn Scorer,
    mut cache: Cache,
    out: Option<&Path>,
    chunk: usize,
    progress: bool,
) -> Result<Vec<Record>> {
    let sets = shard.sets();
    let todo: Vec<FeatureSet> = sets.iter().copied().filter(|s| !cache.map.contains_key(s)).collect();
    let bar = if progress {
        crate::progress_bar(Some(scorer.units(todo.len())), "exhaustive")
    } else {
        indicatif::ProgressBar::hidden()
    };
    let mut alg = Exhaustive { todo, chunk: chunk.max(1), next: 0 };
    while let Some(c) = alg.ask() {
        let recs = cache.evaluate(scorer, &c, &mut |k| bar.inc(k))?;
        alg.tell(&recs.iter().map(|r| settings.objectives.point(r)).collect::<Vec<_>>());
        if let Some(dir) = out {
            let cp = checkpoint::Checkpoint {
                version: checkpoint::VERSION,
                settings: settings.clone(),
                generation: 0,
                population: Vec::new(),
                psa: None,
                history: vec![cache.order.len()],
                finished: false,
                shard: Some(shard),
                timing: scorer.timing(),
            };
            checkpoint::save(dir, &cp, &cache)?;
        }
    }
    bar.finish_and_clear();
    let mut recs: Vec<Record> = sets.iter().map(|s| cache.map[s].clone()).collect();
    recs.sort_by_key(|r| r.set.0);
    if let Some(dir) = out {
        table::write(&dir.join("objectives.csv"), &recs)?;
        let info = ShardInfo { settings: settings.clone(), shard, descriptors: recs.len() };
        let p = dir.join("shard.json");
        std::fs::write(&p, serde_json::to_string_pretty(&info)?).map_err(|e| Error::io(&p, e))?;
    }
    Ok(recs)
}

/// Combines shard outputs into the one-run table (sorted by bits).
pub fn merge(dirs: &[PathBuf]) -> Result<(Settings, Vec<Record>)> {
    if dirs.is_empty() {
        return Err(Error::input("merge: give the shard output folders"));
    }
    let mut first: Option<(PathBuf, ShardInfo)> = None;
    let mut seen = Vec::new();
    let mut recs: Vec<Record> = Vec::new();
    for d in dirs {
        let p = d.join("shard.json");
        let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
        let info: ShardInfo = serde_json::from_str(&text)
            .map_err(|e| Error::file(&p, Some(e.line()), format!("not a shard description: {e}")))?;
        if let Some((fp, f)) = &first {
            if f.settings != info.settings {
                return Err(Error::file(
                    &p,
                    None,
                    format!("settings differ from {} (shards must come from the same command)", fp.display()),
                ));
            }
            if f.shard.count != info.shard.count {
                return Err(Error::file(
                    &p,
                    None,
                    format!(
                        "shard {}/{} does not match {}/{} of {}",
                        info.shard.index,
                        info.shard.count,
                        f.shard.index,
                        f.shard.count,
                        fp.display()
                    ),
                ));
            }
        }
        if seen.contains(&info.shard.index) {
            return Err(Error::file(&p, None, format!("shard {}/{} given twice", info.shard.index, info.shard.count)));
        }
        seen.push(info.shard.index);
        let t = table::read(&d.join("objectives.csv"))?;
        let want = info.shard.sets();
        let got: Vec<FeatureSet> = t.iter().map(|r| r.set).collect();
        if got.len() != want.len() || !want.iter().all(|s| got.contains(s)) {
            return Err(Error::file(
                d.join("objectives.csv"),
                None,
                format!(
                    "has {} descriptors, shard {}/{} needs its {} (unfinished shard?)",
                    got.len(),
                    info.shard.index,
                    info.shard.count,
                    want.len()
                ),
            ));
        }
        recs.extend(t);
        if first.is_none() {
            first = Some((d.clone(), info));
        }
    }
    let (_, f) = first.unwrap();
    let missing: Vec<usize> = (0..f.shard.count).filter(|i| !seen.contains(i)).collect();
    if !missing.is_empty() {
        return Err(Error::input(format!("merge: shards {missing:?} of {} are missing", f.shard.count)));
    }
    recs.sort_by_key(|r| r.set.0);
    Ok((f.settings, recs))
}
