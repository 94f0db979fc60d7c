//! What determines an optimisation's result ([`Settings`], stored in checkpoints and
//! shard descriptions: the algorithm, its parameters, the objectives, the study), and
//! the slice of the exhaustive enumeration a run scores ([`Shard`]).

use super::algorithms::npga::NpgaParams;
use super::chromosome::{all_descriptors, MIN_GENES};
use super::cost_model::CalibrationParams;
use super::objectives::{CostMode, Objectives};
use super::problem::{Scorer, TableScorer};
use super::scoring::load::{load_sequence, LoadedSeq};
use super::study::Study;
use super::table;
use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use crate::tracker::TrackerConfig;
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
    pub calibration: CalibrationParams,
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
            calibration: CalibrationParams::default(),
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
        // RGB-D sequences: each chromosome tracked on its own (the population pass's
        // shared whole-frame images hold colour features only, see `engine::shared`)
        let depth = seqs.iter().any(|q| q.frames.first().is_some_and(|f| f.depth.is_some()));
        let mut st = Study::new(seqs, self.tracker.clone(), self.backend, self.objectives.cost.is_mct());
        if self.objectives.cost == CostMode::Calibrated {
            st = st.with_calibration(self.calibration);
        }
        st.mct_samples = self.mct_samples;
        st.mct_repeats = self.mct_repeats;
        st.independent = self.independent || depth;
        Ok(Box::new(st))
    }
}

/// Loads and decodes `paths` (the first `frames` frames of each when given).
pub fn load_all(paths: &[PathBuf], frames: Option<usize>) -> Result<Vec<LoadedSeq>> {
    if paths.is_empty() {
        return Err(Error::input("give at least one sequence (or --objectives-table FILE)"));
    }
    paths.iter().map(|p| load_sequence(p, frames)).collect()
}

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
