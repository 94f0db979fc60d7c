//! The one interface of the optimiser's algorithms, in the ask/tell style: an algorithm
//! asks for chromosomes to be evaluated ([`AskTell::ask`]) and is told their objective
//! points ([`AskTell::tell`]); it never scores anything itself, so the problem (the
//! scorer and its cache) and the algorithm stay apart. Generational algorithms
//! ([`Generational`]) start each generation from the evaluated population and end it
//! with the next population. Each generation has its own random stream ([`gen_rng`]),
//! depending only on the seed and the generation, so a resumed run goes on exactly as
//! an uninterrupted one.

use super::state::PsaState;
use crate::features::FeatureSet;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// An algorithm's side of evaluation.
pub trait AskTell {
    /// The chromosomes to evaluate next (in this order), or `None` when it needs no more
    /// evaluations for now (for a generational algorithm: the next population is ready).
    fn ask(&mut self) -> Option<Vec<FeatureSet>>;
    /// The objective points of the chromosomes of the last [`Self::ask`], in its order.
    fn tell(&mut self, pts: &[[f64; 2]]);
}

/// What a generation starts from.
pub struct Generation<'a> {
    /// the current population, evaluated
    pub pop: &'a [FeatureSet],
    /// its objective points
    pub pts: &'a [[f64; 2]],
    /// whether a chromosome has been evaluated already
    pub evaluated: &'a dyn Fn(&FeatureSet) -> bool,
    /// distinct chromosomes evaluated so far
    pub evaluations: usize,
    /// the generation's random stream ([`gen_rng`])
    pub rng: ChaCha8Rng,
}

/// A generational algorithm: per generation [`Self::begin`], then ask/tell rounds until
/// [`AskTell::ask`] says `None`, then [`Self::next_population`].
pub trait Generational: AskTell {
    fn begin(&mut self, g: Generation);
    fn next_population(&mut self) -> Vec<FeatureSet>;
    /// The state a checkpoint keeps (PSA's weights and temperature; `None` for the others).
    fn state(&self) -> Option<PsaState> {
        None
    }
}

/// The random stream of generation `gen` (depends only on seed and generation).
pub fn gen_rng(seed: u64, gen: usize) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ ((gen as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15)))
}
