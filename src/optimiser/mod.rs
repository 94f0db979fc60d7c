//! Descriptor optimiser (`covtrack optimize`, `covtrack merge`): which features form the
//! covariance descriptor, as a two-objective problem (cost per frame vs tracking error)
//! solved with the original work's Niched Pareto GA, checked against the exact front
//! (exhaustive scoring) and compared with NSGA-II, Pareto simulated annealing and
//! random search.
//!
//! As pymoo separates them: the *problem* ([`problem`]: the [`problem::Scorer`]
//! interface; [`study`], scoring by tracking over [`scoring`]'s passes, on the GPU
//! [`gpu_pass`]; [`objectives`]; [`cost_model`], the calibrated MCT model), the
//! *algorithms* ([`algorithms`], one ask/tell interface), the *indicators*
//! ([`indicators`]: dominance, fronts, hypervolume). Around them: [`chromosome`]
//! (genotypes), [`settings`], [`driver`] (the generational loop), [`optimise`] (a run
//! end to end), [`compare`] (comparison mode), [`summary`] and [`report`] (reports),
//! [`table`] (objectives CSV), and [`checkpoint`]. The command line is `crate::cli::optimise`.

pub mod algorithms;
pub mod checkpoint;
pub mod chromosome;
pub mod compare;
pub mod cost_model;
pub mod driver;
pub mod gpu_pass;
pub mod indicators;
pub mod objectives;
pub mod optimise;
pub mod problem;
pub mod report;
pub mod scoring;
pub mod settings;
pub mod study;
pub mod summary;
pub mod table;

pub use driver::{run_ga, GaOptions, GaOutcome};
pub use settings::{Algorithm, Settings};
