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
        #[allow(clippy::needless_range_loop)]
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

    /// Gaussian embedding of `N(delta, self)` into SPD(d+1): `[[C + delta delta^T, delta],
    /// [delta^T, 1]]` (Lovric, Min-Oo, Ruh 2000). Its Schur complement is `C`, so it is SPD
    /// when `C` is; an affine map of the features acts on it by congruence, so JBLD and the
    /// affine-invariant metric stay invariant to feature offsets and scales. Needs `d < 16`.
    pub fn gaussian_embedding(&self, delta: &[f64]) -> SymMat {
        let d = self.d;
        assert!(
            d < MAX_FEATURES && delta.len() == d,
            "Gaussian embedding of a {d}x{d} matrix with {} means",
            delta.len()
        );
        let e = d + 1;
        let mut g = SymMat::zeros(e);
        for i in 0..d {
            for j in 0..d {
                g.a[i * e + j] = self.a[i * d + j] + delta[i] * delta[j];
            }
            g.a[i * e + d] = delta[i];
            g.a[d * e + i] = delta[i];
        }
        g.a[d * e + d] = 1.0;
        g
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
        let mut piv = [0.0f64; MAX_FEATURES];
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
            piv[j] = s;
            let inv = 1.0 / ljj;
            for i in j + 1..d {
                let mut t = l[i * d + j];
                for k in 0..j {
                    t -= l[i * d + k] * l[j * d + k];
                }
                l[i * d + j] = t * inv;
            }
        }
        Some(log_product(&piv[..d]))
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

/// Calls `$f::<D>($args)` for the runtime dimension `$d` (1..=24), so hot loops are
/// compiled for each fixed `D` (unrolled, no heap, no bounds checks).
#[macro_export]
macro_rules! dispatch_d {
    ($d:expr, $f:ident ( $($args:expr),* )) => {
        match $d {
            1 => $f::<1>($($args),*), 2 => $f::<2>($($args),*), 3 => $f::<3>($($args),*),
            4 => $f::<4>($($args),*), 5 => $f::<5>($($args),*), 6 => $f::<6>($($args),*),
            7 => $f::<7>($($args),*), 8 => $f::<8>($($args),*), 9 => $f::<9>($($args),*),
            10 => $f::<10>($($args),*), 11 => $f::<11>($($args),*), 12 => $f::<12>($($args),*),
            13 => $f::<13>($($args),*), 14 => $f::<14>($($args),*), 15 => $f::<15>($($args),*),
            16 => $f::<16>($($args),*), 17 => $f::<17>($($args),*), 18 => $f::<18>($($args),*),
            19 => $f::<19>($($args),*), 20 => $f::<20>($($args),*), 21 => $f::<21>($($args),*),
            22 => $f::<22>($($args),*), 23 => $f::<23>($($args),*), 24 => $f::<24>($($args),*),
            d => panic!("descriptor dimension {d} outside 1..=24"),
        }
    };
}

/// Regularised covariance (packed upper triangle) from window sums `p` (d values) and
/// `q` (upper triangle of the product sums) over `n` pixels. Same arithmetic as
/// the integral tensor's window covariance.
#[inline(always)]
pub fn packed_cov_from_sums<const D: usize>(p: &[f64], q: &[f64], n: f64, out: &mut [f64]) {
    let inv_n = 1.0 / n;
    let inv_n1 = 1.0 / (n - 1.0);
    let mut k = 0;
    for i in 0..D {
        for j in i..D {
            let mut v = (q[k] - p[i] * p[j] * inv_n) * inv_n1;
            if i == j {
                v = v * (1.0 + REL_EPS) + ABS_EPS;
            }
            out[k] = v;
            k += 1;
        }
    }
}

/// `ln` of the product of positive `v` (one logarithm; the sum of logarithms where the
/// product under- or overflows).
#[inline(always)]
pub fn log_product(v: &[f64]) -> f64 {
    let p: f64 = v.iter().product();
    if p.is_normal() {
        p.ln()
    } else {
        v.iter().map(|x| x.ln()).sum()
    }
}

/// Per-thread scratch space of the hot path (reused across windows, never re-zeroed:
/// every entry read is written first).
pub struct Scratch {
    pub sums: [f64; MAX_FEATURES + MAX_FEATURES * (MAX_FEATURES + 1) / 2],
    pub c: [f64; MAX_FEATURES * (MAX_FEATURES + 1) / 2],
    /// lower triangles of the candidate (lane 0) and of the mixture (lane 1),
    /// interleaved so that the two factorisations run in the same vector registers
    l2: [[[f64; 2]; MAX_FEATURES]; MAX_FEATURES],
    /// a second window's sums and covariance, and the four lanes of two windows'
    /// factorisations ([`jbld_from_sums2`])
    pub sums2: [f64; MAX_FEATURES + MAX_FEATURES * (MAX_FEATURES + 1) / 2],
    pub c2: [f64; MAX_FEATURES * (MAX_FEATURES + 1) / 2],
    l4: [[[f64; 4]; MAX_FEATURES]; MAX_FEATURES],
}

impl Default for Scratch {
    fn default() -> Self {
        Scratch {
            sums: [0.0; MAX_FEATURES + MAX_FEATURES * (MAX_FEATURES + 1) / 2],
            c: [0.0; MAX_FEATURES * (MAX_FEATURES + 1) / 2],
            l2: [[[0.0; 2]; MAX_FEATURES]; MAX_FEATURES],
            sums2: [0.0; MAX_FEATURES + MAX_FEATURES * (MAX_FEATURES + 1) / 2],
            c2: [0.0; MAX_FEATURES * (MAX_FEATURES + 1) / 2],
            l4: [[[0.0; 4]; MAX_FEATURES]; MAX_FEATURES],
        }
    }
}

/// JBLD divergence between the regularised covariance of window sums (`p` then `q`,
/// packed, in `sc.sums`, over `n` pixels) and a model (packed upper `m`, cached
/// log-determinant `ld_m`). Also leaves the candidate's packed covariance in `sc.c`.
#[inline(always)]
pub fn jbld_from_sums<const D: usize>(n: f64, m: &[f64], ld_m: f64, sc: &mut Scratch) -> f64 {
    let (p, q) = sc.sums.split_at(D);
    packed_cov_from_sums::<D>(p, q, n, &mut sc.c);
    fill_lanes::<D, 2, MAX_FEATURES>(&sc.c, m, 0, &mut sc.l2);
    let f = ldl_factor::<D, 2, MAX_FEATURES>(&mut sc.l2);
    jbld_finish::<D, 2>(&f, 0, &sc.c, m, ld_m)
}

/// [`jbld_from_sums`] for two windows at once (sums in `sc.sums` and `sc.sums2`, `n`
/// pixels each; their covariances left in `sc.c` and `sc.c2`): the two windows' four
/// factorisations run side by side, each lane's arithmetic that of a lone one, so each
/// distance has the same bits as from [`jbld_from_sums`] (a factorisation is a chain of
/// dependent divisions: two independent chains keep the core busy).
#[inline(always)]
pub fn jbld_from_sums2<const D: usize>(n: [f64; 2], m: &[f64], ld_m: f64, sc: &mut Scratch) -> [f64; 2] {
    let (p, q) = sc.sums.split_at(D);
    packed_cov_from_sums::<D>(p, q, n[0], &mut sc.c);
    let (p, q) = sc.sums2.split_at(D);
    packed_cov_from_sums::<D>(p, q, n[1], &mut sc.c2);
    fill_lanes::<D, 4, MAX_FEATURES>(&sc.c, m, 0, &mut sc.l4);
    fill_lanes::<D, 4, MAX_FEATURES>(&sc.c2, m, 2, &mut sc.l4);
    let f = ldl_factor::<D, 4, MAX_FEATURES>(&mut sc.l4);
    [jbld_finish::<D, 4>(&f, 0, &sc.c, m, ld_m), jbld_finish::<D, 4>(&f, 2, &sc.c2, m, ld_m)]
}

/// Lanes `l` and `l + 1` of `out`'s lower triangle: the candidate `c` and its mixture
/// with the model `m` (both packed upper).
#[inline(always)]
fn fill_lanes<const D: usize, const L: usize, const N: usize>(
    c: &[f64],
    m: &[f64],
    l: usize,
    out: &mut [[[f64; L]; N]; N],
) {
    let mut k = 0;
    #[allow(clippy::needless_range_loop)]
    for i in 0..D {
        for j in i..D {
            let v = c[k];
            out[j][i][l] = v;
            out[j][i][l + 1] = 0.5 * (v + m[k]);
            k += 1;
        }
    }
}

/// The divergence from factorisation lanes `l` (the candidate, packed upper `c`) and
/// `l + 1` (its mixture with the model `m`): one logarithm where it can
/// ([`Ldl::half_log_ratio`]), else each log-determinant, robustly for a matrix that is
/// not positive definite.
#[inline(always)]
fn jbld_finish<const D: usize, const L: usize>(f: &Ldl<D, L>, l: usize, c: &[f64], m: &[f64], ld_m: f64) -> f64 {
    if let Some(v) = f.half_log_ratio(l) {
        return (v - 0.5 * ld_m).max(0.0);
    }
    let t = D * (D + 1) / 2;
    let ldc = f.logdet(l).unwrap_or_else(|| SymMat::from_upper(D, &c[..t]).logdet_robust());
    let ldmix = f
        .logdet(l + 1)
        .unwrap_or_else(|| SymMat::from_upper(D, &c[..t]).mean_with(&SymMat::from_upper(D, &m[..t])).logdet_robust());
    (ldmix - 0.5 * (ldc + ld_m)).max(0.0)
}

/// `L` square-root-free LDL^T factorisations' pivots, their products and whether each
/// matrix was positive definite.
struct Ldl<const D: usize, const L: usize> {
    dd: [[f64; L]; D],
    p: [f64; L],
    ok: [bool; L],
}

impl<const D: usize, const L: usize> Ldl<D, L> {
    /// Log-determinant of lane `l`; `None` if it is not positive definite.
    #[inline(always)]
    fn logdet(&self, l: usize) -> Option<f64> {
        self.ok[l].then(|| log_product(&std::array::from_fn::<f64, D, _>(|j| self.dd[j][l])))
    }

    /// `ln det(lane l + 1) - ln det(lane l) / 2` from one logarithm,
    /// `ln(p1 * (p1 / p0)) / 2`, where both are positive definite and that product is
    /// a normal number; `None` otherwise (the caller takes the two log-determinants).
    #[inline(always)]
    fn half_log_ratio(&self, l: usize) -> Option<f64> {
        let (p0, p1) = (self.p[l], self.p[l + 1]);
        if !(self.ok[l] && self.ok[l + 1] && p0.is_normal() && p1.is_normal()) {
            return None;
        }
        let r = p1 * (p1 / p0);
        r.is_normal().then(|| 0.5 * r.ln())
    }
}

/// Square-root-free LDL^T factorisations of `L` SPD matrices (lower triangles of the
/// leading `D x D` blocks, one per lane of `m`, overwritten) run side by side: each
/// step is the same operation on every lane, so it compiles to vector instructions,
/// and each lane's arithmetic is exactly that of a lone factorisation.
#[inline(always)]
fn ldl_factor<const D: usize, const L: usize, const N: usize>(m: &mut [[[f64; L]; N]; N]) -> Ldl<D, L> {
    let mut dd = [[0.0f64; L]; D];
    let mut ww = [[0.0f64; L]; D];
    let mut p = [1.0f64; L];
    let mut ok = [true; L];
    for j in 0..D {
        let mut s = m[j][j];
        for k in 0..j {
            let mut w = [0.0f64; L];
            for l in 0..L {
                w[l] = m[j][k][l] * dd[k][l];
                s[l] -= m[j][k][l] * w[l];
            }
            ww[k] = w;
        }
        let mut r = [0.0f64; L];
        for l in 0..L {
            ok[l] &= s[l] > 0.0 && s[l].is_finite();
            p[l] *= s[l];
            r[l] = 1.0 / s[l];
        }
        dd[j] = s;
        #[allow(clippy::needless_range_loop)]
        for i in j + 1..D {
            let mut t = m[i][j];
            for k in 0..j {
                for l in 0..L {
                    t[l] -= m[i][k][l] * ww[k][l];
                }
            }
            for l in 0..L {
                m[i][j][l] = t[l] * r[l];
            }
        }
    }
    Ldl { dd, p, ok }
}

/// JBLD divergences of two packed-upper candidates `c[i]` from two models `m[i]`
/// (cached log-determinants `ld_m[i]`), their four LDL factorisations side by side
/// (as [`jbld_from_sums2`]).
#[inline(always)]
pub fn jbld_packed2<const D: usize>(c: [&[f64]; 2], m: [&[f64]; 2], ld_m: [f64; 2]) -> [f64; 2] {
    let mut l4 = [[[0.0f64; 4]; D]; D];
    fill_lanes::<D, 4, D>(c[0], m[0], 0, &mut l4);
    fill_lanes::<D, 4, D>(c[1], m[1], 2, &mut l4);
    let f = ldl_factor::<D, 4, D>(&mut l4);
    [jbld_finish::<D, 4>(&f, 0, c[0], m[0], ld_m[0]), jbld_finish::<D, 4>(&f, 2, c[1], m[1], ld_m[1])]
}

/// Eight factorisation lanes of matrices up to [`MAX_FEATURES`] square ([`jbld_packed4`]'s
/// scratch, reused without re-zeroing: every entry read is written first).
pub struct Lanes8(pub [[[f64; 8]; MAX_FEATURES]; MAX_FEATURES]);

impl Default for Lanes8 {
    fn default() -> Self {
        Lanes8([[[0.0; 8]; MAX_FEATURES]; MAX_FEATURES])
    }
}

/// [`jbld_packed2`] for four candidates and models: eight factorisations side by side
/// (two independent vector chains where a register holds four lanes; a factorisation
/// is a chain of dependent divisions), each lane's arithmetic that of a lone one.
#[inline(always)]
pub fn jbld_packed4<const D: usize>(c: [&[f64]; 4], m: [&[f64]; 4], ld_m: [f64; 4], l8: &mut Lanes8) -> [f64; 4] {
    for q in 0..4 {
        fill_lanes::<D, 8, MAX_FEATURES>(c[q], m[q], 2 * q, &mut l8.0);
    }
    let f = ldl_factor::<D, 8, MAX_FEATURES>(&mut l8.0);
    std::array::from_fn(|q| jbld_finish::<D, 8>(&f, 2 * q, c[q], m[q], ld_m[q]))
}

/// JBLD divergence between packed-upper `c` and model `m` (cached log-det `ld_m`):
/// the arithmetic of one lane pair of [`jbld_packed2`], so the same bits.
#[inline(always)]
pub fn jbld_packed<const D: usize>(c: &[f64], m: &[f64], ld_m: f64) -> f64 {
    let mut l2 = [[[0.0f64; 2]; D]; D];
    fill_lanes::<D, 2, D>(c, m, 0, &mut l2);
    let f = ldl_factor::<D, 2, D>(&mut l2);
    jbld_finish::<D, 2>(&f, 0, c, m, ld_m)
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
