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
