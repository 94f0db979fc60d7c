//! Chromosomes and objectives: a chromosome is a [`FeatureSet`] (bit vector over the
//! feature catalogue, at least [`MIN_GENES`] genes set); an evaluated chromosome is a
//! [`Record`] (cost and accuracy measurements, aggregated over the study's sequences);
//! the two minimised objectives are picked from it by [`Objectives`]. Also Pareto
//! dominance, successive non-dominated fronts and the exact 2-D hypervolume.

use crate::features::FeatureSet;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::str::FromStr;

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

/// Which accuracy objective is minimised.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum AccuracyKind {
    /// 1 - success AUC (IoU based; penalises collapsed boxes)
    #[default]
    Iou,
    /// mean centre location error, px (the original work's objective)
    Cle,
}

/// Which cost objective is minimised.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum CostMode {
    /// measured standalone per-frame tracking time, ms (median of repeats on sampled frames)
    Measured,
    /// counted work per frame: candidates x d^2 + region pixels x d(d+1)/2 (deterministic)
    Counted,
    /// MCT from a linear model fitted to the MCTs measured for some genotypes (the first
    /// ones, then one in several; see [`super::calibrate`]); the final front is measured
    #[default]
    Calibrated,
}

impl CostMode {
    /// The cost is an MCT in ms (measured or modelled).
    pub fn is_mct(self) -> bool {
        matches!(self, CostMode::Measured | CostMode::Calibrated)
    }
}

/// Where a record's MCT comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum MctSource {
    /// not measured (counted cost mode, or no step could be timed): `mct_ms` is NaN
    #[default]
    None,
    /// measured (`scoring::measure_mct`)
    Measured,
    /// predicted by the calibrated cost model
    Model,
}

impl MctSource {
    pub fn name(self) -> &'static str {
        match self {
            MctSource::None => "none",
            MctSource::Measured => "measured",
            MctSource::Model => "model",
        }
    }
}

impl FromStr for AccuracyKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        <AccuracyKind as clap::ValueEnum>::from_str(s, true)
    }
}

/// One evaluated chromosome; every value is the mean over the study's sequences.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Record {
    pub set: FeatureSet,
    /// standalone per-frame tracking time, ms (NaN when not measured)
    pub mct_ms: f64,
    /// whether `mct_ms` was measured or predicted
    #[serde(default)]
    pub mct_src: MctSource,
    /// counted work units per tracked frame
    pub work: f64,
    /// mean centre location error, px
    pub cle: f64,
    /// precision at 20 px
    pub p20: f64,
    /// success AUC
    pub auc: f64,
    /// the last box is below a quarter of the initial box's area on some sequence
    pub collapsed: bool,
    /// last box area / initial box area (smallest over sequences)
    pub final_area_ratio: f64,
}

/// Picks the two minimised objectives (cost, accuracy) from records.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct Objectives {
    pub accuracy: AccuracyKind,
    pub cost: CostMode,
}

impl Objectives {
    pub fn cost(&self, r: &Record) -> f64 {
        match self.cost {
            CostMode::Measured | CostMode::Calibrated => r.mct_ms,
            CostMode::Counted => r.work,
        }
    }
    pub fn accuracy(&self, r: &Record) -> f64 {
        match self.accuracy {
            AccuracyKind::Iou => 1.0 - r.auc,
            AccuracyKind::Cle => r.cle,
        }
    }
    /// `[cost, accuracy]`, non-finite values replaced by a large finite number so that
    /// sorting and dominance stay total.
    pub fn point(&self, r: &Record) -> [f64; 2] {
        let fix = |v: f64| if v.is_finite() { v } else { 1e300 };
        [fix(self.cost(r)), fix(self.accuracy(r))]
    }
    pub fn cost_label(&self) -> &'static str {
        match self.cost {
            CostMode::Measured | CostMode::Calibrated => "MCT, ms/frame",
            CostMode::Counted => "work units/frame",
        }
    }
    pub fn accuracy_label(&self) -> &'static str {
        match self.accuracy {
            AccuracyKind::Iou => "1 - success AUC",
            AccuracyKind::Cle => "mean centre error, px",
        }
    }
}

/// `a` Pareto-dominates `b` (both minimised).
#[inline]
pub fn dominates(a: &[f64; 2], b: &[f64; 2]) -> bool {
    a[0] <= b[0] && a[1] <= b[1] && (a[0] < b[0] || a[1] < b[1])
}

/// Pareto rank of every point by successive non-dominated fronts (1 = first front).
pub fn pareto_ranks(pts: &[[f64; 2]]) -> Vec<usize> {
    let n = pts.len();
    let mut rank = vec![0usize; n];
    let mut left: Vec<usize> = (0..n).collect();
    let mut r = 1;
    while !left.is_empty() {
        let front: Vec<usize> =
            left.iter().copied().filter(|&i| !left.iter().any(|&j| j != i && dominates(&pts[j], &pts[i]))).collect();
        for &i in &front {
            rank[i] = r;
        }
        left.retain(|i| rank[*i] == 0);
        r += 1;
    }
    rank
}

/// Indices of the non-dominated points.
pub fn nondominated(pts: &[[f64; 2]]) -> Vec<usize> {
    (0..pts.len()).filter(|&i| !pts.iter().any(|p| dominates(p, &pts[i]))).collect()
}

/// Exact hypervolume (area) dominated by `pts` and bounded by the reference point
/// `r` (both objectives minimised); points not strictly better than `r` add nothing.
pub fn hypervolume(pts: &[[f64; 2]], r: [f64; 2]) -> f64 {
    let mut p: Vec<[f64; 2]> = pts.iter().copied().filter(|p| p[0] < r[0] && p[1] < r[1]).collect();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let mut hv = 0.0;
    let mut best = r[1];
    for q in p {
        if q[1] < best {
            hv += (r[0] - q[0]) * (best - q[1]);
            best = q[1];
        }
    }
    hv
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn catalogue_has_1981_descriptors_of_3_or_more() {
        let all = all_descriptors(MIN_GENES);
        assert_eq!(all.len(), 2048 - 1 - 11 - 55);
        assert!(all.iter().all(|s| s.len() >= 3));
    }

    #[test]
    fn ranks_and_hypervolume() {
        let pts = [[1.0, 5.0], [2.0, 2.0], [5.0, 1.0], [3.0, 3.0], [6.0, 6.0]];
        assert_eq!(pareto_ranks(&pts), vec![1, 1, 1, 2, 3]);
        assert_eq!(nondominated(&pts), vec![0, 1, 2]);
        // staircase under reference (6, 6): 5*1 + 4*3 + 1*1 = 18
        assert!((hypervolume(&pts, [6.0, 6.0]) - 18.0).abs() < 1e-12);
    }
}
