//! `calibrate focal|pose|lut`: writes the JSON files `follow` reads (`--intrinsics`,
//! `--pose`, `--lut`). `focal` and `lut` drive a camera (VAPIX URL); `pose` is a DLT on
//! a CSV of world point / pixel correspondences.

use crate::camera::calibrate::{self_calibrate_focal, settle};
use crate::camera::geometry::{dlt, reprojection_error, Intrinsics, PanTiltLut, PtzPose, ZoomTable};
use crate::camera::ptz::Camera;
use crate::camera::vapix::{VapixCamera, VapixConfig};
use crate::error::{Error, Result};
use clap::{Args, Subcommand};
use nalgebra::{Vector2, Vector3};
use std::path::{Path, PathBuf};
use std::time::Duration;

#[derive(Subcommand)]
pub enum CalibrateCmd {
    /// Zoom table: at each zoom, pan by known angles, measure the image shift, fit fx
    /// (square pixels, principal point at the image centre). Writes --intrinsics JSON.
    Focal(FocalArgs),
    /// Camera pose by DLT from a CSV of correspondences `X,Y,Z,u,v` (world point, 0-based
    /// pixel) seen with the camera at --pan/--tilt. Writes --pose JSON.
    Pose(PoseArgs),
    /// Look-up table: for each CSV row `X,Y,Z,u,v` (world point and its pixel in the view
    /// at the camera's current position) centre the pixel, let the camera settle and
    /// record the pan/tilt it reports. Writes --lut JSON.
    Lut(LutArgs),
}

#[derive(Args)]
pub struct CamOpts {
    /// Camera base URL (credentials: userinfo or COVTRACK_CAMERA_USER/PASSWORD).
    #[arg(long)]
    pub camera: String,
    /// Per-request timeout, ms.
    #[arg(long, default_value_t = 3000)]
    pub timeout_ms: u64,
}

impl CamOpts {
    fn open(&self) -> Result<VapixCamera> {
        VapixCamera::new(
            &self.camera,
            VapixConfig {
                connect_timeout: Duration::from_millis(self.timeout_ms.min(5000)),
                read_timeout: Duration::from_millis(self.timeout_ms),
                request_timeout: Duration::from_millis(self.timeout_ms * 2),
                ..VapixConfig::default()
            },
        )
    }
}

#[derive(Args)]
pub struct FocalArgs {
    #[command(flatten)]
    pub cam: CamOpts,
    /// Zoom steps to measure (VAPIX units); default: 11 steps from 1 to 9999.
    #[arg(long)]
    pub zooms: Option<String>,
    /// Prior horizontal FOV at zoom 1, degrees (only sizes the pans).
    #[arg(long, default_value_t = 60.0)]
    pub hfov: f64,
    /// Prior magnification at zoom 9999 (only sizes the pans).
    #[arg(long, default_value_t = 10.0)]
    pub max_mag: f64,
    /// Output zoom table JSON (for follow --intrinsics).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args)]
pub struct PoseArgs {
    /// CSV of X,Y,Z,u,v (a header line and # comments allowed).
    #[arg(long)]
    pub points: PathBuf,
    /// Pan of the camera when the pixels were taken, degrees.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub pan: f64,
    /// Tilt of the camera when the pixels were taken, degrees.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub tilt: f64,
    /// Output pose JSON (for follow --pose).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args)]
pub struct LutArgs {
    #[command(flatten)]
    pub cam: CamOpts,
    /// CSV of X,Y,Z,u,v: world points and their pixels in the current view.
    #[arg(long)]
    pub points: PathBuf,
    /// Output look-up table JSON (for follow --lut).
    #[arg(long)]
    pub out: PathBuf,
}

/// Rows of `X,Y,Z,u,v` (or `X,Y,Z,u,v,...`: extra columns ignored); a first line that is
/// not numeric is a header; blank lines and `#` comments are skipped.
pub fn read_points(p: &Path) -> Result<Vec<(Vector3<f64>, Vector2<f64>)>> {
    let s = std::fs::read_to_string(p).map_err(|e| Error::io(p, e))?;
    let mut out = Vec::new();
    for (i, line) in s.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let v: Vec<&str> = l.split([',', ';', '\t']).map(str::trim).collect();
        let nums: Option<Vec<f64>> = v.iter().map(|x| x.parse::<f64>().ok().filter(|f| f.is_finite())).collect();
        match nums {
            Some(n) if n.len() >= 5 => out.push((Vector3::new(n[0], n[1], n[2]), Vector2::new(n[3], n[4]))),
            None if out.is_empty() && i == 0 => continue, // header
            _ => {
                return Err(Error::file(p, Some(i + 1), format!("expected X,Y,Z,u,v (5 numbers), got '{l}'")));
            }
        }
    }
    Ok(out)
}

fn write_json<T: serde::Serialize>(p: &Path, v: &T) -> Result<()> {
    let s = serde_json::to_string_pretty(v).map_err(|e| Error::file(p, None, format!("cannot serialise: {e}")))?;
    std::fs::write(p, s).map_err(|e| Error::io(p, e))
}

fn cmd_focal(a: &FocalArgs) -> Result<()> {
    let mut cam = a.cam.open()?;
    let zooms: Vec<f64> = match &a.zooms {
        Some(z) => z
            .split(',')
            .map(|v| {
                v.trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| Error::input(format!("--zooms: bad number '{v}'")))
            })
            .collect::<Result<_>>()?,
        None => (0..11).map(|i| 1.0 + 9998.0 * i as f64 / 10.0).collect(),
    };
    if zooms.is_empty() {
        return Err(Error::input("--zooms: no zoom steps"));
    }
    let first = cam.snapshot()?;
    let (w, h) = (first.frame.width, first.frame.height);
    let prior = ZoomTable::from_zoom_law(a.hfov, w, h, a.max_mag, 11);
    let est = self_calibrate_focal(&mut cam, &zooms, &prior)?;
    println!("{:>8} {:>10} {:>8} {:>6}", "zoom", "fx (px)", "hfov", "NCC");
    let mut rows = Vec::new();
    for e in &est {
        let k = Intrinsics { fx: e.fx, fy: e.fx, cx: (w as f64 - 1.0) / 2.0, cy: (h as f64 - 1.0) / 2.0 };
        println!("{:>8.0} {:>10.2} {:>8.3} {:>6.3}", e.zoom, e.fx, k.hfov(w), e.min_ncc);
        if rows.iter().any(|(z, _): &(f64, Intrinsics)| (z - e.zoom).abs() < 0.5) {
            return Err(Error::input(format!("two zoom steps ended at the same zoom {}", e.zoom)));
        }
        rows.push((e.zoom, k));
    }
    let table = ZoomTable::new(rows)?;
    write_json(&a.out, &table)?;
    println!("zoom table ({} rows, {w}x{h} frames) -> {}", table.rows.len(), a.out.display());
    Ok(())
}

fn cmd_pose(a: &PoseArgs) -> Result<()> {
    let pts = read_points(&a.points)?;
    let (w, im): (Vec<Vector3<f64>>, Vec<Vector2<f64>>) = pts.into_iter().unzip();
    let p = dlt(&w, &im).map_err(|e| Error::file(&a.points, None, e.to_string()))?;
    let (rms, max) = reprojection_error(&p, &w, &im);
    let (k, _r, c) = crate::camera::geometry::decompose(&p)?;
    let pose = PtzPose::from_projection(&p, a.pan, a.tilt)?;
    println!(
        "pose from {} points: reprojection error RMS {rms:.4} px, max {max:.4} px; fx {:.1}, fy {:.1}, principal point ({:.1}, {:.1}); centre ({:.3}, {:.3}, {:.3})",
        w.len(),
        k[(0, 0)],
        k[(1, 1)],
        k[(0, 2)],
        k[(1, 2)],
        c.x,
        c.y,
        c.z
    );
    write_json(&a.out, &pose)?;
    println!("pose -> {}", a.out.display());
    Ok(())
}

fn cmd_lut(a: &LutArgs) -> Result<()> {
    let pts = read_points(&a.points)?;
    if pts.len() < 3 {
        return Err(Error::file(
            &a.points,
            None,
            format!("a look-up table needs at least 3 points, got {}", pts.len()),
        ));
    }
    let mut cam = a.cam.open()?;
    let (f0, home) = settle(&mut cam, 300)?;
    let (w, h) = (f0.width, f0.height);
    let mut lut = PanTiltLut::default();
    for (i, (x, u)) in pts.iter().enumerate() {
        if !(u.x >= 0.0 && u.y >= 0.0 && u.x <= w as f64 - 1.0 && u.y <= h as f64 - 1.0) {
            return Err(Error::file(
                &a.points,
                None,
                format!("point {}: pixel ({}, {}) is outside the {w}x{h} view", i + 1, u.x, u.y),
            ));
        }
        cam.absolute(Some(home.pan), Some(home.tilt), Some(home.zoom))?;
        settle(&mut cam, 300)?;
        cam.center(u.x, u.y, w, h)?;
        let (_, p) = settle(&mut cam, 300)?;
        println!(
            "({:.3}, {:.3}, {:.3}) at pixel ({}, {}) -> pan {:.3}, tilt {:.3}",
            x.x, x.y, x.z, u.x, u.y, p.pan, p.tilt
        );
        lut.add(*x, p.pan, p.tilt);
    }
    cam.absolute(Some(home.pan), Some(home.tilt), Some(home.zoom))?;
    write_json(&a.out, &lut)?;
    println!("look-up table ({} records) -> {}", lut.records.len(), a.out.display());
    Ok(())
}

pub fn run(c: &CalibrateCmd) -> Result<()> {
    match c {
        CalibrateCmd::Focal(a) => cmd_focal(a),
        CalibrateCmd::Pose(a) => cmd_pose(a),
        CalibrateCmd::Lut(a) => cmd_lut(a),
    }
}
