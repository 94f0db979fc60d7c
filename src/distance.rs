//! Distances between covariance descriptors.
//! * `jbld`: Jensen-Bregman LogDet divergence (Cherian et al.),
//!   `logdet((A+B)/2) - (logdet A + logdet B)/2`, via Cholesky; the model's log-det is
//!   cached, so a candidate costs two `d x d` Cholesky factorisations. Default.
//! * `logeuclid`: `||log A - log B||_F` (Arsigny et al.); the model's log is cached.
//! * `airm`: affine-invariant Riemannian metric (Förstner/Pennec),
//!   `sqrt(sum ln^2 lambda_i(B^-1/2 A B^-1/2))`; the model's Cholesky inverse is cached.
//!
//! All are symmetric, zero on equal inputs and never NaN on regularised inputs.

use crate::covariance::{
    jbld_from_sums, jbld_from_sums2, jbld_packed, jbld_packed2, jbld_packed4, packed_cov_from_sums, Scratch, SymMat,
};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use std::str::FromStr;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Metric {
    #[default]
    Jbld,
    LogEuclid,
    Airm,
}

impl Metric {
    pub fn name(self) -> &'static str {
        match self {
            Metric::Jbld => "jbld",
            Metric::LogEuclid => "logeuclid",
            Metric::Airm => "airm",
        }
    }
}

impl FromStr for Metric {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "jbld" => Ok(Metric::Jbld),
            "logeuclid" | "log-euclidean" | "le" => Ok(Metric::LogEuclid),
            "airm" | "affine" => Ok(Metric::Airm),
            _ => Err(format!("unknown distance '{s}' (jbld, logeuclid, airm)")),
        }
    }
}

/// Matrix logarithm of an SPD matrix (eigenvalues floored at a tiny positive value).
pub fn spd_log(m: &SymMat) -> DMatrix<f64> {
    spd_map(m, |l| l.max(1e-300).ln())
}

/// Matrix exponential of a symmetric matrix.
pub fn sym_exp(m: &DMatrix<f64>) -> DMatrix<f64> {
    let e = nalgebra::SymmetricEigen::new(m.clone());
    let d = DMatrix::from_diagonal(&e.eigenvalues.map(|l| l.exp()));
    &e.eigenvectors * d * e.eigenvectors.transpose()
}

fn spd_map(m: &SymMat, f: impl Fn(f64) -> f64) -> DMatrix<f64> {
    let e = nalgebra::SymmetricEigen::new(m.to_dmatrix());
    let d = DMatrix::from_diagonal(&e.eigenvalues.map(f));
    &e.eigenvectors * d * e.eigenvectors.transpose()
}

/// A model descriptor with what its metric can precompute.
#[derive(Clone, Debug)]
pub struct Model {
    pub metric: Metric,
    pub cov: SymMat,
    /// the model's packed upper triangle (hot path)
    upper: Vec<f64>,
    logdet: f64,
    log: Option<DMatrix<f64>>,
    chol_inv: Option<DMatrix<f64>>,
}

impl Model {
    pub fn new(metric: Metric, cov: SymMat) -> Model {
        let logdet = cov.logdet_robust();
        let log = (metric == Metric::LogEuclid).then(|| spd_log(&cov));
        let chol_inv = (metric == Metric::Airm).then(|| {
            let c = cov.to_dmatrix();
            match c.clone().cholesky() {
                Some(ch) => ch.l().try_inverse().unwrap_or_else(|| DMatrix::identity(cov.d, cov.d)),
                None => {
                    let mut c2 = c;
                    let load = cov.trace().abs().max(1.0) * 1e-9;
                    for i in 0..cov.d {
                        c2[(i, i)] += load;
                    }
                    c2.cholesky()
                        .map(|ch| ch.l().try_inverse().unwrap())
                        .unwrap_or_else(|| DMatrix::identity(cov.d, cov.d))
                }
            }
        });
        Model { metric, cov, upper: cov.upper(), logdet, log, chol_inv }
    }

    /// Distance from the model to a candidate given as a packed upper triangle (the
    /// hot path of the tracker; for JBLD no allocation and a fixed-size LDL^T).
    #[inline(always)]
    pub fn distance_packed(&self, c: &[f64]) -> f64 {
        match self.metric {
            Metric::Jbld => crate::dispatch_d!(self.cov.d, jbld_packed(c, &self.upper, self.logdet)),
            _ => self.distance(&SymMat::from_upper(self.cov.d, c)),
        }
    }

    /// Distances from models `a` and `b` to candidates `ca` and `cb` (packed upper):
    /// for two JBLD models of one dimension their factorisations interleave
    /// ([`crate::covariance::jbld_packed2`]), else two [`Self::distance_packed`].
    #[inline(always)]
    pub fn distance_packed2(a: &Model, b: &Model, ca: &[f64], cb: &[f64]) -> [f64; 2] {
        if a.metric == Metric::Jbld && b.metric == Metric::Jbld && a.cov.d == b.cov.d {
            crate::dispatch_d!(a.cov.d, jbld_packed2([ca, cb], [&a.upper, &b.upper], [a.logdet, b.logdet]))
        } else {
            [a.distance_packed(ca), b.distance_packed(cb)]
        }
    }

    /// [`Self::distance_packed2`] for four models and candidates (eight factorisations
    /// side by side for four JBLD models of one dimension, in `l8`).
    #[inline(always)]
    pub fn distance_packed4(m: [&Model; 4], c: [&[f64]; 4], l8: &mut crate::covariance::Lanes8) -> [f64; 4] {
        let d = m[0].cov.d;
        if m.iter().all(|m| m.metric == Metric::Jbld && m.cov.d == d) {
            crate::dispatch_d!(
                d,
                jbld_packed4(
                    c,
                    [&m[0].upper, &m[1].upper, &m[2].upper, &m[3].upper],
                    [m[0].logdet, m[1].logdet, m[2].logdet, m[3].logdet],
                    l8
                )
            )
        } else {
            let [a, b] = Model::distance_packed2(m[0], m[1], c[0], c[1]);
            let [e, f] = Model::distance_packed2(m[2], m[3], c[2], c[3]);
            [a, b, e, f]
        }
    }

    /// Distance from the model to window `r` of an integral tensor (the tracker's hot
    /// path): sums gathered into `sc`, JBLD with fixed-size LDL^T, no allocation.
    #[inline]
    pub fn distance_window(
        &self,
        it: &crate::integral::IntegralTensor,
        r: &crate::geometry::IRect,
        sub: Option<&crate::integral::SubIndex>,
        sc: &mut Scratch,
    ) -> f64 {
        it.window_sums(r, sub, &mut sc.sums);
        let n = match sub {
            Some(si) if si.n.is_some() => crate::integral::guard_count(it.window_count(r, sub), &mut sc.sums),
            _ => r.area() as f64,
        };
        self.distance_from_sums(n, sc)
    }

    /// Distances from the model to two windows whose sums are in `sc.sums` and
    /// `sc.sums2` (`n` pixels each): the same values as two [`Self::distance_from_sums`]
    /// calls, faster for JBLD (the two factorisations interleave).
    #[inline]
    pub fn distance_from_sums2(&self, n: [f64; 2], sc: &mut Scratch) -> [f64; 2] {
        match self.metric {
            Metric::Jbld => crate::dispatch_d!(self.cov.d, jbld_from_sums2(n, &self.upper, self.logdet, sc)),
            _ => {
                let a = self.distance_from_sums(n[0], sc);
                std::mem::swap(&mut sc.sums, &mut sc.sums2);
                let b = self.distance_from_sums(n[1], sc);
                std::mem::swap(&mut sc.sums, &mut sc.sums2);
                [a, b]
            }
        }
    }

    /// Distance from the model to the window whose `n` pixels' sums are in `sc.sums`.
    #[inline]
    pub fn distance_from_sums(&self, n: f64, sc: &mut Scratch) -> f64 {
        let d = self.cov.d;
        match self.metric {
            Metric::Jbld => crate::dispatch_d!(d, jbld_from_sums(n, &self.upper, self.logdet, sc)),
            _ => {
                let (p, q) = sc.sums.split_at(d);
                crate::dispatch_d!(d, packed_cov_from_sums(p, q, n, &mut sc.c));
                self.distance(&SymMat::from_upper(d, &sc.c))
            }
        }
    }

    /// Distance from the model to `c`.
    #[inline]
    pub fn distance(&self, c: &SymMat) -> f64 {
        match self.metric {
            Metric::Jbld => {
                let m = c.mean_with(&self.cov);
                let v = m.logdet_robust() - 0.5 * (c.logdet_robust() + self.logdet);
                v.max(0.0)
            }
            Metric::LogEuclid => {
                let l = spd_log(c);
                (l - self.log.as_ref().unwrap()).norm()
            }
            Metric::Airm => {
                let li = self.chol_inv.as_ref().unwrap();
                let x = li * c.to_dmatrix() * li.transpose();
                let x = (&x + x.transpose()) * 0.5;
                let e = nalgebra::SymmetricEigen::new(x);
                e.eigenvalues.iter().map(|l| l.max(1e-300).ln().powi(2)).sum::<f64>().sqrt()
            }
        }
    }
}

/// Distance between two descriptors (no caching).
pub fn distance(metric: Metric, a: &SymMat, b: &SymMat) -> f64 {
    Model::new(metric, *b).distance(a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn spd_from(v: &[f64], d: usize) -> SymMat {
        // A = B B^T + 0.1 I
        let b = DMatrix::from_fn(d, d, |i, j| v[i * d + j]);
        let a = &b * b.transpose() + DMatrix::identity(d, d) * 0.1;
        SymMat::from_dmatrix(&a)
    }

    fn congruence(a: &SymMat, g: &DMatrix<f64>) -> SymMat {
        SymMat::from_dmatrix(&(g * a.to_dmatrix() * g.transpose()))
    }

    const METRICS: [Metric; 3] = [Metric::Jbld, Metric::LogEuclid, Metric::Airm];

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn symmetric_and_zero_on_equal(va in prop::collection::vec(-2.0f64..2.0, 16), vb in prop::collection::vec(-2.0f64..2.0, 16)) {
            let a = spd_from(&va, 4);
            let b = spd_from(&vb, 4);
            for m in METRICS {
                let dab = distance(m, &a, &b);
                let dba = distance(m, &b, &a);
                prop_assert!(dab.is_finite() && dab >= 0.0);
                prop_assert!((dab - dba).abs() <= 1e-7 * (1.0 + dab), "{m:?} {dab} {dba}");
                prop_assert!(distance(m, &a, &a) < 1e-7, "{m:?} self-distance");
            }
        }

        #[test]
        fn two_models_at_once_give_each_its_own_distance(va in prop::collection::vec(-2.0f64..2.0, 25), vb in prop::collection::vec(-2.0f64..2.0, 25), vm in prop::collection::vec(-2.0f64..2.0, 25), vn in prop::collection::vec(-2.0f64..2.0, 25), flat in proptest::bool::ANY) {
            // the paired path (parts of the improved tracker) against one at a time,
            // bit for bit; a near-singular candidate (flat: only the regularisation)
            let (mut a, b) = (spd_from(&va, 5), spd_from(&vb, 5));
            if flat {
                a = SymMat::zeros(5);
                a.regularise();
            }
            let (m, n) = (Model::new(Metric::Jbld, spd_from(&vm, 5)), Model::new(Metric::Jbld, spd_from(&vn, 5)));
            let (ua, ub) = (a.upper(), b.upper());
            let [x, y] = Model::distance_packed2(&m, &n, &ua, &ub);
            prop_assert_eq!((x.to_bits(), y.to_bits()), (m.distance_packed(&ua).to_bits(), n.distance_packed(&ub).to_bits()));
            prop_assert!((x - m.distance(&a)).abs() <= 1e-9 * (1.0 + x), "{} vs {}", x, m.distance(&a));
            prop_assert!((y - n.distance(&b)).abs() <= 1e-9 * (1.0 + y));
        }

        #[test]
        fn four_models_at_once_give_each_its_own_distance(v in prop::collection::vec(-2.0f64..2.0, 8 * 36), d in 1usize..=6, flat in 0usize..5) {
            // the four-part path against one at a time, bit for bit, in a scratch left
            // dirty by an earlier call of another dimension; candidate `flat` (if < 4)
            // near-singular
            let mut l8 = crate::covariance::Lanes8::default();
            let _ = Model::distance_packed4([&Model::new(Metric::Jbld, SymMat::identity(7)); 4], [&SymMat::identity(7).upper(); 4], &mut l8);
            let c: Vec<SymMat> = (0..4).map(|q| if q == flat { let mut z = SymMat::zeros(d); z.regularise(); z } else { spd_from(&v[q * 36..], d) }).collect();
            let m: Vec<Model> = (4..8).map(|q| Model::new(Metric::Jbld, spd_from(&v[q * 36..], d))).collect();
            let u: Vec<Vec<f64>> = c.iter().map(|c| c.upper()).collect();
            let got = Model::distance_packed4([&m[0], &m[1], &m[2], &m[3]], [&u[0], &u[1], &u[2], &u[3]], &mut l8);
            for q in 0..4 {
                prop_assert_eq!(got[q].to_bits(), m[q].distance_packed(&u[q]).to_bits(), "candidate {}", q);
            }
        }

        #[test]
        fn affine_invariance_of_jbld_and_airm(va in prop::collection::vec(-2.0f64..2.0, 9), vb in prop::collection::vec(-2.0f64..2.0, 9), vg in prop::collection::vec(-2.0f64..2.0, 9)) {
            let a = spd_from(&va, 3);
            let b = spd_from(&vb, 3);
            let g = DMatrix::from_fn(3, 3, |i, j| vg[i * 3 + j]) + DMatrix::identity(3, 3) * 3.0;
            prop_assume!(g.determinant().abs() > 0.5);
            let (ga, gb) = (congruence(&a, &g), congruence(&b, &g));
            for m in [Metric::Jbld, Metric::Airm] {
                let d0 = distance(m, &a, &b);
                let d1 = distance(m, &ga, &gb);
                prop_assert!((d0 - d1).abs() <= 1e-6 * (1.0 + d0), "{m:?}: {d0} vs {d1}");
            }
        }

        #[test]
        fn log_euclid_invariant_under_rotation_and_scaling(va in prop::collection::vec(-2.0f64..2.0, 9), vb in prop::collection::vec(-2.0f64..2.0, 9), theta in 0.0f64..std::f64::consts::TAU, s in 0.1f64..10.0) {
            let a = spd_from(&va, 3);
            let b = spd_from(&vb, 3);
            let r = nalgebra::Rotation3::from_euler_angles(theta, 0.3 * theta, 0.7).into_inner();
            let r = DMatrix::from_fn(3, 3, |i, j| r[(i, j)]);
            let d0 = distance(Metric::LogEuclid, &a, &b);
            let d1 = distance(Metric::LogEuclid, &congruence(&a, &r), &congruence(&b, &r));
            let sa = SymMat::from_dmatrix(&(a.to_dmatrix() * s));
            let sb = SymMat::from_dmatrix(&(b.to_dmatrix() * s));
            let d2 = distance(Metric::LogEuclid, &sa, &sb);
            prop_assert!((d0 - d1).abs() <= 1e-6 * (1.0 + d0));
            prop_assert!((d0 - d2).abs() <= 1e-6 * (1.0 + d0));
        }
    }

    #[test]
    fn known_values() {
        // For diagonal matrices all three have closed forms.
        let a = SymMat::from_rows(&[vec![1.0, 0.0], vec![0.0, 4.0]]);
        let b = SymMat::identity(2);
        let airm = distance(Metric::Airm, &a, &b);
        assert!((airm - 4f64.ln()).abs() < 1e-12);
        let le = distance(Metric::LogEuclid, &a, &b);
        assert!((le - 4f64.ln()).abs() < 1e-12);
        let jb = distance(Metric::Jbld, &a, &b);
        assert!((jb - (2.5f64.ln() - 0.5 * 4f64.ln())).abs() < 1e-12);
        // flat (regularised zero) matrix against a textured one: finite
        let mut z = SymMat::zeros(2);
        z.regularise();
        assert!(distance(Metric::Jbld, &z, &a).is_finite());
        assert!(distance(Metric::Airm, &z, &a).is_finite());
    }
}

/// Weighted log-Euclidean mean of SPD matrices given by their matrix logarithms
/// (`spd_log`): `exp(sum_i w_i log C_i / sum_i w_i)` (Arsigny et al. 2007). Used by the
/// tracker's model update; callers cache the logs, so a new mean costs one
/// eigendecomposition. Returns `None` for no input or non-positive total weight.
pub fn log_euclidean_mean_of_logs(logs: &[&DMatrix<f64>], weights: &[f64]) -> Option<SymMat> {
    if logs.is_empty() || logs.len() != weights.len() {
        return None;
    }
    let total: f64 = weights.iter().sum();
    if !(total > 0.0) {
        return None;
    }
    let mut acc = logs[0] * (weights[0] / total);
    for (l, w) in logs.iter().zip(weights).skip(1) {
        // acc + l w in place (the same sums as `acc += l * w`, without a temporary)
        let w = *w / total;
        acc.zip_apply(*l, |a, b| *a += b * w);
    }
    Some(SymMat::from_dmatrix(&sym_exp(&acc)))
}

/// Weighted log-Euclidean mean of SPD matrices (see [`log_euclidean_mean_of_logs`]).
pub fn log_euclidean_mean(mats: &[SymMat], weights: &[f64]) -> Option<SymMat> {
    let logs: Vec<DMatrix<f64>> = mats.iter().map(spd_log).collect();
    let refs: Vec<&DMatrix<f64>> = logs.iter().collect();
    log_euclidean_mean_of_logs(&refs, weights)
}

#[cfg(test)]
mod mean_tests {
    use super::*;

    #[test]
    fn log_euclidean_mean_of_commuting_matrices_is_geometric() {
        // diagonal matrices: the mean is the element-wise weighted geometric mean
        let a = SymMat::from_rows(&[vec![1.0, 0.0], vec![0.0, 4.0]]);
        let b = SymMat::from_rows(&[vec![4.0, 0.0], vec![0.0, 1.0]]);
        let m = log_euclidean_mean(&[a, b], &[1.0, 1.0]).unwrap();
        assert!((m.get(0, 0) - 2.0).abs() < 1e-9 && (m.get(1, 1) - 2.0).abs() < 1e-9, "{m:?}");
        assert!(m.get(0, 1).abs() < 1e-9);
        let m = log_euclidean_mean(&[a, b], &[3.0, 1.0]).unwrap();
        assert!((m.get(0, 0) - 4f64.powf(0.25)).abs() < 1e-9, "{m:?}");
        // mean of copies is the matrix itself; it lies between its inputs in JBLD
        let c = SymMat::from_rows(&[vec![2.0, 0.5], vec![0.5, 1.0]]);
        let m = log_euclidean_mean(&[c, c, c], &[1.0, 2.0, 3.0]).unwrap();
        assert!(m.rel_frobenius(&c) < 1e-9);
        let mab = log_euclidean_mean(&[a, c], &[1.0, 1.0]).unwrap();
        assert!(distance(Metric::Jbld, &mab, &a) < distance(Metric::Jbld, &c, &a));
        assert!(log_euclidean_mean(&[], &[]).is_none());
        assert!(log_euclidean_mean(&[a], &[0.0]).is_none());
    }
}

/// The covariance module's fixed-size kernels against the distances they implement.
#[cfg(test)]
mod kernel_tests {
    use super::*;
    use crate::covariance::*;
    #[test]
    fn gaussian_embedding_is_spd_and_affine_invariant_under_jbld() {
        let c = SymMat::from_rows(&[vec![4.0, 1.0, 0.5], vec![1.0, 3.0, 0.2], vec![0.5, 0.2, 2.0]]);
        let c2 = SymMat::from_rows(&[vec![3.0, 0.4, 0.1], vec![0.4, 5.0, 0.3], vec![0.1, 0.3, 1.0]]);
        let (m, m2) = ([1.0, -2.0, 0.5], [0.3, 0.7, -1.0]);
        let g = c.gaussian_embedding(&m);
        assert_eq!(g.d, 4);
        assert!(g.logdet().is_some());
        // det G = det C (Schur complement)
        assert!((g.logdet().unwrap() - c.logdet().unwrap()).abs() < 1e-12);
        // an offset b of the features (mean + b, same covariance) leaves JBLD unchanged
        let b = [10.0, -3.0, 7.0];
        let sh = |m: &[f64; 3]| [m[0] + b[0], m[1] + b[1], m[2] + b[2]];
        let jb = |a: &SymMat, b: &SymMat| distance(Metric::Jbld, a, b);
        let d0 = jb(&g, &c2.gaussian_embedding(&m2));
        let d1 = jb(&c.gaussian_embedding(&sh(&m)), &c2.gaussian_embedding(&sh(&m2)));
        assert!(d0 > 0.01 && (d0 - d1).abs() < 1e-9 * d0, "{d0} {d1}");
        // equal covariances, different means: the embedding tells them apart
        assert!(jb(&c.gaussian_embedding(&m), &c.gaussian_embedding(&m2)) > 0.1);
        assert!(jb(&c.gaussian_embedding(&m), &c.gaussian_embedding(&m)).abs() < 1e-12);
    }

    /// Window sums (`p` then packed `q`) of pixels' `d` features.
    fn sums_of(px: &[Vec<f64>], d: usize) -> Vec<f64> {
        let mut s = vec![0.0; d + d * (d + 1) / 2];
        for f in px {
            let mut k = d;
            for i in 0..d {
                s[i] += f[i];
                for j in i..d {
                    s[k] += f[i] * f[j];
                    k += 1;
                }
            }
        }
        s
    }

    fn pair_matches_singles<const D: usize>() {
        let mut seed = 12345u64;
        let mut rnd = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let px = |rnd: &mut dyn FnMut() -> f64, n: usize, flat: bool| -> Vec<Vec<f64>> {
            (0..n).map(|_| (0..D).map(|i| if flat { 7.0 } else { rnd() * 255.0 + i as f64 }).collect()).collect()
        };
        let ms = sums_of(&px(&mut rnd, 60, false), D);
        let mut mc = vec![0.0; D * (D + 1) / 2];
        packed_cov_from_sums::<D>(&ms[..D], &ms[D..], 60.0, &mut mc);
        let ld_m = SymMat::from_upper(D, &mc).logdet_robust();
        // ordinary windows, a flat one and a one-pixel one (only the regularisation
        // keeps those two SPD, with a tiny determinant), in every pairing
        let wins = [px(&mut rnd, 40, false), px(&mut rnd, 25, true), px(&mut rnd, 1, false), px(&mut rnd, 90, false)];
        let mut sc = Scratch::default();
        for a in &wins {
            for b in &wins {
                let (sa, sb) = (sums_of(a, D), sums_of(b, D));
                let (na, nb) = (a.len() as f64, b.len() as f64);
                sc.sums[..sa.len()].copy_from_slice(&sa);
                let da = jbld_from_sums::<D>(na, &mc, ld_m, &mut sc);
                sc.sums[..sb.len()].copy_from_slice(&sb);
                let db = jbld_from_sums::<D>(nb, &mc, ld_m, &mut sc);
                sc.sums[..sa.len()].copy_from_slice(&sa);
                sc.sums2[..sb.len()].copy_from_slice(&sb);
                let [pa, pb] = jbld_from_sums2::<D>([na, nb], &mc, ld_m, &mut sc);
                assert_eq!((pa.to_bits(), pb.to_bits()), (da.to_bits(), db.to_bits()), "D={D}");
                // and it is the divergence the general code computes
                let mut ca = vec![0.0; D * (D + 1) / 2];
                packed_cov_from_sums::<D>(&sa[..D], &sa[D..], na, &mut ca);
                let r = distance(Metric::Jbld, &SymMat::from_upper(D, &ca), &SymMat::from_upper(D, &mc));
                assert!(da.is_finite() && (da - r).abs() <= 1e-9 * (1.0 + r), "D={D}: {da} vs {r}");
            }
        }
    }

    #[test]
    fn two_windows_at_once_give_each_windows_own_divergence() {
        pair_matches_singles::<1>();
        pair_matches_singles::<3>();
        pair_matches_singles::<5>();
        pair_matches_singles::<11>();
    }
}
