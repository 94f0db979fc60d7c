//! Covariance matrices of feature windows: a small fixed-capacity symmetric matrix type
//! (no heap allocation on the hot path), SPD regularisation and Cholesky/log-det.
//!
//! Regularisation (applied to every window's covariance, model included):
//! `C_ii <- C_ii * (1 + REL_EPS) + ABS_EPS`. It is per feature (scale free: R in
//! 0..255 and Dir in radians are treated alike) and keeps flat regions (C = 0) positive
//! definite, so no distance is ever NaN.

use crate::features::MAX_FEATURES;

pub const REL_EPS: f64 = 1e-4;
pub const ABS_EPS: f64 = 1e-6;

/// Symmetric `d x d` matrix stored compactly (row-major, stride `d`) in a fixed array.
#[derive(Clone, Copy)]
pub struct SymMat {
    pub d: usize,
    pub a: [f64; MAX_FEATURES * MAX_FEATURES],
}

impl std::fmt::Debug for SymMat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let rows: Vec<Vec<f64>> = (0..self.d).map(|i| (0..self.d).map(|j| self.get(i, j)).collect()).collect();
        write!(f, "SymMat{rows:?}")
    }
}

impl PartialEq for SymMat {
    fn eq(&self, o: &SymMat) -> bool {
        self.d == o.d && self.a[..self.d * self.d] == o.a[..o.d * o.d]
    }
}

impl SymMat {
    pub fn zeros(d: usize) -> SymMat {
        assert!(d <= MAX_FEATURES, "descriptor of {d} features exceeds MAX_FEATURES={MAX_FEATURES}");
        SymMat { d, a: [0.0; MAX_FEATURES * MAX_FEATURES] }
    }

    pub fn identity(d: usize) -> SymMat {
        let mut m = SymMat::zeros(d);
        for i in 0..d {
            m.set(i, i, 1.0);
        }
        m
    }

    #[inline]
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.a[i * self.d + j]
    }

    #[inline]
    pub fn set(&mut self, i: usize, j: usize, v: f64) {
        let d = self.d;
        self.a[i * d + j] = v;
        self.a[j * d + i] = v;
    }

    pub fn from_rows(rows: &[Vec<f64>]) -> SymMat {
        let d = rows.len();
        let mut m = SymMat::zeros(d);
        for i in 0..d {
            for j in 0..d {
                m.a[i * d + j] = rows[i][j];
            }
        }
        m
    }

    pub fn trace(&self) -> f64 {
        (0..self.d).map(|i| self.get(i, i)).sum()
    }

    /// Principal sub-matrix on `idx` (rows and columns).
    pub fn principal(&self, idx: &[usize]) -> SymMat {
        let mut m = SymMat::zeros(idx.len());
        for (a, &i) in idx.iter().enumerate() {
            for (b, &j) in idx.iter().enumerate() {
                m.a[a * idx.len() + b] = self.get(i, j);
            }
        }
        m
    }

    /// Upper triangle, row by row (`d(d+1)/2` values).
    pub fn upper(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(self.d * (self.d + 1) / 2);
        for i in 0..self.d {
            for j in i..self.d {
                v.push(self.get(i, j));
            }
        }
        v
    }

    pub fn from_upper(d: usize, u: &[f64]) -> SymMat {
        let mut m = SymMat::zeros(d);
        let mut k = 0;
        for i in 0..d {
            for j in i..d {
                m.set(i, j, u[k]);
                k += 1;
            }
        }
        m
    }

    /// `(self + o) / 2`.
    #[inline]
    pub fn mean_with(&self, o: &SymMat) -> SymMat {
        let mut m = SymMat::zeros(self.d);
        let n = self.d * self.d;
        for k in 0..n {
            m.a[k] = 0.5 * (self.a[k] + o.a[k]);
        }
        m
    }

    /// Applies the SPD regularisation described in the module header.
    #[inline]
    pub fn regularise(&mut self) {
        for i in 0..self.d {
            let k = i * self.d + i;
            self.a[k] = self.a[k] * (1.0 + REL_EPS) + ABS_EPS;
        }
    }

    /// Log-determinant via Cholesky; `None` when the matrix is not positive definite.
    #[inline]
    pub fn logdet(&self) -> Option<f64> {
        let d = self.d;
        let mut l = self.a;
        let mut acc = 0.0;
        for j in 0..d {
            let mut s = l[j * d + j];
            for k in 0..j {
                s -= l[j * d + k] * l[j * d + k];
            }
            if !(s > 0.0) || !s.is_finite() {
                return None;
            }
            let ljj = s.sqrt();
            l[j * d + j] = ljj;
            acc += s.ln();
            let inv = 1.0 / ljj;
            for i in j + 1..d {
                let mut t = l[i * d + j];
                for k in 0..j {
                    t -= l[i * d + k] * l[j * d + k];
                }
                l[i * d + j] = t * inv;
            }
        }
        Some(acc)
    }

    /// Log-determinant that never fails: a matrix that is not positive definite (only
    /// possible through rounding) gets a growing diagonal load until it is.
    pub fn logdet_robust(&self) -> f64 {
        if let Some(v) = self.logdet() {
            return v;
        }
        let mut load = (self.trace().abs() / self.d as f64).max(1.0) * 1e-9;
        for _ in 0..40 {
            let mut m = *self;
            for i in 0..self.d {
                m.a[i * self.d + i] += load;
            }
            if let Some(v) = m.logdet() {
                return v;
            }
            load *= 10.0;
        }
        f64::MIN_POSITIVE.ln() * self.d as f64
    }

    pub fn to_dmatrix(&self) -> nalgebra::DMatrix<f64> {
        nalgebra::DMatrix::from_fn(self.d, self.d, |i, j| self.get(i, j))
    }

    pub fn from_dmatrix(m: &nalgebra::DMatrix<f64>) -> SymMat {
        let d = m.nrows();
        let mut s = SymMat::zeros(d);
        for i in 0..d {
            for j in 0..d {
                s.a[i * d + j] = 0.5 * (m[(i, j)] + m[(j, i)]);
            }
        }
        s
    }

    /// Relative Frobenius distance `||self - o|| / ||o||`.
    pub fn rel_frobenius(&self, o: &SymMat) -> f64 {
        let n = self.d * self.d;
        let num: f64 = (0..n).map(|k| (self.a[k] - o.a[k]).powi(2)).sum::<f64>().sqrt();
        let den: f64 = (0..n).map(|k| o.a[k].powi(2)).sum::<f64>().sqrt();
        if den == 0.0 {
            num
        } else {
            num / den
        }
    }
}

/// Sample covariance of a set of feature vectors, two-pass, f64 (the direct reference).
pub fn covariance_direct(samples: &[&[f64]]) -> SymMat {
    let n = samples.len();
    let d = samples[0].len();
    let mut mean = vec![0.0; d];
    for s in samples {
        for k in 0..d {
            mean[k] += s[k];
        }
    }
    for m in mean.iter_mut() {
        *m /= n as f64;
    }
    let mut c = SymMat::zeros(d);
    for i in 0..d {
        for j in i..d {
            let v: f64 = samples.iter().map(|s| (s[i] - mean[i]) * (s[j] - mean[j])).sum();
            c.set(i, j, v / (n as f64 - 1.0));
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logdet_matches_nalgebra_and_flat_is_finite() {
        let m = SymMat::from_rows(&[vec![4.0, 1.0, 0.5], vec![1.0, 3.0, 0.2], vec![0.5, 0.2, 2.0]]);
        let ld = m.logdet().unwrap();
        let det = m.to_dmatrix().determinant();
        assert!((ld - det.ln()).abs() < 1e-12);
        let mut z = SymMat::zeros(4);
        assert!(z.logdet().is_none());
        z.regularise();
        assert!(z.logdet().unwrap().is_finite());
        let neg = SymMat::from_rows(&[vec![1.0, 2.0], vec![2.0, 1.0]]);
        assert!(neg.logdet_robust().is_finite());
    }
}
