//! Integral tensors (Tuzel, Porikli, Meer 2006): first-order prefix sums `P` of every
//! feature and second-order prefix sums `Q` of every pairwise product, over one region.
//! Any axis-aligned window's covariance then costs `O(d^2)`:
//! `C = (Q_w - P_w P_w^T / n) / (n - 1)` with `P_w`, `Q_w` read from four corners.
//!
//! Storage: `(w+1) x (h+1)` corners, each a block of `d + d(d+1)/2` f64 values (P, then
//! Q's upper triangle row by row), so the four corner reads of a window are four short
//! contiguous runs. Sums are f64 of region-local values: exact enough that the window
//! covariance equals the two-pass direct covariance to ~1e-10 relative (tested).

use crate::covariance::SymMat;
use crate::features::{FeatureSet, FeatureStack};
use crate::geometry::IRect;

#[derive(Clone, Debug, Default)]
pub struct IntegralTensor {
    pub w: usize,
    pub h: usize,
    pub d: usize,
    pub stride: usize,
    pub set: FeatureSet,
    pub region: IRect,
    pub data: Vec<f64>,
}

/// Which entries of a (super-)descriptor's sums form a sub-descriptor's covariance:
/// precomputed offsets into a corner block for a principal sub-matrix.
#[derive(Clone, Debug)]
pub struct SubIndex {
    pub d: usize,
    /// offsets of the `d` first-order sums
    pub p: Vec<usize>,
    /// offsets of the `d(d+1)/2` second-order sums, upper triangle row by row
    pub q: Vec<usize>,
}

impl SubIndex {
    /// Offsets for the sub-descriptor `sub` inside sums built for `sup`.
    pub fn new(sub: FeatureSet, sup: FeatureSet) -> SubIndex {
        let idx = sub.indices_in(sup);
        Self::from_indices(&idx, sup.len())
    }

    pub fn from_indices(idx: &[usize], dsup: usize) -> SubIndex {
        let mut q = Vec::new();
        for a in 0..idx.len() {
            for b in a..idx.len() {
                q.push(dsup + upper_index(idx[a], idx[b], dsup));
            }
        }
        SubIndex { d: idx.len(), p: idx.to_vec(), q }
    }
}

/// Index of `(i, j)` (`i <= j`) in a row-major upper triangle of a `d x d` matrix.
#[inline]
pub fn upper_index(i: usize, j: usize, d: usize) -> usize {
    debug_assert!(i <= j);
    i * (2 * d - i + 1) / 2 + (j - i)
}

impl IntegralTensor {
    /// Builds `P` and `Q` over the whole stack's region.
    pub fn build(st: &FeatureStack) -> IntegralTensor {
        let mut it = IntegralTensor::default();
        it.rebuild(st);
        it
    }

    /// Same as [`build`](Self::build), reusing this tensor's allocation.
    pub fn rebuild(&mut self, st: &FeatureStack) {
        let d = st.d;
        let (w, h) = (st.region.w as usize, st.region.h as usize);
        let s = d + d * (d + 1) / 2;
        self.w = w;
        self.h = h;
        self.d = d;
        self.stride = s;
        self.set = st.set;
        self.region = st.region;
        self.data.clear();
        self.data.resize((w + 1) * (h + 1) * s, 0.0);
        let mut acc = vec![0.0f64; s];
        let row = (w + 1) * s;
        for y in 0..h {
            acc.iter_mut().for_each(|a| *a = 0.0);
            for x in 0..w {
                let f = st.pixel(x, y);
                for k in 0..d {
                    acc[k] += f[k];
                }
                let mut k = d;
                for i in 0..d {
                    let fi = f[i];
                    for j in i..d {
                        acc[k] += fi * f[j];
                        k += 1;
                    }
                }
                let o = (y + 1) * row + (x + 1) * s;
                let (above, here) = self.data.split_at_mut(o);
                let up = &above[o - row..o - row + s];
                for k in 0..s {
                    here[k] = up[k] + acc[k];
                }
            }
        }
    }

    #[inline]
    fn corner(&self, x: usize, y: usize) -> &[f64] {
        let o = (y * (self.w + 1) + x) * self.stride;
        &self.data[o..o + self.stride]
    }

    /// Sums over window `r` (region-local coordinates) for the entries in `offsets`.
    #[inline]
    fn sums_at(&self, r: &IRect, offsets: impl Iterator<Item = usize>, out: &mut [f64]) {
        debug_assert!(r.x >= 0 && r.y >= 0 && (r.x + r.w) as usize <= self.w && (r.y + r.h) as usize <= self.h);
        let (x0, y0) = (r.x as usize, r.y as usize);
        let (x1, y1) = (x0 + r.w as usize, y0 + r.h as usize);
        let a = self.corner(x0, y0);
        let b = self.corner(x1, y0);
        let c = self.corner(x0, y1);
        let e = self.corner(x1, y1);
        for (o, k) in out.iter_mut().zip(offsets) {
            *o = e[k] - b[k] - c[k] + a[k];
        }
    }

    /// Regularised covariance of window `r` (region-local) over all `d` features.
    #[inline]
    pub fn covariance(&self, r: &IRect, out: &mut SymMat) {
        let d = self.d;
        let s = self.stride;
        let mut sums = [0.0f64; crate::features::MAX_FEATURES * (crate::features::MAX_FEATURES + 3) / 2];
        self.sums_at(r, 0..s, &mut sums[..s]);
        let n = r.area() as f64;
        out.d = d;
        let (p, q) = sums[..s].split_at(d);
        let inv_n = 1.0 / n;
        let inv_n1 = 1.0 / (n - 1.0);
        let mut k = 0;
        for i in 0..d {
            for j in i..d {
                let v = (q[k] - p[i] * p[j] * inv_n) * inv_n1;
                out.a[i * d + j] = v;
                out.a[j * d + i] = v;
                k += 1;
            }
        }
        out.regularise();
    }

    /// Regularised covariance of window `r` for a sub-descriptor (principal sub-matrix),
    /// reading only the sums it needs.
    #[inline]
    pub fn covariance_sub(&self, r: &IRect, sub: &SubIndex, out: &mut SymMat) {
        let d = sub.d;
        let mut p = [0.0f64; crate::features::MAX_FEATURES];
        let mut q = [0.0f64; crate::features::MAX_FEATURES * (crate::features::MAX_FEATURES + 1) / 2];
        self.sums_at(r, sub.p.iter().copied(), &mut p[..d]);
        self.sums_at(r, sub.q.iter().copied(), &mut q[..sub.q.len()]);
        let n = r.area() as f64;
        out.d = d;
        let inv_n = 1.0 / n;
        let inv_n1 = 1.0 / (n - 1.0);
        let mut k = 0;
        for i in 0..d {
            for j in i..d {
                let v = (q[k] - p[i] * p[j] * inv_n) * inv_n1;
                out.a[i * d + j] = v;
                out.a[j * d + i] = v;
                k += 1;
            }
        }
        out.regularise();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::covariance::covariance_direct;
    use crate::features::{compute_features, Frame};

    fn noise_frame(w: u32, h: u32, seed: u64) -> Frame {
        let mut s = seed;
        let mut rgb = Vec::new();
        for _ in 0..w * h * 3 {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            rgb.push((s >> 56) as u8);
        }
        Frame::new(w, h, rgb)
    }

    #[test]
    fn upper_index_is_dense() {
        let d = 5;
        let mut k = 0;
        for i in 0..d {
            for j in i..d {
                assert_eq!(upper_index(i, j, d), k);
                k += 1;
            }
        }
    }

    #[test]
    fn window_covariance_matches_direct() {
        let f = noise_frame(40, 30, 7);
        let region = IRect::new(3, 2, 30, 25);
        let st = compute_features(&f, region, FeatureSet::all());
        let it = IntegralTensor::build(&st);
        for r in [IRect::new(0, 0, 30, 25), IRect::new(5, 4, 8, 8), IRect::new(10, 3, 3, 9)] {
            let mut c = SymMat::zeros(11);
            it.covariance(&r, &mut c);
            let samples: Vec<&[f64]> = (r.y..r.y + r.h)
                .flat_map(|y| (r.x..r.x + r.w).map(move |x| (x as usize, y as usize)))
                .map(|(x, y)| st.pixel(x, y))
                .collect();
            let mut direct = covariance_direct(&samples);
            direct.regularise();
            assert!(c.rel_frobenius(&direct) < 1e-10, "window {r:?}: {}", c.rel_frobenius(&direct));
            // sub-descriptor = principal sub-matrix
            let sub = FeatureSet::parse("G,Y,Ixx,Dir").unwrap();
            let si = SubIndex::new(sub, FeatureSet::all());
            let mut cs = SymMat::zeros(4);
            it.covariance_sub(&r, &si, &mut cs);
            let mut full = SymMat::zeros(11);
            it.covariance(&r, &mut full);
            let pr = full.principal(&sub.indices_in(FeatureSet::all()));
            assert!(cs.rel_frobenius(&pr) < 1e-14);
        }
    }
}
