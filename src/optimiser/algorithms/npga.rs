//! The Niched Pareto Genetic Algorithm of the original work. Per generation: both
//! objectives are normalised over the population (the Normalised Objective Space,
//! NOS); Pareto ranks come from successive non-dominated fronts; the niche count of a
//! member is the number of members (itself included) within the niche radius in the
//! NOS; fitness `f = 2 / (niche count + rank)`; members are sorted by fitness
//! (ties: lower rank, then lower niche count, then genotype bits).
//!
//! Reproduction: **method 1**: the E fittest are kept, the rest are children of two
//! parents chosen by binary fitness tournaments, one-point crossover with probability
//! pc (else a copy of the first parent), then per-gene mutation with probability pm.
//! **Method 2** (high elitism): every rank-1 member is kept; neighbours in the sorted
//! list are crossed by swapping k random genes, k growing linearly with the pair's
//! position from 1 (best pair) to half the genes (worst pair), then mutation.
//! **Method 3**: method 1 with Horn, Nafpliotis and Goldberg's Pareto-domination
//! tournament (two candidates against a random comparison set of ~10% of the
//! population; a tie goes to the smaller niche count). Children are repaired to at
//! least 3 genes and kept distinct within the population.
//!
//! Termination by generations or by the quality-point criterion ([`quality_met`]).

use super::ask_tell::{AskTell, Generation, Generational};
use crate::features::FeatureSet;
use crate::optimiser::chromosome::{n_genes, random_chromosome, repair};
use crate::optimiser::indicators::{dominates, pareto_ranks};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NpgaParams {
    pub population: usize,
    pub elite: usize,
    pub niche_radius: f64,
    pub pc: f64,
    pub pm: f64,
    /// 1, 2 or 3 (see the module header)
    pub selection: u8,
}

impl Default for NpgaParams {
    /// The original work's defaults.
    fn default() -> Self {
        NpgaParams { population: 30, elite: 8, niche_radius: 0.1, pc: 0.5, pm: 0.05, selection: 1 }
    }
}

impl NpgaParams {
    /// The original work's lab-video configuration.
    pub fn lab() -> Self {
        NpgaParams { population: 60, elite: 24, niche_radius: 0.05, pc: 0.75, pm: 0.05, selection: 1 }
    }
}

/// A population member's place in the NOS.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Analysis {
    pub nos: [f64; 2],
    pub rank: usize,
    pub niche: usize,
    pub fitness: f64,
}

/// Normalises points over the population (min -> 0, max -> 1; a constant axis -> 0).
pub fn normalise(pts: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in pts {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    pts.iter()
        .map(|p| {
            let mut q = [0.0; 2];
            for k in 0..2 {
                let r = hi[k] - lo[k];
                q[k] = if r > 0.0 && r.is_finite() { (p[k] - lo[k]) / r } else { 0.0 };
            }
            q
        })
        .collect()
}

/// NOS, rank, niche count and fitness of every member.
pub fn analyse(pts: &[[f64; 2]], radius: f64) -> Vec<Analysis> {
    let nos = normalise(pts);
    let ranks = pareto_ranks(pts);
    (0..pts.len())
        .map(|i| {
            let niche = nos
                .iter()
                .filter(|q| ((q[0] - nos[i][0]).powi(2) + (q[1] - nos[i][1]).powi(2)).sqrt() <= radius)
                .count();
            Analysis { nos: nos[i], rank: ranks[i], niche, fitness: 2.0 / (niche + ranks[i]) as f64 }
        })
        .collect()
}

/// Member indices sorted by fitness (best first; deterministic ties).
pub fn fitness_order(sets: &[FeatureSet], an: &[Analysis]) -> Vec<usize> {
    let mut o: Vec<usize> = (0..sets.len()).collect();
    o.sort_by(|&a, &b| {
        an[b]
            .fitness
            .total_cmp(&an[a].fitness)
            .then(an[a].rank.cmp(&an[b].rank))
            .then(an[a].niche.cmp(&an[b].niche))
            .then(sets[a].0.cmp(&sets[b].0))
    });
    o
}

/// Quality-point termination. `q = [alpha1, alpha2, total, zone1]`: in the NOS, zone 1
/// holds members with cost <= alpha1 and accuracy <= alpha2 (good on both axes), zone 2
/// those good on exactly one axis. Met when zone1 + zone2 hold at least `total` of the
/// population and zone 1 at least `zone1` of those.
pub fn quality_met(an: &[Analysis], q: [f64; 4]) -> bool {
    let (mut z1, mut z2) = (0usize, 0usize);
    for a in an {
        let gx = a.nos[0] <= q[0];
        let gy = a.nos[1] <= q[1];
        if gx && gy {
            z1 += 1;
        } else if gx || gy {
            z2 += 1;
        }
    }
    let n = an.len().max(1) as f64;
    let both = (z1 + z2) as f64;
    both / n >= q[2] && both > 0.0 && z1 as f64 / both >= q[3]
}

pub fn mutate(s: FeatureSet, pm: f64, rng: &mut ChaCha8Rng) -> FeatureSet {
    let mut m = s.0;
    for g in 0..n_genes() {
        if rng.gen::<f64>() < pm {
            m ^= 1 << g;
        }
    }
    FeatureSet(m)
}

pub fn one_point(a: FeatureSet, b: FeatureSet, rng: &mut ChaCha8Rng) -> FeatureSet {
    let cut = rng.gen_range(1..n_genes());
    let lo = (1u32 << cut) - 1;
    FeatureSet((a.0 & lo) | (b.0 & !lo & FeatureSet::all().0))
}

/// Pushes `c` (repaired) if new; after repeated duplicates, a fresh random chromosome.
fn push_distinct(out: &mut Vec<FeatureSet>, c: FeatureSet, tries: &mut usize, rng: &mut ChaCha8Rng) {
    let c = repair(c, rng);
    if !out.contains(&c) {
        out.push(c);
        *tries = 0;
        return;
    }
    *tries += 1;
    if *tries > 20 {
        loop {
            let r = random_chromosome(rng);
            if !out.contains(&r) {
                out.push(r);
                break;
            }
        }
        *tries = 0;
    }
}

/// The next population from the evaluated current one.
pub fn next_generation(p: &NpgaParams, sets: &[FeatureSet], pts: &[[f64; 2]], rng: &mut ChaCha8Rng) -> Vec<FeatureSet> {
    let n = p.population.min(crate::optimiser::chromosome::count_descriptors(
        crate::optimiser::chromosome::n_genes(),
        crate::optimiser::chromosome::MIN_GENES,
    ) as usize);
    let an = analyse(pts, p.niche_radius);
    let order = fitness_order(sets, &an);
    let mut out: Vec<FeatureSet> = Vec::with_capacity(n);
    let mut tries = 0;
    match p.selection {
        2 => {
            for &i in &order {
                if an[i].rank == 1 && out.len() < n && !out.contains(&sets[i]) {
                    out.push(sets[i]);
                }
            }
            let pairs = order.len().saturating_sub(1).max(1);
            let half = n_genes() / 2;
            let mut i = 0usize;
            while out.len() < n {
                let pos = i % pairs;
                let (a, b) = (sets[order[pos]], sets[order[(pos + 1).min(order.len() - 1)]]);
                let k = 1 + ((half.saturating_sub(1)) as f64 * pos as f64 / (pairs.max(2) - 1) as f64).round() as usize;
                let mut genes: Vec<usize> = (0..n_genes()).collect();
                let mut mask = 0u32;
                for j in 0..k.min(n_genes()) {
                    let t = rng.gen_range(j..genes.len());
                    genes.swap(j, t);
                    mask |= 1 << genes[j];
                }
                let c1 = FeatureSet((a.0 & !mask) | (b.0 & mask));
                let c2 = FeatureSet((b.0 & !mask) | (a.0 & mask));
                for c in [c1, c2] {
                    if out.len() < n {
                        let c = mutate(c, p.pm, rng);
                        push_distinct(&mut out, c, &mut tries, rng);
                    }
                }
                i += 1;
            }
        }
        _ => {
            for &i in order.iter().take(p.elite.min(n)) {
                if !out.contains(&sets[i]) {
                    out.push(sets[i]);
                }
            }
            let m = sets.len();
            let t_dom = (m / 10).max(2);
            let pick = |rng: &mut ChaCha8Rng| -> usize {
                let a = rng.gen_range(0..m);
                let b = rng.gen_range(0..m);
                if p.selection == 3 {
                    let cmp: Vec<usize> = (0..t_dom).map(|_| rng.gen_range(0..m)).collect();
                    let da = cmp.iter().any(|&c| dominates(&pts[c], &pts[a]));
                    let db = cmp.iter().any(|&c| dominates(&pts[c], &pts[b]));
                    match (da, db) {
                        (false, true) => a,
                        (true, false) => b,
                        _ => {
                            if an[a].niche <= an[b].niche {
                                a
                            } else {
                                b
                            }
                        }
                    }
                } else if an[a].fitness >= an[b].fitness {
                    a
                } else {
                    b
                }
            };
            while out.len() < n {
                let a = pick(rng);
                let b = pick(rng);
                let c = if rng.gen::<f64>() < p.pc { one_point(sets[a], sets[b], rng) } else { sets[a] };
                let c = mutate(c, p.pm, rng);
                push_distinct(&mut out, c, &mut tries, rng);
            }
        }
    }
    out
}

/// The NPGA behind the ask/tell interface: the next generation comes from the
/// evaluated population alone (no evaluations within a generation).
pub struct Npga {
    params: NpgaParams,
    out: Vec<FeatureSet>,
}

impl Npga {
    pub fn new(params: NpgaParams) -> Npga {
        Npga { params, out: Vec::new() }
    }
}

impl Generational for Npga {
    fn begin(&mut self, g: Generation) {
        let mut rng = g.rng;
        self.out = next_generation(&self.params, g.pop, g.pts, &mut rng);
    }

    fn next_population(&mut self) -> Vec<FeatureSet> {
        std::mem::take(&mut self.out)
    }
}

impl AskTell for Npga {
    fn ask(&mut self) -> Option<Vec<FeatureSet>> {
        None
    }

    fn tell(&mut self, _pts: &[[f64; 2]]) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn fitness_is_two_over_niche_plus_rank() {
        let pts = [[0.0, 1.0], [0.01, 0.99], [1.0, 0.0], [0.5, 0.6]];
        let an = analyse(&pts, 0.1);
        assert_eq!(an[0].niche, 2);
        assert_eq!(an[2].niche, 1);
        assert_eq!(an[0].rank, 1);
        assert_eq!(an[3].rank, 1);
        assert!((an[0].fitness - 2.0 / 3.0).abs() < 1e-12);
        assert!((an[2].fitness - 1.0).abs() < 1e-12);
        assert_eq!(an[2].nos, [1.0, 0.0]);
    }

    #[test]
    fn generations_are_distinct_and_valid() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let sets = crate::optimiser::chromosome::random_population(20, &mut rng);
        let pts: Vec<[f64; 2]> = sets.iter().map(|s| [s.len() as f64, (s.0 % 7) as f64]).collect();
        for sel in 1..=3 {
            let p = NpgaParams { population: 20, elite: 5, selection: sel, ..Default::default() };
            let next = next_generation(&p, &sets, &pts, &mut rng);
            assert_eq!(next.len(), 20);
            let uniq: std::collections::BTreeSet<_> = next.iter().collect();
            assert_eq!(uniq.len(), 20, "selection {sel}");
            assert!(next.iter().all(|s| s.len() >= 3));
        }
    }

    #[test]
    fn quality_point() {
        let mk = |x: f64, y: f64| Analysis { nos: [x, y], rank: 1, niche: 1, fitness: 1.0 };
        let an = vec![mk(0.1, 0.1), mk(0.1, 0.9), mk(0.9, 0.9), mk(0.05, 0.2)];
        // zone1: 2, zone2: 1 -> 3/4 of the population, 2/3 of those in zone 1
        assert!(quality_met(&an, [0.3, 0.3, 0.7, 0.6]));
        assert!(!quality_met(&an, [0.3, 0.3, 0.8, 0.6]));
        assert!(!quality_met(&an, [0.3, 0.3, 0.7, 0.7]));
    }
}
