//! Checkpoints: after every generation (GA) or scored chunk (exhaustive), `DIR/checkpoint.json`
//! (settings, generation, population, algorithm state) and `DIR/cache.csv` (every
//! record evaluated so far, in evaluation order) are replaced atomically. `--resume DIR`
//! reloads both and continues; the per-generation random streams depend only on the
//! seed and the generation, so a resumed run ends exactly where an uninterrupted one does.

use super::algorithms::state::PsaState;
use super::objectives::Record;
use super::problem::StudyTiming;
use super::scoring::cache::Cache;
use super::settings::{Settings, Shard};
use super::table;
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const VERSION: u32 = 1;

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Checkpoint {
    pub version: u32,
    pub settings: Settings,
    /// last generation evaluated and reported
    pub generation: usize,
    pub population: Vec<FeatureSet>,
    pub psa: Option<PsaState>,
    /// distinct evaluations after each generation
    pub history: Vec<usize>,
    pub finished: bool,
    /// the shard of an exhaustive run
    #[serde(default)]
    pub shard: Option<Shard>,
    /// where the run's time went so far (a resumed run's summary adds to it)
    #[serde(default)]
    pub timing: Option<StudyTiming>,
}

pub fn save(dir: &Path, cp: &Checkpoint, cache: &Cache) -> Result<()> {
    table::write(&dir.join("cache.csv"), &cache.records())?;
    let p = dir.join("checkpoint.json");
    let tmp = dir.join("checkpoint.json.tmp");
    let s = serde_json::to_string_pretty(cp)?;
    std::fs::write(&tmp, s).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, &p).map_err(|e| Error::io(&p, e))
}

pub fn load(dir: &Path) -> Result<(Checkpoint, Cache)> {
    let p = dir.join("checkpoint.json");
    let text = std::fs::read_to_string(&p).map_err(|e| Error::io(&p, e))?;
    let cp: Checkpoint =
        serde_json::from_str(&text).map_err(|e| Error::checkpoint(&p, format!("not a checkpoint: {e}")))?;
    if cp.version != VERSION {
        return Err(Error::checkpoint(&p, format!("checkpoint version {} (this build reads {VERSION})", cp.version)));
    }
    let recs: Vec<Record> = table::read(&dir.join("cache.csv"))?;
    let mut cache = Cache::default();
    for r in recs {
        cache.insert(r);
    }
    Ok((cp, cache))
}
