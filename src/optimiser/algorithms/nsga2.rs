//! NSGA-II (Deb et al. 2002) for bit-vector chromosomes, as a comparison algorithm:
//! binary tournaments on (rank, crowding distance), uniform crossover (probability
//! 0.9), bit-flip mutation (1/L per gene), offspring distinct from parents and each
//! other (N of them, or as many as there are descriptors outside a population of more
//! than half of them), and elitist (mu + lambda) survival by front then crowding distance.

use super::ask_tell::{AskTell, Generation, Generational};
use crate::features::FeatureSet;
use crate::optimiser::chromosome::{count_descriptors, n_genes, random_chromosome, repair, MIN_GENES};
use crate::optimiser::indicators::pareto_ranks;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Crowding distance of each point within its own front.
pub fn crowding(pts: &[[f64; 2]], ranks: &[usize]) -> Vec<f64> {
    let n = pts.len();
    let mut cd = vec![0.0; n];
    let maxr = ranks.iter().copied().max().unwrap_or(0);
    for r in 1..=maxr {
        let f: Vec<usize> = (0..n).filter(|&i| ranks[i] == r).collect();
        #[allow(clippy::needless_range_loop)]
        for k in 0..2 {
            let mut s = f.clone();
            s.sort_by(|&a, &b| pts[a][k].total_cmp(&pts[b][k]).then(a.cmp(&b)));
            let (lo, hi) = (pts[s[0]][k], pts[*s.last().unwrap()][k]);
            cd[s[0]] = f64::INFINITY;
            cd[*s.last().unwrap()] = f64::INFINITY;
            if hi > lo {
                for j in 1..s.len().saturating_sub(1) {
                    cd[s[j]] += (pts[s[j + 1]][k] - pts[s[j - 1]][k]) / (hi - lo);
                }
            }
        }
    }
    cd
}

/// NSGA-II behind the ask/tell interface: [`Generational::begin`] makes the offspring,
/// the one ask is parents + offspring (only the offspring are new), [`AskTell::tell`]
/// keeps the survivors.
#[derive(Default)]
pub struct Nsga2 {
    all: Vec<FeatureSet>,
    n: usize,
    asked: bool,
    out: Vec<FeatureSet>,
}

impl Generational for Nsga2 {
    fn begin(&mut self, g: Generation) {
        let (pop, pts, mut rng) = (g.pop, g.pts, g.rng);
        let rng = &mut rng;
        let n = pop.len();
        let ranks = pareto_ranks(pts);
        let cd = crowding(pts, &ranks);
        let better = |a: usize, b: usize| ranks[a] < ranks[b] || (ranks[a] == ranks[b] && cd[a] > cd[b]);
        let tour = |rng: &mut ChaCha8Rng| {
            let a = rng.gen_range(0..n);
            let b = rng.gen_range(0..n);
            if better(b, a) {
                b
            } else {
                a
            }
        };
        let pm = 1.0 / n_genes() as f64;
        // offspring differ from the parents and from each other: with more than half of
        // the distinct descriptors in the population, fewer than N exist
        let want = n.min((count_descriptors(n_genes(), MIN_GENES) as usize).saturating_sub(n));
        let mut kids: Vec<FeatureSet> = Vec::with_capacity(want);
        let mut tries = 0;
        while kids.len() < want {
            let (a, b) = (pop[tour(rng)], pop[tour(rng)]);
            let mut c = a.0;
            if rng.gen::<f64>() < 0.9 {
                for g in 0..n_genes() {
                    if rng.gen::<bool>() {
                        c = (c & !(1 << g)) | (b.0 & (1 << g));
                    }
                }
            }
            for g in 0..n_genes() {
                if rng.gen::<f64>() < pm {
                    c ^= 1 << g;
                }
            }
            let mut c = repair(FeatureSet(c), rng);
            tries += 1;
            if tries > 50 {
                c = random_chromosome(rng);
            }
            if !pop.contains(&c) && !kids.contains(&c) {
                kids.push(c);
                tries = 0;
            }
        }
        self.all = pop.iter().chain(kids.iter()).copied().collect();
        self.n = n;
        self.asked = false;
        self.out.clear();
    }

    fn next_population(&mut self) -> Vec<FeatureSet> {
        std::mem::take(&mut self.out)
    }
}

impl AskTell for Nsga2 {
    fn ask(&mut self) -> Option<Vec<FeatureSet>> {
        (!std::mem::replace(&mut self.asked, true)).then(|| self.all.clone())
    }

    fn tell(&mut self, apts: &[[f64; 2]]) {
        let all = &self.all;
        let ar = pareto_ranks(apts);
        let acd = crowding(apts, &ar);
        let mut idx: Vec<usize> = (0..all.len()).collect();
        idx.sort_by(|&a, &b| ar[a].cmp(&ar[b]).then(acd[b].total_cmp(&acd[a])).then(all[a].0.cmp(&all[b].0)));
        self.out = idx.into_iter().take(self.n).map(|i| all[i]).collect();
    }
}
