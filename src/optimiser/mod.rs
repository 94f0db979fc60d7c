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
//! [`table`] (objectives CSV), [`checkpoint`], and [`command`] (the command line).

pub mod algorithms;
pub mod checkpoint;
pub mod chromosome;
pub mod command;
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

pub use command::{run, OptCmd};
pub use driver::{run_ga, GaOptions, GaOutcome};
pub use settings::{Algorithm, Settings};

// compatibility re-exports of the paths before the split (the lead removes them)
pub use algorithms::{exhaustive, gen_rng, npga, nsga2, psa};
pub use command::{cmd_merge, cmd_optimize, MergeArgs, OptimizeArgs};
pub use compare::{compare, CompareRow};
pub use cost_model as calibrate;
pub use indicators::{evaluations_to_find, front_hypervolume, table_reference};
pub use optimise::confirm_front;
