//! The algorithm state a checkpoint keeps beside the population: Pareto simulated
//! annealing's weight vectors and temperature ([`PsaState`]; the other algorithms need
//! none). Its own file so the checkpoint and the algorithm interface can name it
//! without depending on the algorithm.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PsaState {
    pub weights: Vec<[f64; 2]>,
    pub temperature: f64,
}

impl PsaState {
    pub fn new(n: usize, rng: &mut ChaCha8Rng) -> PsaState {
        let weights = (0..n)
            .map(|_| {
                let w: f64 = rng.gen();
                [w, 1.0 - w]
            })
            .collect();
        PsaState { weights, temperature: 1.0 }
    }
}
