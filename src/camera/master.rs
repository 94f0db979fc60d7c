//! Master input: target world points as JSON lines (`{"x":..,"y":..,"z":..}`, optional
//! `"w","h"` = box size in pixels for a hand-over, `"id"` = the master's track identity,
//! `"frame"`, `"height"` = the person's height in metres) read from stdin or one loopback
//! TCP connection. With a target id only that identity's points are used. Strict mode
//! aims the camera at every point (world point -> pan/tilt via the camera pose or a
//! look-up table; zoom from the person's distance and height when asked), and can grab
//! an image after each aim to measure whether the target is in view; hybrid mode aims at
//! the first point, hands the target over to the visual tracker and follows it.

use super::follow::{follow, FollowConfig, FollowReport, Init};
use super::geometry::{PanTiltLut, PtzPose, ZoomTable};
use super::ptz::Camera;
use crate::error::{Error, Result};
use crate::geometry::BBox;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::io::BufRead;
use std::time::{Duration, Instant};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MasterMsg {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    #[serde(default)]
    pub w: Option<f64>,
    #[serde(default)]
    pub h: Option<f64>,
    /// the master's identity of the person
    #[serde(default)]
    pub id: Option<u32>,
    /// the master's frame number
    #[serde(default)]
    pub frame: Option<u64>,
    /// the person's height, metres (for zoom)
    #[serde(default)]
    pub height: Option<f64>,
}

/// Whether a message is for the chosen target (every message when none is chosen).
pub fn wanted(m: &MasterMsg, target_id: Option<u32>) -> bool {
    target_id.is_none() || m.id == target_id
}

/// Parses one line; blank lines and `#` comments give `None`.
pub fn parse_line(line: &str, lineno: usize, source: &str) -> Result<Option<MasterMsg>> {
    let l = line.trim();
    if l.is_empty() || l.starts_with('#') {
        return Ok(None);
    }
    let m: MasterMsg = serde_json::from_str(l)
        .map_err(|e| Error::file(source, Some(lineno), format!("not a master point {{\"x\",\"y\",\"z\"}}: {e}")))?;
    if ![m.x, m.y, m.z].iter().all(|v| v.is_finite()) {
        return Err(Error::file(source, Some(lineno), "non-finite coordinate"));
    }
    Ok(Some(m))
}

/// World point -> pan/tilt.
#[derive(Clone, Debug)]
pub enum Mapper {
    Pose(PtzPose),
    Lut(PanTiltLut),
}

impl Mapper {
    pub fn map(&self, x: &Vector3<f64>) -> Result<(f64, f64)> {
        match self {
            Mapper::Pose(p) => Ok(p.world_to_pan_tilt(x)),
            Mapper::Lut(l) => l.lookup(x),
        }
    }
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct MasterSummary {
    pub messages: usize,
    pub bad_lines: usize,
    pub commands: usize,
    pub camera_errors: usize,
    pub last_error: Option<String>,
    /// (pan, tilt) sent for each message
    pub aims: Vec<(f64, f64)>,
    /// aims outside the camera's limits (the camera clamps them)
    #[serde(default)]
    pub clamped: usize,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// messages for other identities than the target's (skipped)
    #[serde(default)]
    pub other_ids: usize,
    /// observed images after the aims (with `observe`)
    #[serde(default)]
    pub observed: usize,
    /// of those, images with simulator ground truth, and with the target's centre in view
    #[serde(default)]
    pub frames_with_truth: usize,
    #[serde(default)]
    pub in_view_fraction: Option<f64>,
    /// mean true target height / frame height over the in-view images
    #[serde(default)]
    pub mean_height_fraction: Option<f64>,
}

/// Zoom for a strict master: the zoom at which a person of the message's height, at
/// its distance from the camera, fills `target` of the frame height.
#[derive(Clone, Debug)]
pub struct ZoomAim {
    pub target: f64,
    pub table: ZoomTable,
    pub frame_height: u32,
    pub pose: PtzPose,
}

impl ZoomAim {
    pub fn zoom(&self, m: &MasterMsg) -> Option<f64> {
        let h = m.height.filter(|h| *h > 0.1)?;
        let d = (self.pose.r0() * (Vector3::new(m.x, m.y, m.z) - Vector3::from(self.pose.c))).norm();
        (d > 0.1).then(|| self.table.zoom_for_fx(self.target * self.frame_height as f64 * d / h))
    }
}

/// What strict mode does beyond aiming.
#[derive(Clone, Debug, Default)]
pub struct StrictOptions {
    /// stop after this many messages (of the target)
    pub max: Option<usize>,
    /// use only the messages of this identity
    pub target_id: Option<u32>,
    /// grab an image after each aim and measure the target's visibility (simulator truth)
    pub observe: bool,
    pub zoom: Option<ZoomAim>,
}

/// Strict master/slave: every point becomes an absolute move. Bad lines are counted
/// (first error kept) and skipped; camera errors are counted and the loop goes on.
pub fn run_strict(
    cam: &mut dyn Camera,
    mapper: &Mapper,
    input: impl BufRead,
    source: &str,
    opts: &StrictOptions,
) -> Result<MasterSummary> {
    let mut s = MasterSummary::default();
    // a camera that does not answer the limits query is still driven (no clamp warnings)
    let limits = cam.limits().ok();
    let (mut n_view, mut height_sum) = (0usize, 0.0);
    for (i, line) in input.lines().enumerate() {
        if opts.max.is_some_and(|m| s.messages >= m) {
            break;
        }
        let line = line.map_err(|e| Error::io(source, e))?;
        let m = match parse_line(&line, i + 1, source) {
            Ok(Some(m)) => m,
            Ok(None) => continue,
            Err(e) => {
                s.bad_lines += 1;
                s.last_error.get_or_insert(e.to_string());
                continue;
            }
        };
        if !wanted(&m, opts.target_id) {
            s.other_ids += 1;
            continue;
        }
        s.messages += 1;
        let (p, t) = mapper.map(&Vector3::new(m.x, m.y, m.z))?;
        s.aims.push((p, t));
        if let Some(l) = limits {
            if p < l.min_pan || p > l.max_pan || t < l.min_tilt || t > l.max_tilt {
                s.clamped += 1;
                let w = format!(
                    "{source}:{}: aim (pan {p:.2}, tilt {t:.2}) is outside the camera's limits (pan {}..{}, tilt {}..{}); the camera clamps it",
                    i + 1,
                    l.min_pan,
                    l.max_pan,
                    l.min_tilt,
                    l.max_tilt
                );
                eprintln!("warning: {w}");
                if s.warnings.len() < 20 {
                    s.warnings.push(w);
                }
            }
        }
        s.commands += 1;
        let zoom = opts.zoom.as_ref().and_then(|z| z.zoom(&m));
        if let Err(e) = cam.absolute(Some(p), Some(t), zoom) {
            s.camera_errors += 1;
            s.last_error = Some(e.to_string());
        }
        if opts.observe {
            match cam.snapshot() {
                Ok(snap) => {
                    s.observed += 1;
                    if let Some(tb) = snap.truth.and_then(|t| t.target) {
                        s.frames_with_truth += 1;
                        let (gx, gy) = tb.centre();
                        let (fw, fh) = (snap.frame.width as f64, snap.frame.height as f64);
                        if gx >= 0.5 && gy >= 0.5 && gx <= fw + 0.5 && gy <= fh + 0.5 {
                            n_view += 1;
                            height_sum += tb.h / fh;
                        }
                    }
                }
                Err(e) => {
                    s.camera_errors += 1;
                    s.last_error = Some(e.to_string());
                }
            }
        }
    }
    if s.frames_with_truth > 0 {
        s.in_view_fraction = Some(n_view as f64 / s.frames_with_truth as f64);
    }
    if n_view > 0 {
        s.mean_height_fraction = Some(height_sum / n_view as f64);
    }
    Ok(s)
}

/// Hybrid: aim at the first point, let the camera settle, start the tracker on a box of
/// `w x h` at the image centre, then follow. The box: the message's `w`, `h`; else, with
/// the person's height and a pose, the height's projection at the settled zoom (width
/// 0.4 of it, a child's shoulders); else `default_size`.
pub fn run_hybrid(
    cam: &mut dyn Camera,
    mapper: &Mapper,
    input: impl BufRead,
    source: &str,
    default_size: (f64, f64),
    target_id: Option<u32>,
    cfg: &FollowConfig,
) -> Result<(MasterMsg, FollowReport)> {
    let mut first = None;
    for (i, line) in input.lines().enumerate() {
        let line = line.map_err(|e| Error::io(source, e))?;
        if let Some(m) = parse_line(&line, i + 1, source)? {
            if wanted(&m, target_id) {
                first = Some(m);
                break;
            }
        }
    }
    let m = first.ok_or_else(|| Error::input(format!("{source}: no master point before the end of input")))?;
    let (p, t) = mapper.map(&Vector3::new(m.x, m.y, m.z))?;
    cam.absolute(Some(p), Some(t), None)?;
    let (frame, pos) = super::calibrate::settle(cam, 300)?;
    let projected = match (mapper, m.height) {
        (Mapper::Pose(pose), Some(hm)) if hm > 0.1 => {
            let d = (pose.r0() * (Vector3::new(m.x, m.y, m.z) - Vector3::from(pose.c))).norm();
            let hp = cfg.intrinsics.at(pos.zoom).fy * hm / d.max(0.1);
            Some((0.4 * hp, hp))
        }
        _ => None,
    };
    let (w, h) = match (m.w, m.h, projected) {
        (Some(w), Some(h), _) => (w, h),
        (_, _, Some(wh)) => wh,
        _ => (m.w.unwrap_or(default_size.0), m.h.unwrap_or(default_size.1)),
    };
    let b = BBox::from_centre((frame.width as f64 + 1.0) / 2.0, (frame.height as f64 + 1.0) / 2.0, w, h);
    let r = follow(cam, Init::Box(b), cfg)?;
    Ok((m, r))
}

/// Accepts one connection on a loopback address (waits at most `wait`).
pub fn tcp_input(addr: &str, wait: Duration) -> Result<std::io::BufReader<std::net::TcpStream>> {
    let l = std::net::TcpListener::bind(addr).map_err(|e| Error::input(format!("cannot listen on {addr}: {e}")))?;
    let local = l.local_addr().map_err(|e| Error::input(format!("{addr}: {e}")))?;
    if !local.ip().is_loopback() {
        return Err(Error::input(format!("master input listens on loopback only, not {addr}")));
    }
    eprintln!("master input: waiting for a connection on {local}");
    l.set_nonblocking(true).map_err(|e| Error::input(format!("{addr}: {e}")))?;
    let until = Instant::now() + wait;
    loop {
        match l.accept() {
            Ok((s, _)) => {
                s.set_nonblocking(false).map_err(|e| Error::input(format!("{addr}: {e}")))?;
                return Ok(std::io::BufReader::new(s));
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                if Instant::now() > until {
                    return Err(Error::input(format!("no master connected to {local} within {} s", wait.as_secs())));
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(e) => return Err(Error::input(format!("{addr}: {e}"))),
        }
    }
}
