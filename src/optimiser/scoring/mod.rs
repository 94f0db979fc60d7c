//! Tracking chromosomes over the study's sequences: [`load`] (sequences decoded into
//! memory), [`pass`] (the CPU population pass, a chromosome alone), [`mct`] (the
//! standalone per-frame time), [`cache`] (every record evaluated so far).

pub mod cache;
pub mod load;
pub mod mct;
pub mod pass;

pub use cache::Cache;
pub use load::{load_sequence, LoadedSeq};
pub use mct::measure_mct;
pub use pass::{track_independent, track_population, Track};

// compatibility re-exports of items that moved out of this module (the engines to
// `crate::engine`, the scorer interface to `problem`, the study to `study`)
pub use super::problem::{PassShape, Scorer, StudyTiming, TableScorer, DEFAULT_PASS_SIZE};
pub use super::study::{score_track, Study, TrackScore};
pub use crate::engine::prep::{set_prep_budget, FramePrep, PrepStore, DEFAULT_PREP_BUDGET};
pub use crate::engine::{work_units, CountingEngine, FrameShared, SharedEngine};
