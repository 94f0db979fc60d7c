//! Chromosomes: a chromosome is a [`FeatureSet`] (bit vector over the feature
//! catalogue, at least [`MIN_GENES`] genes set); random chromosomes and repair.

use crate::features::FeatureSet;
use rand::Rng;

/// Fewest genes a chromosome may have (the original work's constraint).
pub const MIN_GENES: usize = 3;

/// Chromosome length (features in the catalogue).
pub fn n_genes() -> usize {
    FeatureSet::catalogue_len()
}

/// Every descriptor with at least `min` features, in increasing bit order
/// (1981 for the 11-feature catalogue and `min = 3`).
pub fn all_descriptors(min: usize) -> Vec<FeatureSet> {
    (1..=FeatureSet::all().0).map(FeatureSet).filter(|s| s.len() >= min).collect()
}

/// Sets random genes until the chromosome has [`MIN_GENES`] of them.
pub fn repair(mut s: FeatureSet, rng: &mut impl Rng) -> FeatureSet {
    s.0 &= FeatureSet::all().0;
    while s.len() < MIN_GENES {
        s.0 |= 1 << rng.gen_range(0..n_genes());
    }
    s
}

pub fn random_chromosome(rng: &mut impl Rng) -> FeatureSet {
    loop {
        let s = FeatureSet(rng.gen::<u32>() & FeatureSet::all().0);
        if s.len() >= MIN_GENES {
            return s;
        }
    }
}

/// `n` distinct random chromosomes (capped at the number that exist).
pub fn random_population(n: usize, rng: &mut impl Rng) -> Vec<FeatureSet> {
    let n = n.min(all_descriptors(MIN_GENES).len());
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
        assert!(all.iter().all(|s| s.len() >= 3));
    }
}
