//! The optimiser's algorithms, all behind one ask/tell interface ([`ask_tell`]): the
//! original work's Niched Pareto GA ([`npga`]), NSGA-II ([`nsga2`]), Pareto simulated
//! annealing ([`psa`]), random search ([`random`]) and the exact front by exhaustive
//! scoring ([`exhaustive`]); [`state`] is what a checkpoint keeps of an algorithm.

pub mod ask_tell;
pub mod exhaustive;
pub mod npga;
pub mod nsga2;
pub mod psa;
pub mod random;
pub mod state;

pub use ask_tell::{gen_rng, AskTell, Generation, Generational};

use crate::optimiser::settings::{Algorithm, Settings};

/// The generational algorithm `s` names, with PSA's state so far (`None` for
/// exhaustive, which is not generational).
pub fn generational(s: &Settings, psa: Option<state::PsaState>) -> Option<Box<dyn Generational>> {
    Some(match s.algorithm {
        Algorithm::Npga => Box::new(npga::Npga::new(s.npga)),
        Algorithm::Nsga2 => Box::new(nsga2::Nsga2::default()),
        Algorithm::Psa => Box::new(psa::Psa::new(s.seed, psa)),
        Algorithm::Random => Box::new(random::RandomSearch::new(s.npga.population)),
        Algorithm::Exhaustive => return None,
    })
}
