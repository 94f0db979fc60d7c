//! Random search, as a comparison baseline: every generation is `N` random chromosomes
//! not evaluated before (fewer once nearly all are; the population again once none is
//! left).

use super::ask_tell::{AskTell, Generation, Generational};
use crate::features::FeatureSet;
use crate::optimiser::chromosome::{random_chromosome, MIN_GENES};

/// Random search with populations of `n`.
pub struct RandomSearch {
    n: usize,
    out: Vec<FeatureSet>,
}

impl RandomSearch {
    pub fn new(n: usize) -> RandomSearch {
        RandomSearch { n, out: Vec::new() }
    }
}

impl Generational for RandomSearch {
    fn begin(&mut self, g: Generation) {
        let (n, mut rng) = (self.n, g.rng);
        let total = crate::optimiser::chromosome::count_descriptors(crate::optimiser::chromosome::n_genes(), MIN_GENES)
            as usize;
        let mut next = Vec::with_capacity(n);
        while next.len() < n && g.evaluations + next.len() < total {
            let c = random_chromosome(&mut rng);
            if !(g.evaluated)(&c) && !next.contains(&c) {
                next.push(c);
            }
        }
        if next.is_empty() {
            next = g.pop.to_vec();
        }
        self.out = next;
    }

    fn next_population(&mut self) -> Vec<FeatureSet> {
        std::mem::take(&mut self.out)
    }
}

impl AskTell for RandomSearch {
    fn ask(&mut self) -> Option<Vec<FeatureSet>> {
        None
    }

    fn tell(&mut self, _pts: &[[f64; 2]]) {}
}
