//! Pareto simulated annealing (Czyzak and Jaszkiewicz 1998), the alternative the
//! original work considered, as a comparison algorithm. A generating set of N
//! solutions, each with its own weight vector; per generation every solution proposes
//! a neighbour (1 or 2 genes flipped, repaired), all neighbours are evaluated in one
//! batch, each weight vector is pushed away from the closest other solution that the
//! current one does not dominate (factor 1.05), and a neighbour replaces its solution
//! with probability `min(1, exp(sum_j w_j (f_j(x) - f_j(y)) / T))` on objectives scaled
//! by their range over everything evaluated; `T` starts at 1 and cools by 0.9 per
//! generation. The result is the non-dominated set of everything evaluated.

use super::ask_tell::{gen_rng, AskTell, Generation, Generational};
pub use super::state::PsaState;
use crate::features::FeatureSet;
use crate::optimiser::chromosome::{n_genes, repair};
use crate::optimiser::indicators::dominates;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// PSA behind the ask/tell interface: [`Generational::begin`] proposes the neighbours,
/// [`AskTell::tell`] (their points) adapts the weights and accepts or rejects them.
pub struct Psa {
    seed: u64,
    state: Option<PsaState>,
    /// the generation: population, its points, the neighbours, the next population
    pop: Vec<FeatureSet>,
    pts: Vec<[f64; 2]>,
    neigh: Vec<FeatureSet>,
    asked: bool,
    out: Vec<FeatureSet>,
    rng: Option<ChaCha8Rng>,
}

impl Psa {
    /// PSA with the run's `seed` and its state so far (`None`: made from the seed at the
    /// first generation).
    pub fn new(seed: u64, state: Option<PsaState>) -> Psa {
        Psa {
            seed,
            state,
            pop: Vec::new(),
            pts: Vec::new(),
            neigh: Vec::new(),
            asked: false,
            out: Vec::new(),
            rng: None,
        }
    }
}

impl Generational for Psa {
    fn begin(&mut self, g: Generation) {
        let mut rng = g.rng;
        let n = g.pop.len();
        let st = self.state.get_or_insert_with(|| PsaState::new(n, &mut gen_rng(self.seed ^ 0x5053_4100, 0)));
        if st.weights.len() != n {
            *st = PsaState::new(n, &mut rng);
        }
        self.neigh = g
            .pop
            .iter()
            .map(|s| {
                let flips = rng.gen_range(1..=2);
                let mut m = s.0;
                for _ in 0..flips {
                    m ^= 1 << rng.gen_range(0..n_genes());
                }
                let c = repair(FeatureSet(m), &mut rng);
                if c == *s {
                    repair(FeatureSet(s.0 ^ (1 << rng.gen_range(0..n_genes()))), &mut rng)
                } else {
                    c
                }
            })
            .collect();
        self.pop = g.pop.to_vec();
        self.pts = g.pts.to_vec();
        self.out = self.pop.clone();
        self.asked = false;
        self.rng = Some(rng);
    }

    fn next_population(&mut self) -> Vec<FeatureSet> {
        std::mem::take(&mut self.out)
    }

    fn state(&self) -> Option<PsaState> {
        self.state.clone()
    }
}

impl AskTell for Psa {
    fn ask(&mut self) -> Option<Vec<FeatureSet>> {
        (!std::mem::replace(&mut self.asked, true)).then(|| self.neigh.clone())
    }

    fn tell(&mut self, npts: &[[f64; 2]]) {
        let (pts, neigh, out) = (&self.pts, &self.neigh, &mut self.out);
        let (st, rng) = (self.state.as_mut().expect("begun"), self.rng.as_mut().expect("begun"));
        let n = pts.len();
        // each objective's range over the population (for scaling)
        let mut sc = [1e-12f64; 2];
        for k in 0..2 {
            let lo = pts.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min);
            let hi = pts.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max);
            sc[k] = (hi - lo).max(1e-12);
        }
        for i in 0..n {
            // weight adaptation against the closest non-dominated-by-x solution
            let mut best: Option<(usize, f64)> = None;
            for j in 0..n {
                if j == i || dominates(&pts[i], &pts[j]) {
                    continue;
                }
                let d = ((pts[i][0] - pts[j][0]) / sc[0]).powi(2) + ((pts[i][1] - pts[j][1]) / sc[1]).powi(2);
                if best.is_none_or(|(_, b)| d < b) {
                    best = Some((j, d));
                }
            }
            if let Some((j, _)) = best {
                #[allow(clippy::needless_range_loop)]
                for k in 0..2 {
                    if pts[i][k] <= pts[j][k] {
                        st.weights[i][k] *= 1.05;
                    } else {
                        st.weights[i][k] /= 1.05;
                    }
                }
                let s: f64 = st.weights[i].iter().sum();
                st.weights[i] = [st.weights[i][0] / s, st.weights[i][1] / s];
            }
            let delta: f64 = (0..2).map(|k| st.weights[i][k] * (pts[i][k] - npts[i][k]) / sc[k]).sum();
            let p = (delta / st.temperature.max(1e-12)).exp().min(1.0);
            if rng.gen::<f64>() < p && !out.contains(&neigh[i]) {
                out[i] = neigh[i];
            }
        }
        st.temperature *= 0.9;
    }
}
