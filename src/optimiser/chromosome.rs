//! Chromosomes: a chromosome is a [`FeatureSet`] (bit vector over the first
//! [`n_genes`] features of the catalogue, at least [`MIN_GENES`] genes set); random
//! chromosomes and repair.
//!
//! The chromosome's length is the catalogue's part the run's sequences offer: the 11
//! colour features, or all 22 when every sequence is RGB-D. A run sets it for its thread
//! with [`use_genes`] (the algorithms ask for chromosomes on the thread that drives
//! them); elsewhere it is 11.

use crate::features::{FeatureSet, COLOUR_FEATURES};
use rand::Rng;
use std::cell::Cell;

/// Fewest genes a chromosome may have (the original work's constraint).
pub const MIN_GENES: usize = 3;

thread_local! {
    static GENES: Cell<usize> = const { Cell::new(COLOUR_FEATURES) };
}

/// Chromosome length: the features of the catalogue this run's chromosomes range over.
pub fn n_genes() -> usize {
    GENES.with(|g| g.get())
}

/// The genes of this thread's chromosomes as a set (every gene on).
pub fn genes() -> FeatureSet {
    FeatureSet::first(n_genes())
}

/// Sets this thread's chromosome length to `n` until the guard drops.
pub fn use_genes(n: usize) -> GenesGuard {
    let n = n.clamp(COLOUR_FEATURES, FeatureSet::catalogue_len());
    GenesGuard(GENES.with(|g| g.replace(n)))
}

/// Restores the previous chromosome length when dropped ([`use_genes`]).
pub struct GenesGuard(usize);

impl Drop for GenesGuard {
    fn drop(&mut self) {
        GENES.with(|g| g.set(self.0));
    }
}

/// A chromosome's bit string, one character per gene of this thread's run (the
/// objectives table, reports and checkpoints of a run all have the same width).
pub fn bits(s: FeatureSet) -> String {
    s.bit_string_len(n_genes().max(if s.has_depth() { FeatureSet::catalogue_len() } else { 0 }))
}

/// How many descriptors of at least `min` of `n` features exist: `2^n - 1` less those
/// with fewer than `min`.
pub fn count_descriptors(n: usize, min: usize) -> u64 {
    let mut below = 0u64;
    let mut c = 1u64; // C(n, k)
    for k in 0..min.min(n + 1) {
        if k > 0 {
            below += c;
        }
        c = c * (n - k) as u64 / (k + 1) as u64;
    }
    (1u64 << n) - 1 - below
}

/// Every descriptor with at least `min` features, in increasing bit order
/// (1981 for the 11 colour features and `min = 3`).
pub fn all_descriptors(min: usize) -> Vec<FeatureSet> {
    (1..=genes().0).map(FeatureSet).filter(|s| s.len() >= min).collect()
}

/// Sets random genes until the chromosome has [`MIN_GENES`] of them.
pub fn repair(mut s: FeatureSet, rng: &mut impl Rng) -> FeatureSet {
    s.0 &= genes().0;
    while s.len() < MIN_GENES {
        s.0 |= 1 << rng.gen_range(0..n_genes());
    }
    s
}

pub fn random_chromosome(rng: &mut impl Rng) -> FeatureSet {
    loop {
        let s = FeatureSet(rng.gen::<u32>() & genes().0);
        if s.len() >= MIN_GENES {
            return s;
        }
    }
}

/// `n` distinct random chromosomes (capped at the number that exist).
pub fn random_population(n: usize, rng: &mut impl Rng) -> Vec<FeatureSet> {
    let n = n.min(count_descriptors(n_genes(), MIN_GENES) as usize);
    let mut seen = std::collections::BTreeSet::new();
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let s = random_chromosome(rng);
        if seen.insert(s) {
            out.push(s);
        }
    }
    out
}

// compatibility re-exports of items that moved to `objectives` and `indicators`

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn catalogue_has_1981_descriptors_of_3_or_more() {
        let all = all_descriptors(MIN_GENES);
        assert_eq!(all.len(), 2048 - 1 - 11 - 55);
        assert_eq!(count_descriptors(11, MIN_GENES), all.len() as u64);
        assert!(all.iter().all(|s| s.len() >= 3));
    }

    #[test]
    fn the_gene_count_follows_the_run() {
        assert_eq!(n_genes(), 11);
        {
            let _g = use_genes(22);
            assert_eq!(n_genes(), 22);
            assert_eq!(count_descriptors(22, MIN_GENES), (1 << 22) - 1 - 22 - 231);
            let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
            let pop = random_population(200, &mut rng);
            assert!(pop.iter().any(|s| s.has_depth()), "22 genes reach the depth features");
            assert!(pop.iter().all(|s| s.is_subset_of(FeatureSet::full()) && s.len() >= MIN_GENES));
        }
        assert_eq!(n_genes(), 11);
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
        assert!(random_population(200, &mut rng).iter().all(|s| !s.has_depth()));
    }
}
