//! The exact front: `--algorithm exhaustive` scores every descriptor with at least 3 of
//! the catalogue's features (1981 for 11 features), optionally only shard `i` of `n`
//! (descriptors whose index in bit order is `i mod n`), and writes `objectives.csv`
//! (sorted by bits) and `shard.json`. `covtrack merge DIR...` checks that the shards
//! come from the same settings and cover every descriptor exactly once, and writes the
//! merged table, identical to a one-run table (bit for bit in counted cost mode).

use super::chromosome::{all_descriptors, Record, MIN_GENES};
use super::scoring::{Cache, Scorer};
use super::{checkpoint, table, Settings};
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `i/n` with `0 <= i < n`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    pub fn parse(s: &str) -> Result<Shard> {
        let bad = || Error::input(format!("--shard '{s}' must be i/n with 0 <= i < n (e.g. 0/4)"));
        let (a, b) = s.split_once('/').ok_or_else(bad)?;
        let index: usize = a.trim().parse().map_err(|_| bad())?;
        let count: usize = b.trim().parse().map_err(|_| bad())?;
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    pub fn whole() -> Shard {
        Shard { index: 0, count: 1 }
    }

    pub fn sets(&self) -> Vec<FeatureSet> {
        all_descriptors(MIN_GENES)
            .into_iter()
            .enumerate()
            .filter(|(i, _)| i % self.count == self.index)
            .map(|(_, s)| s)
            .collect()
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ShardInfo {
    pub settings: Settings,
    pub shard: Shard,
    pub descriptors: usize,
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
    for c in todo.chunks(chunk.max(1)) {
        cache.evaluate(scorer, c, &mut |k| bar.inc(k))?;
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
        std::fs::write(&p, serde_json::to_string_pretty(&info).map_err(|e| Error::Other(e.to_string()))?)
            .map_err(|e| Error::io(&p, e))?;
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
