//! covtrack: region-covariance tracking (Tuzel, Porikli, Meer), descriptor selection by a
//! multi-objective genetic algorithm, and Pan-Tilt-Zoom camera control.
//!
//! The library is usable without the CLI: open a [`sequence::Sequence`], make a
//! [`tracker::TrackerConfig`], pick a backend ([`engine::CpuEngine`] or the GPU engine),
//! and call [`runner::run_sequence`].

// Validations are written `!(x > 0.0)` on purpose: the negated comparison is true for NaN,
// so a NaN setting is refused with the same message as an out-of-range one.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::nonminimal_bool)]

pub mod backend;
pub mod camera;
pub mod cli;
pub mod covariance;
pub mod distance;
pub mod duo;
pub mod engine;
pub mod error;
pub mod evaluate;
pub mod features;
pub mod geometry;
pub mod gpu;
pub mod image;
pub mod integral;
pub mod lab;
pub mod master;
pub mod metrics;
pub mod optimiser;
pub mod overlay;
pub mod report;
pub mod rgbd;
pub mod runner;
pub mod sequence;
pub mod tracker;

pub use error::{Error, Result};

/// Makes the calling thread (call it from `main`) one of the workers of rayon's global
/// pool, so the tracker's per-frame parallel sections start on a thread that is
/// already in the pool: no hand-off to a sleeping worker and back per section. The
/// pool keeps one thread per core in all. Returns false if the global pool already
/// existed (then nothing changes). Library users who track from their own threads
/// lose nothing by skipping it; the engines then hand each frame to the pool once.
pub fn init_thread_pool() -> bool {
    rayon::ThreadPoolBuilder::new().use_current_thread().build_global().is_ok()
}

/// A progress bar on stderr, hidden when stderr is not a terminal.
pub fn progress_bar(len: Option<u64>, msg: &str) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let pb = match len {
        Some(n) => indicatif::ProgressBar::new(n),
        None => indicatif::ProgressBar::new_spinner(),
    };
    pb.set_style(
        indicatif::ProgressStyle::with_template("{msg} {bar:40} {pos}/{len} [{elapsed_precise} ETA {eta}]")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    pb.set_message(msg.to_string());
    pb
}
