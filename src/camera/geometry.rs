//! PTZ camera geometry (no camera I/O): pinhole intrinsics as a function of zoom (a table of
//! fx, fy, cx, cy per zoom step, interpolated), pixel <-> pan/tilt angles, normalised DLT
//! from >= 6 world-to-image correspondences decomposed into K, R, C, world point ->
//! pan/tilt from the camera pose (strict master/slave), and the look-up-table alternative
//! (recorded world points <-> pan/tilt, interpolated locally). The procedures that drive a
//! camera to measure these live in [`super::calibrate`].
//!
//! Conventions: camera axes x right, y down, z forward; the PTZ base frame is the camera
//! frame at pan = tilt = 0; a camera at (pan, tilt) maps camera rays to base rays by
//! `rot(pan, tilt) = Ry(pan) * Rx(tilt)`; pan positive to the right, tilt positive up;
//! angles in degrees at the API, pixels 0-based.

use crate::error::{Error, Result};
use nalgebra::{DMatrix, DVector, Matrix3, Matrix3x4, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Pinhole intrinsics, pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// Square pixels, principal point at the image centre, horizontal FOV `hfov` degrees.
    pub fn from_hfov(hfov: f64, width: u32, height: u32) -> Intrinsics {
        let f = (width as f64 / 2.0) / (hfov.to_radians() / 2.0).tan();
        Intrinsics { fx: f, fy: f, cx: (width as f64 - 1.0) / 2.0, cy: (height as f64 - 1.0) / 2.0 }
    }
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }
    pub fn hfov(&self, width: u32) -> f64 {
        2.0 * (width as f64 / 2.0 / self.fx).atan().to_degrees()
    }
    /// Camera ray of pixel (x, y) (z = 1).
    pub fn ray(&self, x: f64, y: f64) -> Vector3<f64> {
        Vector3::new((x - self.cx) / self.fx, (y - self.cy) / self.fy, 1.0)
    }
    /// Pixel of a camera ray; `None` behind the camera.
    pub fn project(&self, d: &Vector3<f64>) -> Option<(f64, f64)> {
        (d.z > 1e-9).then(|| (self.cx + self.fx * d.x / d.z, self.cy + self.fy * d.y / d.z))
    }
}

/// Intrinsics per zoom step (VAPIX zoom units), linearly interpolated, clamped at the ends.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ZoomTable {
    /// (zoom, intrinsics), ascending zoom
    pub rows: Vec<(f64, Intrinsics)>,
}

impl ZoomTable {
    pub fn new(mut rows: Vec<(f64, Intrinsics)>) -> Result<ZoomTable> {
        if rows.is_empty() {
            return Err(Error::input("zoom table has no rows"));
        }
        for (z, k) in &rows {
            if !z.is_finite() || !(k.fx > 0.0 && k.fy > 0.0 && k.cx.is_finite() && k.cy.is_finite()) {
                return Err(Error::input(format!(
                    "zoom table row at zoom {z}: focal lengths must be positive and finite ({k:?})"
                )));
            }
        }
        rows.sort_by(|a, b| a.0.total_cmp(&b.0));
        if rows.windows(2).any(|w| w[0].0 == w[1].0) {
            return Err(Error::input("zoom table has two rows for the same zoom"));
        }
        Ok(ZoomTable { rows })
    }

    /// The zoom law `magnification = 1 + (max_mag - 1) (zoom - 1) / 9998` sampled at
    /// `steps` zoom values, from the horizontal FOV at zoom 1.
    pub fn from_zoom_law(hfov1: f64, width: u32, height: u32, max_mag: f64, steps: usize) -> ZoomTable {
        let k1 = Intrinsics::from_hfov(hfov1, width, height);
        let n = steps.max(2);
        let rows = (0..n)
            .map(|i| {
                let z = 1.0 + 9998.0 * i as f64 / (n - 1) as f64;
                let m = magnification(z, max_mag);
                (z, Intrinsics { fx: k1.fx * m, fy: k1.fy * m, ..k1 })
            })
            .collect();
        ZoomTable { rows }
    }

    pub fn at(&self, zoom: f64) -> Intrinsics {
        let r = &self.rows;
        if zoom <= r[0].0 {
            return r[0].1;
        }
        if zoom >= r[r.len() - 1].0 {
            return r[r.len() - 1].1;
        }
        let i = r.partition_point(|(z, _)| *z <= zoom);
        let (z0, a) = r[i - 1];
        let (z1, b) = r[i];
        let t = (zoom - z0) / (z1 - z0);
        let l = |p: f64, q: f64| p + t * (q - p);
        Intrinsics { fx: l(a.fx, b.fx), fy: l(a.fy, b.fy), cx: l(a.cx, b.cx), cy: l(a.cy, b.cy) }
    }

    /// The zoom whose fx is `fx` (inverse of `at`, assuming fx grows with zoom).
    pub fn zoom_for_fx(&self, fx: f64) -> f64 {
        let r = &self.rows;
        if fx <= r[0].1.fx {
            return r[0].0;
        }
        for w in r.windows(2) {
            if fx <= w[1].1.fx {
                let t = (fx - w[0].1.fx) / (w[1].1.fx - w[0].1.fx).max(1e-12);
                return w[0].0 + t * (w[1].0 - w[0].0);
            }
        }
        r[r.len() - 1].0
    }

    pub fn load(p: &Path) -> Result<ZoomTable> {
        let s = std::fs::read_to_string(p).map_err(|e| Error::io(p, e))?;
        let t: ZoomTable =
            serde_json::from_str(&s).map_err(|e| Error::file(p, Some(e.line()), format!("not a zoom table: {e}")))?;
        ZoomTable::new(t.rows).map_err(|e| Error::file(p, None, e.to_string()))
    }
}

/// The simulator's (and default) zoom law.
pub fn magnification(zoom: f64, max_mag: f64) -> f64 {
    1.0 + (max_mag - 1.0) * ((zoom - 1.0) / 9998.0).clamp(0.0, 1.0)
}

/// Base-from-camera rotation at (pan, tilt) degrees.
pub fn rot(pan: f64, tilt: f64) -> Matrix3<f64> {
    let (sp, cp) = pan.to_radians().sin_cos();
    let (st, ct) = tilt.to_radians().sin_cos();
    let ry = Matrix3::new(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp);
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, ct, -st, 0.0, st, ct);
    ry * rx
}

/// Pan/tilt (degrees) that put base-frame direction `d` on the optical axis.
pub fn dir_to_pan_tilt(d: &Vector3<f64>) -> (f64, f64) {
    (d.x.atan2(d.z).to_degrees(), (-d.y).atan2(d.x.hypot(d.z)).to_degrees())
}

/// Absolute pan/tilt that would centre pixel (x, y) of a camera at (pan, tilt).
pub fn pixel_to_pan_tilt(k: &Intrinsics, pan: f64, tilt: f64, x: f64, y: f64) -> (f64, f64) {
    let d = rot(pan, tilt) * k.ray(x, y);
    let (p, t) = dir_to_pan_tilt(&d);
    (pan + wrap180(p - pan), t)
}

/// Relative pan/tilt that would centre pixel (x, y) of a camera at (pan, tilt).
pub fn pixel_to_relative(k: &Intrinsics, pan: f64, tilt: f64, x: f64, y: f64) -> (f64, f64) {
    let (p, t) = pixel_to_pan_tilt(k, pan, tilt, x, y);
    (wrap180(p - pan), t - tilt)
}

/// Pixel where the direction (pan_d, tilt_d) appears for a camera at (pan, tilt).
pub fn pan_tilt_to_pixel(k: &Intrinsics, pan: f64, tilt: f64, pan_d: f64, tilt_d: f64) -> Option<(f64, f64)> {
    let d = rot(pan_d, tilt_d) * Vector3::z();
    k.project(&(rot(pan, tilt).transpose() * d))
}

pub fn wrap180(a: f64) -> f64 {
    let mut a = (a + 180.0).rem_euclid(360.0) - 180.0;
    if a == -180.0 {
        a = 180.0;
    }
    a
}

// ---------------------------------------------------------------- DLT

/// Normalised DLT (Hartley): the 3x4 projection matrix from >= 6 correspondences.
pub fn dlt(world: &[Vector3<f64>], image: &[Vector2<f64>]) -> Result<Matrix3x4<f64>> {
    let n = world.len();
    if n != image.len() {
        return Err(Error::input(format!("DLT: {} world points but {} image points", n, image.len())));
    }
    if n < 6 {
        return Err(Error::input(format!("DLT needs at least 6 correspondences, got {n}")));
    }
    if world.iter().any(|p| !p.iter().all(|v| v.is_finite())) || image.iter().any(|p| !p.iter().all(|v| v.is_finite()))
    {
        return Err(Error::input("DLT: non-finite coordinate"));
    }
    // normalisation (Hartley): centroid at the origin, mean distance sqrt(3) / sqrt(2);
    // every degeneracy test below works on these normalised points, so it does not
    // depend on the units or the offset of the input
    let cw = world.iter().sum::<Vector3<f64>>() / n as f64;
    let dw = world.iter().map(|p| (p - cw).norm()).sum::<f64>() / n as f64;
    let ci = image.iter().sum::<Vector2<f64>>() / n as f64;
    let di = image.iter().map(|p| (p - ci).norm()).sum::<f64>() / n as f64;
    if !(dw > 0.0) || !(di > 0.0) {
        return Err(Error::input("DLT: all world points (or all image points) are the same point"));
    }
    let sw = 3f64.sqrt() / dw;
    let si = 2f64.sqrt() / di;
    // spread of the normalised world points along their principal axes: a plane (or a
    // line) has a vanishing smallest one, and a plane does not fix a 3x4 projection
    let scatter = world.iter().fold(Matrix3::zeros(), |m, p| {
        let q = (p - cw) * sw;
        m + q * q.transpose()
    }) / n as f64;
    let sv = scatter.symmetric_eigenvalues();
    let (lo, hi) = (sv.min().max(0.0).sqrt(), sv.max().sqrt());
    if lo < DEGENERATE * hi {
        return Err(Error::input(format!(
            "DLT: the world points are coplanar or collinear (spread ratio {:.1e}); a pose needs points off a single plane (add points at other heights)",
            lo / hi
        )));
    }
    let iscatter = image.iter().fold(nalgebra::Matrix2::zeros(), |m, p| {
        let q = (p - ci) * si;
        m + q * q.transpose()
    }) / n as f64;
    let isv = iscatter.symmetric_eigenvalues();
    if isv.min().max(0.0).sqrt() < DEGENERATE * isv.max().sqrt() {
        return Err(Error::input("DLT: the image points lie on a line"));
    }
    let mut a = DMatrix::<f64>::zeros(2 * n, 12);
    for k in 0..n {
        let x = (world[k] - cw) * sw;
        let u = (image[k] - ci) * si;
        let xh = [x.x, x.y, x.z, 1.0];
        for j in 0..4 {
            a[(2 * k, 4 + j)] = -xh[j];
            a[(2 * k, 8 + j)] = u.y * xh[j];
            a[(2 * k + 1, j)] = xh[j];
            a[(2 * k + 1, 8 + j)] = -u.x * xh[j];
        }
    }
    let svd = a.svd(false, true);
    let vt = svd.v_t.ok_or_else(|| Error::Numeric("DLT: SVD failed".into()))?;
    let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
    order.sort_by(|&i, &j| svd.singular_values[i].total_cmp(&svd.singular_values[j]));
    let imin = order[0];
    // a unique solution needs a one-dimensional null space: the second smallest
    // singular value of the (normalised, well-scaled) system must not vanish too
    let (s2, smax) = (svd.singular_values[order[1]], svd.singular_values[order[order.len() - 1]]);
    if s2 < DEGENERATE * smax {
        return Err(Error::input(format!(
            "DLT: degenerate configuration (the solution is not unique: singular value ratio {:.1e}); points on a twisted cubic or too few distinct points?",
            s2 / smax
        )));
    }
    let h = vt.row(imin);
    let pn = Matrix3x4::from_fn(|r, c| h[r * 4 + c]);
    let tw = nalgebra::Matrix4::new(
        sw,
        0.0,
        0.0,
        -sw * cw.x,
        0.0,
        sw,
        0.0,
        -sw * cw.y,
        0.0,
        0.0,
        sw,
        -sw * cw.z,
        0.0,
        0.0,
        0.0,
        1.0,
    );
    let ti_inv = Matrix3::new(1.0 / si, 0.0, ci.x, 0.0, 1.0 / si, ci.y, 0.0, 0.0, 1.0);
    // the left 3x3 block of the normalised matrix must be well conditioned (a finite
    // camera centre); scale-free, as the normalised system is
    let mn = pn.fixed_view::<3, 3>(0, 0).into_owned();
    let msv = mn.singular_values();
    if msv.min() < DEGENERATE * msv.max() {
        return Err(Error::input(format!(
            "DLT: degenerate configuration (the 3x3 block is singular, condition {:.1e})",
            msv.max() / msv.min().max(f64::MIN_POSITIVE)
        )));
    }
    Ok(ti_inv * pn * tw)
}

/// Relative size below which a singular value counts as zero in the DLT's tests (on
/// normalised, unit-scale quantities).
const DEGENERATE: f64 = 1e-6;

/// Reprojection errors of `p` on correspondences: (RMS, max), pixels.
pub fn reprojection_error(p: &Matrix3x4<f64>, world: &[Vector3<f64>], image: &[Vector2<f64>]) -> (f64, f64) {
    let mut sum = 0.0;
    let mut max: f64 = 0.0;
    for (x, u) in world.iter().zip(image) {
        let q = p * x.push(1.0);
        let e = (Vector2::new(q.x / q.z, q.y / q.z) - u).norm();
        sum += e * e;
        max = max.max(e);
    }
    ((sum / world.len().max(1) as f64).sqrt(), max)
}

/// `P = K [R | -R C]`: K upper triangular with positive diagonal, K[2][2] = 1, R a
/// rotation (world to camera), C the camera centre. A `P` whose left 3x3 block is
/// singular (relative to its size) has no finite centre: an error.
pub fn decompose(p: &Matrix3x4<f64>) -> Result<(Matrix3<f64>, Matrix3<f64>, Vector3<f64>)> {
    if !p.iter().all(|v| v.is_finite()) {
        return Err(Error::Numeric("decompose: non-finite projection matrix".into()));
    }
    let sv = p.fixed_view::<3, 3>(0, 0).into_owned().singular_values();
    if !(sv.min() > DEGENERATE * 1e-6 * sv.max()) {
        return Err(Error::Numeric(format!(
            "decompose: the projection's 3x3 block is singular (singular values {:.3e}..{:.3e}): no finite camera centre",
            sv.min(),
            sv.max()
        )));
    }
    let mut p = *p;
    if p.fixed_view::<3, 3>(0, 0).determinant() < 0.0 {
        p = -p;
    }
    let m = p.fixed_view::<3, 3>(0, 0).into_owned();
    let j = Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0);
    let qr = (j * m).transpose().qr();
    let (q, r) = (qr.q(), qr.r());
    let mut k = j * r.transpose() * j;
    let mut rot = j * q.transpose();
    let d = Matrix3::from_diagonal(&Vector3::new(k[(0, 0)].signum(), k[(1, 1)].signum(), k[(2, 2)].signum()));
    k *= d;
    rot = d * rot;
    if rot.determinant() < 0.0 {
        rot = -rot;
        k = -k;
    }
    let inv = m.try_inverse().ok_or_else(|| Error::Numeric("decompose: singular 3x3 block".into()))?;
    let c = -inv * p.column(3);
    let k22 = k[(2, 2)];
    k /= k22;
    Ok((k, rot, c))
}

/// The pose of a PTZ camera in world coordinates: base frame rotation and centre.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PtzPose {
    /// base-from-world rotation (row-major)
    pub r0: [[f64; 3]; 3],
    pub c: [f64; 3],
}

impl PtzPose {
    /// From a DLT calibration `P` taken with the camera at (pan, tilt).
    pub fn from_projection(p: &Matrix3x4<f64>, pan: f64, tilt: f64) -> Result<PtzPose> {
        let (_k, r, c) = decompose(p)?;
        let r0 = rot(pan, tilt) * r;
        Ok(PtzPose {
            r0: [
                [r0[(0, 0)], r0[(0, 1)], r0[(0, 2)]],
                [r0[(1, 0)], r0[(1, 1)], r0[(1, 2)]],
                [r0[(2, 0)], r0[(2, 1)], r0[(2, 2)]],
            ],
            c: [c.x, c.y, c.z],
        })
    }
    pub fn r0(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|r, c| self.r0[r][c])
    }
    /// Pan/tilt that centre world point `x`.
    pub fn world_to_pan_tilt(&self, x: &Vector3<f64>) -> (f64, f64) {
        let d = self.r0() * (x - Vector3::from(self.c));
        dir_to_pan_tilt(&d)
    }
    pub fn load(p: &Path) -> Result<PtzPose> {
        let s = std::fs::read_to_string(p).map_err(|e| Error::io(p, e))?;
        serde_json::from_str(&s).map_err(|e| Error::file(p, Some(e.line()), format!("not a PTZ pose {{r0, c}}: {e}")))
    }
}

/// Recorded world points with the pan/tilt that centred them; queries are answered by
/// a local affine fit of the nearest records (inverse-distance weights as fallback).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct PanTiltLut {
    pub records: Vec<([f64; 3], f64, f64)>,
}

impl PanTiltLut {
    pub fn add(&mut self, x: Vector3<f64>, pan: f64, tilt: f64) {
        self.records.push(([x.x, x.y, x.z], pan, tilt));
    }
    pub fn lookup(&self, x: &Vector3<f64>) -> Result<(f64, f64)> {
        let n = self.records.len();
        if n < 3 {
            return Err(Error::input(format!("pan/tilt look-up table needs at least 3 records, has {n}")));
        }
        let mut idx: Vec<(f64, usize)> =
            self.records.iter().enumerate().map(|(i, r)| ((Vector3::from(r.0) - x).norm(), i)).collect();
        idx.sort_by(|a, b| a.0.total_cmp(&b.0));
        if idx[0].0 < 1e-12 {
            let r = &self.records[idx[0].1];
            return Ok((r.1, r.2));
        }
        let k = n.min(8);
        let near = &idx[..k];
        // weighted local affine least squares, minimum-norm solution (planar layouts ok)
        let mut a = DMatrix::<f64>::zeros(k, 4);
        let mut bp = DVector::<f64>::zeros(k);
        let mut bt = DVector::<f64>::zeros(k);
        for (row, &(d, i)) in near.iter().enumerate() {
            let w = 1.0 / d.max(1e-9);
            let p = Vector3::from(self.records[i].0) - x;
            a[(row, 0)] = w;
            a[(row, 1)] = w * p.x;
            a[(row, 2)] = w * p.y;
            a[(row, 3)] = w * p.z;
            let pan0 = self.records[near[0].1].1;
            bp[row] = w * (pan0 + wrap180(self.records[i].1 - pan0));
            bt[row] = w * self.records[i].2;
        }
        let svd = a.svd(true, true);
        let sp = svd.solve(&bp, 1e-9).map_err(|e| Error::Numeric(format!("LUT fit: {e}")))?;
        let st = svd.solve(&bt, 1e-9).map_err(|e| Error::Numeric(format!("LUT fit: {e}")))?;
        Ok((sp[0], st[0]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_pan_tilt_round_trip() {
        let k = Intrinsics::from_hfov(50.0, 640, 480);
        for &(pan, tilt) in &[(0.0, 0.0), (30.0, -20.0), (-100.0, 10.0)] {
            let (p, t) = pixel_to_pan_tilt(&k, pan, tilt, 500.0, 100.0);
            let (x, y) = pan_tilt_to_pixel(&k, pan, tilt, p, t).unwrap();
            assert!((x - 500.0).abs() < 1e-6 && (y - 100.0).abs() < 1e-6, "{x} {y}");
        }
        // at tilt 0 the relative pan of a pixel on the centre row is atan((x - cx)/fx)
        let (rp, rt) = pixel_to_relative(&k, 0.0, 0.0, k.cx + 100.0, k.cy);
        assert!((rp - (100.0 / k.fx).atan().to_degrees()).abs() < 1e-9 && rt.abs() < 1e-9);
        // a pixel above the centre needs a positive (upward) tilt
        assert!(pixel_to_relative(&k, 0.0, 0.0, k.cx, k.cy - 50.0).1 > 0.0);
    }

    #[test]
    fn zoom_table_interpolates() {
        let t = ZoomTable::from_zoom_law(60.0, 352, 288, 10.0, 5);
        let k1 = t.at(1.0);
        let k = t.at(5000.5);
        assert!((k.fx / k1.fx - magnification(5000.5, 10.0)).abs() < 1e-9);
        assert!((t.zoom_for_fx(k.fx) - 5000.5).abs() < 1e-6);
        assert_eq!(t.at(-5.0), k1);
        assert!(ZoomTable::new(vec![]).is_err());
    }
}
