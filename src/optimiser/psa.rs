//! Pareto simulated annealing (Czyzak and Jaszkiewicz 1998), the alternative the
//! original work considered, as a comparison algorithm. A generating set of N
//! solutions, each with its own weight vector; per generation every solution proposes
//! a neighbour (1 or 2 genes flipped, repaired), all neighbours are evaluated in one
//! batch, each weight vector is pushed away from the closest other solution that the
//! current one does not dominate (factor 1.05), and a neighbour replaces its solution
//! with probability `min(1, exp(sum_j w_j (f_j(x) - f_j(y)) / T))` on objectives scaled
//! by their range over everything evaluated; `T` starts at 1 and cools by 0.9 per
//! generation. The result is the non-dominated set of everything evaluated.

use super::chromosome::{dominates, n_genes, repair};
use crate::error::Result;
use crate::features::FeatureSet;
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

/// One PSA generation; `scale` gives each objective's current range (for scaling).
pub fn step(
    pop: &[FeatureSet],
    st: &mut PsaState,
    eval: &mut dyn FnMut(&[FeatureSet]) -> Result<Vec<[f64; 2]>>,
    scale: &dyn Fn() -> [f64; 2],
    rng: &mut ChaCha8Rng,
) -> Result<Vec<FeatureSet>> {
    let n = pop.len();
    if st.weights.len() != n {
        *st = PsaState::new(n, rng);
    }
    let pts = eval(pop)?;
    let neigh: Vec<FeatureSet> = pop
        .iter()
        .map(|s| {
            let flips = rng.gen_range(1..=2);
            let mut m = s.0;
            for _ in 0..flips {
                m ^= 1 << rng.gen_range(0..n_genes());
            }
            let c = repair(FeatureSet(m), rng);
            if c == *s {
                repair(FeatureSet(s.0 ^ (1 << rng.gen_range(0..n_genes()))), rng)
            } else {
                c
            }
        })
        .collect();
    let npts = eval(&neigh)?;
    let sc = scale();
    let mut out = pop.to_vec();
    for i in 0..n {
        // weight adaptation against the closest non-dominated-by-x solution
        let mut best: Option<(usize, f64)> = None;
        for j in 0..n {
            if j == i || dominates(&pts[i], &pts[j]) {
                continue;
            }
            let d = ((pts[i][0] - pts[j][0]) / sc[0]).powi(2) + ((pts[i][1] - pts[j][1]) / sc[1]).powi(2);
            if best.map_or(true, |(_, b)| d < b) {
                best = Some((j, d));
            }
        }
        if let Some((j, _)) = best {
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
    Ok(out)
}
