//! Calibration procedures that drive a camera: settling after a move, and focal-length
//! self-calibration (pan by known angles, measure the image shift of a patch by normalised
//! cross-correlation). The geometry they estimate is in [`super::geometry`].

use super::geometry::{pan_tilt_to_pixel, pixel_to_pan_tilt, Intrinsics, ZoomTable};
use super::ptz::{Camera, PtzPosition};
use crate::error::{Error, Result};
use crate::image::Frame;
use serde::{Deserialize, Serialize};

/// One focal-length estimate from panning.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FocalEstimate {
    pub zoom: f64,
    pub fx: f64,
    /// pan angles actually moved (from position queries), degrees
    pub pans: Vec<f64>,
    /// measured horizontal patch shifts, px
    pub shifts: Vec<f64>,
    /// worst normalised cross-correlation of the patch matches
    pub min_ncc: f64,
}

/// Grabs frames until the reported position stops changing (at most `max_polls`).
/// Returns the settled frame and position.
pub fn settle(cam: &mut dyn Camera, max_polls: usize) -> Result<(Frame, PtzPosition)> {
    let mut last = cam.position()?;
    let mut still = 0;
    for _ in 0..max_polls.max(2) {
        let s = cam.snapshot()?;
        let p = cam.position()?;
        if (p.pan - last.pan).abs() < 1e-3 && (p.tilt - last.tilt).abs() < 1e-3 && (p.zoom - last.zoom).abs() < 0.5 {
            still += 1;
            // unchanged over two frames (a command may take a frame to start moving)
            if still >= 2 {
                return Ok((s.frame, p));
            }
        } else {
            still = 0;
        }
        last = p;
    }
    Err(Error::Camera(format!("camera did not come to rest after {max_polls} frames")))
}

/// Estimates fx at each zoom by panning by about a quarter of the (prior) field of view
/// right and back and measuring the shift of a central patch. `prior` sizes the pans
/// only; the estimate comes from the measured shifts and the reported pan angles.
pub fn self_calibrate_focal(cam: &mut dyn Camera, zooms: &[f64], prior: &ZoomTable) -> Result<Vec<FocalEstimate>> {
    let start = cam.position()?;
    let mut out = Vec::new();
    for &z in zooms {
        cam.absolute(Some(start.pan), Some(start.tilt), Some(z))?;
        let (f0, p0) = settle(cam, 200)?;
        let k = prior.at(p0.zoom);
        let w = f0.width as f64;
        let angle = (0.25 * w / k.fx).atan().to_degrees();
        let ps = (f0.width.min(f0.height) / 5).max(8) as i32;
        let patch = (f0.width as i32 / 2 - ps / 2, f0.height as i32 / 2 - ps / 2, ps);
        let mut pans = Vec::new();
        let mut shifts = Vec::new();
        let mut fxs = Vec::new();
        let mut min_ncc: f64 = 1.0;
        let mut prev = (f0, p0);
        for dir in [1.0, -1.0] {
            cam.relative(dir * angle, 0.0, 0.0)?;
            let (f1, p1) = settle(cam, 200)?;
            let (dx, _dy, ncc) = match_patch(&prev.0, &f1, patch, 8)?;
            min_ncc = min_ncc.min(ncc);
            // where the previous centre direction should appear, per unit focal length
            let unit = Intrinsics { fx: 1.0, fy: 1.0, cx: 0.0, cy: 0.0 };
            let (pan_c, tilt_c) = pixel_to_pan_tilt(
                &k,
                prev.1.pan,
                prev.1.tilt,
                patch.0 as f64 + (ps as f64 - 1.0) / 2.0,
                patch.1 as f64 + (ps as f64 - 1.0) / 2.0,
            );
            let u0 = pan_tilt_to_pixel(&unit, prev.1.pan, prev.1.tilt, pan_c, tilt_c).map(|p| p.0).unwrap_or(0.0);
            let u1 = pan_tilt_to_pixel(&unit, p1.pan, p1.tilt, pan_c, tilt_c).map(|p| p.0).unwrap_or(0.0);
            if (u1 - u0).abs() < 1e-6 {
                return Err(Error::Camera(format!(
                    "zoom {z}: the camera did not pan (position {} -> {})",
                    prev.1.pan, p1.pan
                )));
            }
            fxs.push(dx / (u1 - u0));
            pans.push(p1.pan - prev.1.pan);
            shifts.push(dx);
            prev = (f1, p1);
        }
        if min_ncc < 0.6 {
            return Err(Error::Camera(format!(
                "zoom {z}: the patch was not found again after panning (NCC {min_ncc:.2}); too little texture?"
            )));
        }
        out.push(FocalEstimate {
            zoom: p0.zoom,
            fx: fxs.iter().sum::<f64>() / fxs.len() as f64,
            pans,
            shifts,
            min_ncc,
        });
    }
    Ok(out)
}

/// Finds the patch `(x, y, size)` of `a` in `b` within +-`vert` rows, anywhere along
/// the row; returns the sub-pixel shift (dx, dy) and the normalised cross-correlation.
pub fn match_patch(a: &Frame, b: &Frame, patch: (i32, i32, i32), vert: i32) -> Result<(f64, f64, f64)> {
    let (px, py, s) = patch;
    if px < 0
        || py < 0
        || px + s > a.width as i32
        || py + s > a.height as i32
        || a.width != b.width
        || a.height != b.height
    {
        return Err(Error::input("patch outside the frame or frames of different size"));
    }
    let g = |f: &Frame, x: i32, y: i32| f.intensity(x, y);
    let tpl: Vec<f64> = (0..s).flat_map(|j| (0..s).map(move |i| (i, j))).map(|(i, j)| g(a, px + i, py + j)).collect();
    let tm = tpl.iter().sum::<f64>() / tpl.len() as f64;
    let tn: Vec<f64> = tpl.iter().map(|v| v - tm).collect();
    let tss = tn.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-9);
    let bi: Vec<f64> =
        (0..b.height as i32).flat_map(|y| (0..b.width as i32).map(move |x| (x, y))).map(|(x, y)| g(b, x, y)).collect();
    let bw = b.width as i32;
    let ncc_at = |x: i32, y: i32| -> f64 {
        let mut sum = 0.0;
        let mut sq = 0.0;
        let mut dot = 0.0;
        for j in 0..s {
            let row = ((y + j) * bw + x) as usize;
            for i in 0..s {
                let v = bi[row + i as usize];
                sum += v;
                sq += v * v;
                dot += v * tn[(j * s + i) as usize];
            }
        }
        let n = (s * s) as f64;
        let var = (sq - sum * sum / n).max(0.0).sqrt().max(1e-9);
        dot / (var * tss)
    };
    let mut best = (f64::NEG_INFINITY, 0, 0);
    for y in (py - vert).max(0)..=(py + vert).min(b.height as i32 - s) {
        for x in 0..=(b.width as i32 - s) {
            let c = ncc_at(x, y);
            if c > best.0 {
                best = (c, x, y);
            }
        }
    }
    let (c, bx, by) = best;
    let sub = |m: f64, z: f64, p: f64| {
        let den = m - 2.0 * z + p;
        if den.abs() > 1e-12 {
            (0.5 * (m - p) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    };
    let sx = if bx > 0 && bx < b.width as i32 - s { sub(ncc_at(bx - 1, by), c, ncc_at(bx + 1, by)) } else { 0.0 };
    let sy = if by > 0 && by < b.height as i32 - s { sub(ncc_at(bx, by - 1), c, ncc_at(bx, by + 1)) } else { 0.0 };
    Ok((bx as f64 + sx - px as f64, by as f64 + sy - py as f64, c))
}
