//! The calibrated cost model (`--cost calibrated`): the MCT of most genotypes predicted
//! by a linear model fitted to the MCTs measured for the others.
//!
//! A study evaluates hundreds of genotypes, and measuring each one's standalone MCT
//! (`scoring::measure_mct`: 24 timed tracker steps) is a large share of a run. The time of a step is close to additive in what the descriptor computes: a
//! cost per feature (its image), one per covariance entry (`d^2`), and one per unit of
//! the counted work of its own track (search regions grow while a tracker is lost, so
//! a poor descriptor searches more). So:
//!
//! `MCT ~ c0 + sum_f c_f [f in set] + c_d d^2 + c_w work`
//!
//! fitted by least squares (SVD, rank-deficient columns given no weight) to the
//! measured genotypes: the first `first` genotypes a study scores, then one in
//! `every`. Every other genotype gets the model's prediction, refreshed whenever the
//! fit changes (the cache's predicted records with it), never below half the smallest
//! measured MCT. The error is reported two ways: the *prospective* error of each later
//! measurement against the prediction made just before it (out of sample; kept for the
//! running process), and the leave-one-out error over every measured genotype
//! (computed from the measurements alone, so also after `--resume`). The optimiser
//! measures the final front's members before it reports them
//! (`Scorer::confirm`), so every reported front MCT is a measurement.

use super::objectives::{MctSource, Record};
use crate::features::FeatureSet;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Which genotypes are measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CalibrationParams {
    /// the first genotypes scored, all measured
    pub first: usize,
    /// then one in this many
    pub every: usize,
}

impl Default for CalibrationParams {
    fn default() -> Self {
        CalibrationParams { first: 48, every: 8 }
    }
}

/// Error summary of predictions against measurements (relative: |pred - meas| / meas).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ErrorStats {
    pub n: usize,
    pub median: f64,
    pub p90: f64,
    pub max: f64,
}

impl ErrorStats {
    pub fn of(mut rel: Vec<f64>) -> Option<ErrorStats> {
        rel.retain(|v| v.is_finite());
        if rel.is_empty() {
            return None;
        }
        rel.sort_by(f64::total_cmp);
        let q = |p: f64| rel[((rel.len() - 1) as f64 * p).round() as usize];
        Some(ErrorStats { n: rel.len(), median: q(0.5), p90: q(0.9), max: rel[rel.len() - 1] })
    }
}

/// The model's inputs for a genotype: 1, the catalogue's bits, d^2, work / 1e6.
pub fn inputs(set: FeatureSet, work: f64) -> Vec<f64> {
    let n = super::chromosome::n_genes();
    let mut x = Vec::with_capacity(n + 3);
    x.push(1.0);
    x.extend((0..n).map(|i| ((set.0 >> i) & 1) as f64));
    let d = set.len() as f64;
    x.push(d * d);
    x.push(if work.is_finite() { work / 1e6 } else { 0.0 });
    x
}

/// Least-squares coefficients of `y ~ x` (rows of `xs`); `None` without data.
fn fit(xs: &[Vec<f64>], ys: &[f64]) -> Option<Vec<f64>> {
    if xs.is_empty() {
        return None;
    }
    let k = xs[0].len();
    let a = DMatrix::from_fn(xs.len(), k, |i, j| xs[i][j]);
    let b = DVector::from_column_slice(ys);
    let svd = a.svd(true, true);
    let smax = svd.singular_values.max();
    let c = svd.solve(&b, smax * 1e-10).ok()?;
    Some(c.iter().copied().collect())
}

fn dot(c: &[f64], x: &[f64]) -> f64 {
    c.iter().zip(x).map(|(a, b)| a * b).sum()
}

/// The measured genotypes and the fit (see the module header).
#[derive(Clone, Debug)]
pub struct Calibration {
    pub params: CalibrationParams,
    /// genotypes this study has scored (measured or not), in order
    pub scored: usize,
    /// measured genotypes: (set, inputs, MCT ms)
    points: Vec<(FeatureSet, Vec<f64>, f64)>,
    coef: Option<Vec<f64>>,
    /// (prediction, measurement) of measurements made after a fit existed
    prospective: Vec<(f64, f64)>,
}

impl Calibration {
    pub fn new(params: CalibrationParams) -> Calibration {
        Calibration { params, scored: 0, points: Vec::new(), coef: None, prospective: Vec::new() }
    }

    /// Whether the `i`-th genotype scored (0-based) is measured.
    pub fn measures(&self, i: usize) -> bool {
        i < self.params.first || (i - self.params.first).is_multiple_of(self.params.every.max(1))
    }

    /// Takes the measurements among `recs` (a resumed study's cache, in evaluation
    /// order) and counts them all as scored.
    pub fn restore(&mut self, recs: &[Record]) {
        self.scored = recs.len();
        for r in recs {
            if r.mct_src == MctSource::Measured && r.mct_ms.is_finite() {
                self.points.push((r.set, inputs(r.set, r.work), r.mct_ms));
            }
        }
        self.refit();
    }

    /// Adds a measured genotype (`refit` afterwards), noting its prospective error.
    pub fn add(&mut self, r: &Record) {
        if !(r.mct_ms.is_finite() && r.mct_ms > 0.0) {
            return;
        }
        if let Some(p) = self.predict(r.set, r.work) {
            self.prospective.push((p, r.mct_ms));
        }
        self.points.retain(|p| p.0 != r.set);
        self.points.push((r.set, inputs(r.set, r.work), r.mct_ms));
    }

    pub fn refit(&mut self) {
        let xs: Vec<Vec<f64>> = self.points.iter().map(|p| p.1.clone()).collect();
        let ys: Vec<f64> = self.points.iter().map(|p| p.2).collect();
        self.coef = fit(&xs, &ys);
    }

    fn floor(&self) -> f64 {
        0.5 * self.points.iter().map(|p| p.2).fold(f64::INFINITY, f64::min)
    }

    /// The model's MCT of a genotype, ms (`None` before any measurement).
    pub fn predict(&self, set: FeatureSet, work: f64) -> Option<f64> {
        let c = self.coef.as_ref()?;
        Some(dot(c, &inputs(set, work)).max(self.floor()))
    }

    /// Sets a predicted record's MCT from the current fit (measured ones are left).
    pub fn refresh(&self, r: &mut Record) {
        if r.mct_src == MctSource::Model {
            if let Some(p) = self.predict(r.set, r.work) {
                r.mct_ms = p;
            }
        }
    }

    pub fn measured(&self) -> usize {
        self.points.len()
    }

    /// Leave-one-out relative errors of the fit over the measured genotypes.
    pub fn leave_one_out(&self) -> Option<ErrorStats> {
        if self.points.len() < 3 {
            return None;
        }
        let floor = self.floor();
        let rel = (0..self.points.len())
            .filter_map(|i| {
                let (xs, ys): (Vec<Vec<f64>>, Vec<f64>) =
                    self.points.iter().enumerate().filter(|(j, _)| *j != i).map(|(_, p)| (p.1.clone(), p.2)).unzip();
                let c = fit(&xs, &ys)?;
                let (_, x, y) = &self.points[i];
                Some((dot(&c, x).max(floor) - y).abs() / y)
            })
            .collect();
        ErrorStats::of(rel)
    }

    pub fn prospective(&self) -> Option<ErrorStats> {
        ErrorStats::of(self.prospective.iter().map(|(p, m)| (p - m).abs() / m).collect())
    }

    /// The summary's account of the model: coefficients by input, errors.
    pub fn report(&self) -> serde_json::Value {
        // the genes the model was fitted over (11 colour features, or the whole catalogue
        // on an RGB-D run): its inputs are 1, those bits, d^2 and work
        let genes = self.coef.as_ref().map_or(0, |c| c.len().saturating_sub(3));
        let mut names = vec!["constant".to_string()];
        names.extend(crate::features::Feature::ALL.iter().take(genes).map(|f| f.name().to_string()));
        names.push("d^2".into());
        names.push("work/1e6".into());
        let coef: serde_json::Map<String, serde_json::Value> = match &self.coef {
            Some(c) => names.iter().zip(c).map(|(n, v)| (n.clone(), serde_json::json!(v))).collect(),
            None => serde_json::Map::new(),
        };
        serde_json::json!({
            "model": "MCT ms ~ constant + per-feature costs + c * d^2 + c * work/1e6 (least squares over the measured genotypes)",
            "first_measured": self.params.first,
            "then_one_in": self.params.every,
            "measured": self.points.len(),
            "scored": self.scored,
            "coefficients_ms": coef,
            "leave_one_out_relative_error": self.leave_one_out(),
            "prospective_relative_error": self.prospective(),
        })
    }

    /// One line for the console.
    pub fn summary_line(&self) -> String {
        let f = |s: Option<ErrorStats>| {
            s.map_or("n/a".to_string(), |s| {
                format!(
                    "median {:.1}%, p90 {:.1}%, max {:.1}% (n {})",
                    100.0 * s.median,
                    100.0 * s.p90,
                    100.0 * s.max,
                    s.n
                )
            })
        };
        format!(
            "MCT cost model: measured {} of {} genotypes; prospective error {}; leave-one-out {}",
            self.points.len(),
            self.scored,
            f(self.prospective()),
            f(self.leave_one_out())
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(bits: &str, work: f64, mct: f64, src: MctSource) -> Record {
        Record {
            set: FeatureSet::parse(bits).unwrap(),
            mct_ms: mct,
            mct_src: src,
            work,
            cle: 0.0,
            p20: 0.0,
            auc: 0.0,
            collapsed: false,
            final_area_ratio: 1.0,
        }
    }

    /// A cost that is exactly the model's form is recovered, and so predicted.
    #[test]
    fn an_additive_cost_is_recovered_and_predicted() {
        let n = FeatureSet::catalogue_len();
        let per: Vec<f64> = (0..n).map(|i| 0.01 * (i as f64 + 1.0)).collect();
        let truth = |s: FeatureSet, w: f64| {
            0.2 + (0..n).filter(|i| (s.0 >> i) & 1 == 1).map(|i| per[i]).sum::<f64>()
                + 0.003 * (s.len() * s.len()) as f64
                + 0.5 * w / 1e6
        };
        let mut cal = Calibration::new(CalibrationParams { first: 4, every: 3 });
        let sets = super::super::chromosome::all_descriptors(3);
        // genotypes spread over the catalogue (in bit order the first ones lack the last features)
        for (i, s) in sets.iter().step_by(9).enumerate() {
            assert_eq!(cal.measures(i), i < 4 || (i - 4) % 3 == 0);
            if cal.measures(i) {
                let w = 1e5 * (1 + i % 7) as f64;
                cal.add(&rec(&s.bit_string(), w, truth(*s, w), MctSource::Measured));
                cal.refit();
            }
        }
        let s = sets[1501];
        let p = cal.predict(s, 3e5).unwrap();
        assert!((p - truth(s, 3e5)).abs() < 1e-9, "{p} vs {}", truth(s, 3e5));
        let loo = cal.leave_one_out().unwrap();
        assert!(loo.max < 1e-9, "{loo:?}");
        // a predicted record follows the fit, a measured one keeps its measurement
        let mut r = rec(&s.bit_string(), 3e5, 99.0, MctSource::Model);
        cal.refresh(&mut r);
        assert!((r.mct_ms - p).abs() < 1e-12);
        let mut m = rec(&s.bit_string(), 3e5, 99.0, MctSource::Measured);
        cal.refresh(&mut m);
        assert_eq!(m.mct_ms, 99.0);
    }

    /// Resuming takes the measured records only, and predictions stay above the floor.
    #[test]
    fn restore_takes_measurements_only_and_predictions_have_a_floor() {
        let mut cal = Calibration::new(CalibrationParams::default());
        cal.restore(&[
            rec("11100000000", 1e5, 1.0, MctSource::Measured),
            rec("11010000000", 1e5, 7.0, MctSource::Model),
            rec("11001000000", 2e5, 2.0, MctSource::Measured),
        ]);
        assert_eq!((cal.measured(), cal.scored), (2, 3));
        // far outside the data a linear fit may go negative: not below half the smallest
        let p = cal.predict(FeatureSet::parse("00000000111").unwrap(), -1e9).unwrap();
        assert!(p >= 0.5 - 1e-12, "{p}");
        assert!(cal.prospective().is_none());
    }
}
