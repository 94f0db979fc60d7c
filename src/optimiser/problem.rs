//! The problem the optimiser solves, as the algorithms see it: a [`Scorer`] turns
//! chromosomes into records (by tracking: [`super::study::Study`]; or from a table of
//! precomputed records: [`TableScorer`]), the objectives are picked from the records
//! ([`super::objectives::Objectives`]). Also how population passes are cut
//! ([`PassShape`]) and where a study's time went ([`StudyTiming`], kept in checkpoints).

use super::cost_model::Calibration;
use super::objectives::Record;
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Whatever turns chromosomes into records (the tracker, or a precomputed table).
pub trait Scorer {
    /// Scores `sets` (all distinct); `progress` is called with finished work units.
    fn score(&mut self, sets: &[FeatureSet], progress: &mut dyn FnMut(u64)) -> Result<Vec<Record>>;
    /// Work units [`score`](Self::score) reports for `n` chromosomes.
    fn units(&self, n: usize) -> u64 {
        n as u64
    }
    /// A resumed run's records so far, in evaluation order (the cost model's
    /// measurements are among them).
    fn restore(&mut self, _recs: &[Record]) {}
    /// Brings a cached record's modelled cost up to date with the cost model.
    fn refresh(&self, _r: &mut Record) {}
    /// Records of `sets` with measured MCTs, for those whose MCT was modelled (none
    /// without a cost model).
    fn confirm(&mut self, _sets: &[FeatureSet]) -> Result<Vec<Record>> {
        Ok(Vec::new())
    }
    /// The cost model's account for the summary, if there is one.
    fn cost_model(&self) -> Option<&Calibration> {
        None
    }
    /// Where the scorer's time went, if it tracks.
    fn timing(&self) -> Option<StudyTiming> {
        None
    }
    /// The shape of its population passes (speed only, never a result).
    fn set_pass(&mut self, _p: PassShape) {}
    /// A resumed run's timing so far (from its checkpoint), to count on from.
    fn resume_timing(&mut self, _t: StudyTiming) {}
}

/// How population passes are cut (`--pass-size`, `--pass-groups`): speed only, the
/// records are the same for any shape.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PassShape {
    /// most chromosomes per pass (an exhaustive run also checkpoints after each)
    pub size: usize,
    /// GPU passes: groups of trackers whose engine calls are made separately, so one
    /// group's GPU call overlaps the others' CPU work (see
    /// [`super::gpu_pass::track_population_coalesced`])
    pub groups: usize,
}

/// Chromosomes a population pass takes by default.
pub const DEFAULT_PASS_SIZE: usize = 128;

impl Default for PassShape {
    fn default() -> PassShape {
        PassShape { size: DEFAULT_PASS_SIZE, groups: 1 }
    }
}

/// Wall time a [`super::study::Study`] spent tracking and measuring, and how much it tracked (a
/// resumed run adds to what its checkpoint recorded, so its counts are those of an
/// uninterrupted run).
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct StudyTiming {
    /// seconds in tracking passes (population passes or independent runs)
    pub track_s: f64,
    /// chromosome-frames tracked in them (chromosomes x frames stepped)
    pub chromosome_frames: u64,
    /// seconds in MCT measurements, and how many (genotype x sequence)
    pub mct_s: f64,
    pub mct_measurements: u64,
    /// GPU population passes ([`super::gpu_pass`]): engine calls made, the trackers'
    /// requests they answered (0 on the CPU), and seconds in those calls
    pub gpu_calls: u64,
    pub gpu_requests: u64,
    pub gpu_s: f64,
}

impl StudyTiming {
    pub fn line(&self) -> String {
        let gpu = if self.gpu_calls > 0 {
            format!(
                " (GPU: {} calls answered {} tracker requests in {:.1} s)",
                self.gpu_calls, self.gpu_requests, self.gpu_s
            )
        } else {
            String::new()
        };
        format!(
            "tracking: {} chromosome-frames in {:.1} s ({:.0}/s){gpu}; MCT: {} measurements in {:.1} s",
            self.chromosome_frames,
            self.track_s,
            self.chromosome_frames as f64 / self.track_s.max(1e-9),
            self.mct_measurements,
            self.mct_s
        )
    }
}

/// Scoring by looking chromosomes up in a table of precomputed records.
pub struct TableScorer {
    pub table: BTreeMap<FeatureSet, Record>,
    pub source: PathBuf,
}

impl Scorer for TableScorer {
    fn score(&mut self, sets: &[FeatureSet], progress: &mut dyn FnMut(u64)) -> Result<Vec<Record>> {
        let r = sets
            .iter()
            .map(|s| {
                self.table.get(s).cloned().ok_or_else(|| {
                    Error::file(
                        &self.source,
                        None,
                        format!(
                            "descriptor {s} ({}) is not in the objectives table",
                            crate::optimiser::chromosome::bits(*s)
                        ),
                    )
                })
            })
            .collect::<Result<Vec<_>>>()?;
        progress(sets.len() as u64);
        Ok(r)
    }
}
