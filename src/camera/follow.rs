//! Closed-loop following: grab a frame, track the target with the covariance tracker,
//! command the camera. Strategies: `limits` (the original work's: re-centre with a
//! relative move only when the target leaves an inner box, then re-seat the tracker
//! where the move is predicted to put the target, keeping its models) and
//! `servo` (proportional visual servoing with continuous speed commands). Zoom keeps the
//! target's height at a chosen fraction of the frame (relative zoom moves for `limits`,
//! continuous zoom for `servo`). Camera errors are counted and the loop goes on; it
//! stops with a summary after too many consecutive errors, at the end of the stream or
//! of the simulator's world sequence, or after `frames` frames. The report says whether
//! the run was `complete` (frame limit or end of the world reached) or why not (`error`:
//! the camera failed, the stream stalled or ended, the world had ended before the loop
//! began); `warnings` lists aims outside the camera's limits and failed re-seats.

use super::geometry::{pan_tilt_to_pixel, pixel_to_relative, ZoomTable};
use super::ptz::{Camera, PtzLimits, PtzPosition, Snapshot};
use crate::backend::{make_engine, Backend};
use crate::error::{Error, Result};
use crate::geometry::BBox;
use crate::tracker::{Tracker, TrackerConfig};
use serde::{Deserialize, Serialize};
use std::time::Instant;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Strategy {
    Limits,
    Servo,
}

impl std::str::FromStr for Strategy {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "limits" => Ok(Strategy::Limits),
            "servo" => Ok(Strategy::Servo),
            _ => Err(format!("unknown strategy '{s}' (limits, servo)")),
        }
    }
}

/// Zoom control keeps the focal length within this factor of the one the first box asks for.
pub const ZOOM_BAND: f64 = 1.5;

/// How the first box is given.
#[derive(Clone, Copy, Debug)]
pub enum Init {
    Box(BBox),
    /// the simulator's ground truth in the first frame
    Truth,
}

#[derive(Clone, Debug)]
pub struct FollowConfig {
    pub strategy: Strategy,
    /// target height / frame height to keep; `None` = no zoom control
    pub zoom_target: Option<f64>,
    /// `limits`: inner box = this fraction of the frame, centred
    pub inner: f64,
    /// `servo`: angular speed per degree of error, 1/s
    pub gain: f64,
    /// `servo`: zoom speed per unit of log size error (VAPIX speed)
    pub zoom_gain: f64,
    /// pan/tilt speed of the camera at VAPIX speed 100, degrees/s
    pub max_speed: f64,
    /// intrinsics per zoom (pixel -> angle)
    pub intrinsics: ZoomTable,
    pub tracker: TrackerConfig,
    pub frames: Option<usize>,
    /// stop after this many consecutive camera errors
    pub max_errors: usize,
    /// read frames from the MJPEG stream instead of snapshots
    pub use_stream: bool,
    /// `servo`: query the position every N frames (for the zoom-dependent focal length)
    pub position_every: usize,
    /// engine of the tracker
    pub backend: Backend,
    /// the camera's limits, when known: aims beyond them are reported as warnings
    pub limits: Option<PtzLimits>,
}

impl FollowConfig {
    /// The loop's tracker: the improved mode with one scale (`scale_steps = 1`). The loop
    /// owns the size: each zoom change rescales the box by the focal-length ratio; the
    /// tracker's own scale search pulled the box back towards the model's size between
    /// re-seats (Woman, servo, default faults: in view 0.69 with it, 0.96 without).
    pub fn loop_tracker() -> TrackerConfig {
        let mut t = TrackerConfig::default();
        t.improved.scale_steps = 1;
        t
    }

    pub fn new(strategy: Strategy, intrinsics: ZoomTable) -> FollowConfig {
        FollowConfig {
            strategy,
            zoom_target: None,
            inner: 0.5,
            gain: 3.0,
            zoom_gain: 60.0,
            max_speed: 40.0,
            intrinsics,
            tracker: FollowConfig::loop_tracker(),
            frames: None,
            max_errors: 10,
            use_stream: false,
            position_every: 10,
            backend: Backend::Cpu,
            limits: None,
        }
    }
}

/// Per-frame record.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FollowFrame {
    pub bbox: BBox,
    pub truth: Option<BBox>,
    pub world_frame: Option<usize>,
}

/// Summary of a following run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FollowReport {
    pub strategy: Strategy,
    /// the tracker's engine (`cpu`, `gpu`, ...)
    #[serde(default)]
    pub backend: String,
    /// the loop reached its frame limit or the end of the world; false when the camera
    /// failed, the stream stalled or ended early, or the world had already ended
    #[serde(default)]
    pub complete: bool,
    /// why the run is not complete
    #[serde(default)]
    pub error: Option<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    pub frames: usize,
    /// frames with simulator ground truth
    pub frames_with_truth: usize,
    pub in_view_fraction: Option<f64>,
    /// world frames that went by while following (simulator: from the first world frame
    /// seen to the last, those the loop did not see included)
    #[serde(default)]
    pub world_frames: Option<usize>,
    /// fraction of those world frames with the target in view: a frame seen in view
    /// counts for itself and the unseen world frames up to the next frame seen
    #[serde(default)]
    pub in_view_world_fraction: Option<f64>,
    /// distance of the true target centre from the image centre (in-view frames), px
    pub mean_centring_error_px: Option<f64>,
    /// the same relative to the half-diagonal of the frame
    pub mean_centring_error_rel: Option<f64>,
    /// |true height / frame height - zoom target| / zoom target (in-view frames)
    pub mean_size_error: Option<f64>,
    /// mean true height / frame height (in-view frames)
    pub mean_height_fraction: Option<f64>,
    /// tracker box centre vs true centre (in-view frames), px
    pub mean_tracking_error_px: Option<f64>,
    pub commands: u64,
    pub position_queries: u64,
    pub camera_errors: u64,
    pub last_error: Option<String>,
    /// why the loop ended
    pub stopped: String,
    /// control loop time per frame excluding tracking and camera requests, ms
    pub overhead_ms_per_frame: f64,
    pub tracking_ms_per_frame: f64,
    pub camera_ms_per_frame: f64,
    #[serde(skip_serializing_if = "Vec::is_empty", default)]
    pub per_frame: Vec<FollowFrame>,
}

struct Timed {
    cam: f64,
    track: f64,
}

fn timed<T>(acc: &mut f64, f: impl FnOnce() -> T) -> T {
    let t = Instant::now();
    let r = f();
    *acc += t.elapsed().as_secs_f64();
    r
}

/// Where a `limits` move is heading: the target's direction and its size then.
struct Pending {
    dir: (f64, f64),
    size: (f64, f64),
    fx: f64,
    last: PtzPosition,
    still: usize,
}

/// A camera error's text without the `camera:` prefix (for messages that add their own).
fn plain(e: &Error) -> String {
    match e {
        Error::Camera(m) => m.clone(),
        e => e.to_string(),
    }
}

/// World frames from the first to the last one seen, and the fraction of them in view,
/// each seen frame standing for the world frames up to the next one seen (of several
/// snapshots of one world frame, the last counts).
fn world_coverage(seen: &mut [(usize, bool)]) -> Option<(usize, f64)> {
    seen.sort_by_key(|s| s.0);
    let (first, end) = (seen.first()?.0, seen.last()?.0 + 1);
    let mut covered = 0usize;
    for (i, &(f, v)) in seen.iter().enumerate() {
        let next = seen.get(i + 1).map(|n| n.0).unwrap_or(end);
        if v && next != f {
            covered += next - f;
        }
    }
    Some((end - first, covered as f64 / (end - first) as f64))
}

/// Runs the loop until a stop condition; camera errors end up in the report.
pub fn follow(cam: &mut dyn Camera, init: Init, cfg: &FollowConfig) -> Result<FollowReport> {
    if !(cfg.inner > 0.0 && cfg.inner < 1.0) {
        return Err(Error::input(format!("inner box fraction {} must be in (0, 1)", cfg.inner)));
    }
    if let Some(z) = cfg.zoom_target {
        if !(z > 0.0 && z < 1.0) {
            return Err(Error::input(format!("zoom target {z} must be a fraction of the frame height in (0, 1)")));
        }
    }
    let mut engine = make_engine(cfg.backend)?;
    let engine = engine.as_mut();
    let mut warnings: Vec<String> = Vec::new();
    let warn = |w: String, warnings: &mut Vec<String>| {
        if warnings.len() < 20 && !warnings.contains(&w) {
            eprintln!("warning: {w}");
            warnings.push(w);
        }
    };
    let mut reseat_failures = 0usize;
    let mut clamp_warned = false;
    let mut fatal: Option<String> = None;
    let mut seen: Vec<(usize, bool)> = Vec::new();
    let mut tm = Timed { cam: 0.0, track: 0.0 };
    let mut stream = if cfg.use_stream { Some(timed(&mut tm.cam, || cam.stream())?) } else { None };
    let cmd0 = cam.commands_sent();
    let mut pos = timed(&mut tm.cam, || cam.position())?;
    let mut queries = 1u64;
    let mut tracker: Option<Tracker> = None;
    let mut errors = 0u64;
    let mut consecutive = 0usize;
    let mut last_error: Option<String> = None;
    let mut stopped = String::from("frame limit reached");
    let mut per_frame = Vec::new();
    let mut frames = 0usize;
    let mut overhead = 0.0;
    let mut last_cmd = (0i32, 0i32, 0i32);
    let mut pending: Option<Pending> = None;
    let mut seat_fx = cfg.intrinsics.at(pos.zoom).fx;
    let mut zoom_settle = 0usize;
    // focal length that gives the zoom target for the first box; zoom control stays
    // within a factor ZOOM_BAND of it (a tracker's size estimate is unreliable)
    let mut fx_goal: Option<f64> = None;
    let (mut n_truth, mut n_view) = (0usize, 0usize);
    let (mut sum_c, mut sum_cr, mut sum_s, mut sum_h, mut sum_t) = (0.0, 0.0, 0.0, 0.0, 0.0);
    loop {
        if cfg.frames.is_some_and(|n| frames >= n) {
            break;
        }
        let t_frame = Instant::now();
        let (cam0, track0) = (tm.cam, tm.track);
        let got: Option<Result<Snapshot>> = timed(&mut tm.cam, || match stream.as_mut() {
            Some(s) => s.next(),
            None => Some(cam.snapshot()),
        });
        let snap = match got {
            None => {
                stopped = "stream ended".into();
                if cfg.frames.is_none_or(|n| frames < n) {
                    fatal = Some(format!("the camera's stream ended after {frames} frames"));
                }
                break;
            }
            Some(Err(e)) => {
                errors += 1;
                consecutive += 1;
                last_error = Some(plain(&e));
                if consecutive >= cfg.max_errors || stream.is_some() {
                    stopped = format!("stopped after {consecutive} consecutive camera error(s): {}", plain(&e));
                    fatal = Some(stopped.clone());
                    break;
                }
                continue;
            }
            Some(Ok(s)) => s,
        };
        consecutive = 0;
        let frame = &snap.frame;
        // tracking
        let bbox = match tracker.as_mut() {
            None => {
                let b = match init {
                    Init::Box(b) => b,
                    Init::Truth => snap
                        .truth
                        .and_then(|t| t.target)
                        .ok_or_else(|| Error::input("--init sim: the camera sent no ground truth (not a simulator with a ground-truthed world?)"))?,
                };
                let t = timed(&mut tm.track, || Tracker::new(cfg.tracker.clone(), engine, frame, b))?;
                if let Some(z) = cfg.zoom_target {
                    fx_goal = Some(cfg.intrinsics.at(pos.zoom).fx * z / (t.bbox.h / frame.height as f64).max(1e-3));
                }
                let bb = t.bbox;
                tracker = Some(t);
                bb
            }
            Some(t) => {
                if let Some(p) = pending.as_mut() {
                    // re-seat where the move puts the target
                    let q = timed(&mut tm.cam, || cam.position());
                    queries += 1;
                    if let Ok(q) = q {
                        pos = q;
                        let k = cfg.intrinsics.at(q.zoom);
                        if let Some((x, y)) = pan_tilt_to_pixel(&k, q.pan, q.tilt, p.dir.0, p.dir.1) {
                            let s = k.fx / p.fx;
                            let (w, h) = ((p.size.0 * s).max(4.0), (p.size.1 * s).max(4.0));
                            let b = BBox::from_centre(x + 1.0, y + 1.0, w, h);
                            if b.x >= 1.0
                                && b.y >= 1.0
                                && b.x + b.w <= frame.width as f64
                                && b.y + b.h <= frame.height as f64
                            {
                                // a box that does not fit leaves the track as it was
                                if let Err(e) = timed(&mut tm.track, || t.reseat(frame, b)) {
                                    reseat_failures += 1;
                                    warn(format!("re-seating the tracker after a move failed: {e}"), &mut warnings);
                                }
                            }
                        }
                        seat_fx = k.fx;
                        let moved = (q.pan - p.last.pan).abs() > 1e-3
                            || (q.tilt - p.last.tilt).abs() > 1e-3
                            || (q.zoom - p.last.zoom).abs() > 0.5;
                        p.still = if moved { 0 } else { p.still + 1 };
                        p.last = q;
                        if p.still >= 2 {
                            pending = None;
                        }
                    }
                }
                // zoom compensation: scale the box by the focal-length change since it was set
                if pending.is_none() && cfg.strategy == Strategy::Servo && (last_cmd.2 != 0 || zoom_settle > 0) {
                    if let Ok(q) = timed(&mut tm.cam, || cam.position()) {
                        pos = q;
                    }
                    queries += 1;
                    zoom_settle = zoom_settle.saturating_sub(1);
                }
                let fx_now = cfg.intrinsics.at(pos.zoom).fx;
                if pending.is_none() && (fx_now / seat_fx - 1.0).abs() > 0.03 {
                    let s = fx_now / seat_fx;
                    let (x, y) = t.bbox.centre();
                    let b = BBox::from_centre(x, y, (t.bbox.w * s).max(4.0), (t.bbox.h * s).max(4.0));
                    if b.x >= 1.0 && b.y >= 1.0 && b.x + b.w <= frame.width as f64 && b.y + b.h <= frame.height as f64 {
                        if let Err(e) = timed(&mut tm.track, || t.reseat(frame, b)) {
                            reseat_failures += 1;
                            warn(format!("re-seating the tracker after a zoom change failed: {e}"), &mut warnings);
                        }
                    }
                    seat_fx = fx_now;
                }
                match timed(&mut tm.track, || t.step(engine, frame)) {
                    Ok(r) => r.bbox,
                    Err(e) => return Err(Error::Tracking(format!("tracker failed at frame {}: {e}", frames + 1))),
                }
            }
        };
        frames += 1;
        // truth metrics
        let (fw, fh) = (frame.width as f64, frame.height as f64);
        if let Some(tb) = snap.truth.and_then(|t| t.target) {
            n_truth += 1;
            let (gx, gy) = tb.centre();
            let in_view = gx >= 0.5 && gy >= 0.5 && gx <= fw + 0.5 && gy <= fh + 0.5;
            if let Some(t) = snap.truth {
                seen.push((t.frame, in_view));
            }
            if in_view {
                n_view += 1;
                let d = ((gx - (fw + 1.0) / 2.0).powi(2) + (gy - (fh + 1.0) / 2.0).powi(2)).sqrt();
                sum_c += d;
                sum_cr += d / (0.5 * fw.hypot(fh));
                let hf = tb.h / fh;
                sum_h += hf;
                if let Some(z) = cfg.zoom_target {
                    sum_s += (hf - z).abs() / z;
                }
                let (bx, by) = bbox.centre();
                sum_t += (bx - gx).hypot(by - gy);
            }
        }
        per_frame.push(FollowFrame {
            bbox,
            truth: snap.truth.and_then(|t| t.target),
            world_frame: snap.truth.map(|t| t.frame),
        });
        // control
        let (cx, cy) = bbox.centre();
        let (cx, cy) = (cx - 1.0, cy - 1.0);
        if let (Some(l), false) = (cfg.limits, clamp_warned) {
            let (p, t) = super::geometry::pixel_to_pan_tilt(&cfg.intrinsics.at(pos.zoom), pos.pan, pos.tilt, cx, cy);
            if p < l.min_pan - 0.05 || p > l.max_pan + 0.05 || t < l.min_tilt - 0.05 || t > l.max_tilt + 0.05 {
                clamp_warned = true;
                warn(
                    format!(
                        "frame {frames}: the target (pan {p:.2}, tilt {t:.2}) is outside the camera's limits (pan {}..{}, tilt {}..{}); the aim is clamped",
                        l.min_pan, l.max_pan, l.min_tilt, l.max_tilt
                    ),
                    &mut warnings,
                );
            }
        }
        match cfg.strategy {
            Strategy::Servo => {
                if cfg.position_every > 0 && frames.is_multiple_of(cfg.position_every) {
                    if let Ok(q) = timed(&mut tm.cam, || cam.position()) {
                        pos = q;
                    }
                    queries += 1;
                }
                let k = cfg.intrinsics.at(pos.zoom);
                let (rp, rt) = pixel_to_relative(&k, pos.pan, pos.tilt, cx, cy);
                let hfov = k.hfov(frame.width);
                let dead = 0.02 * hfov;
                let sp = |e: f64| -> i32 {
                    if e.abs() < dead {
                        0
                    } else {
                        ((cfg.gain * e / cfg.max_speed) * 100.0).round().clamp(-100.0, 100.0) as i32
                    }
                };
                let (vp, vt) = (sp(rp), sp(rt));
                let vz = match cfg.zoom_target {
                    Some(z) => {
                        let e = (z / (bbox.h / fh).max(1e-3)).ln();
                        let fx = k.fx;
                        let capped =
                            fx_goal.is_some_and(|g| (e > 0.0 && fx > g * ZOOM_BAND) || (e < 0.0 && fx < g / ZOOM_BAND));
                        if e.abs() < 0.08 || capped {
                            0
                        } else {
                            (cfg.zoom_gain * e).round().clamp(-100.0, 100.0) as i32
                        }
                    }
                    None => 0,
                };
                let changed = |a: i32, b: i32| a != b && ((a - b).abs() >= 2 || a == 0 || b == 0);
                if changed(vp, last_cmd.0) || changed(vt, last_cmd.1) {
                    let r = timed(&mut tm.cam, || cam.continuous(vp, vt));
                    match r {
                        Ok(()) => {
                            last_cmd.0 = vp;
                            last_cmd.1 = vt;
                        }
                        Err(e) => {
                            errors += 1;
                            last_error = Some(plain(&e));
                        }
                    }
                }
                if changed(vz, last_cmd.2) {
                    match timed(&mut tm.cam, || cam.continuous_zoom(vz)) {
                        Ok(()) => {
                            if vz == 0 {
                                zoom_settle = 10;
                            }
                            last_cmd.2 = vz;
                        }
                        Err(e) => {
                            errors += 1;
                            last_error = Some(plain(&e));
                        }
                    }
                }
            }
            Strategy::Limits => {
                if pending.is_none() {
                    let (hw, hh) = (cfg.inner * fw / 2.0, cfg.inner * fh / 2.0);
                    let (mx, my) = ((fw - 1.0) / 2.0, (fh - 1.0) / 2.0);
                    let outside = (cx - mx).abs() > hw || (cy - my).abs() > hh;
                    let k = cfg.intrinsics.at(pos.zoom);
                    let mut rz = 0.0;
                    if let Some(z) = cfg.zoom_target {
                        let r = bbox.h / fh;
                        if r < z / 1.33 || r > z * 1.33 {
                            let mut fx = k.fx * z / r.max(1e-3);
                            if let Some(g) = fx_goal {
                                fx = fx.clamp(g / ZOOM_BAND, g * ZOOM_BAND);
                            }
                            rz = cfg.intrinsics.zoom_for_fx(fx) - pos.zoom;
                        }
                    }
                    if outside || rz.abs() >= 1.0 {
                        let (rp, rt) =
                            if outside { pixel_to_relative(&k, pos.pan, pos.tilt, cx, cy) } else { (0.0, 0.0) };
                        match timed(&mut tm.cam, || cam.relative(rp, rt, rz)) {
                            Ok(()) => {
                                let dir = super::geometry::pixel_to_pan_tilt(&k, pos.pan, pos.tilt, cx, cy);
                                pending = Some(Pending { dir, size: (bbox.w, bbox.h), fx: k.fx, last: pos, still: 0 });
                            }
                            Err(e) => {
                                errors += 1;
                                last_error = Some(plain(&e));
                            }
                        }
                    }
                }
            }
        }
        let total = t_frame.elapsed().as_secs_f64();
        overhead += (total - (tm.cam - cam0) - (tm.track - track0)).max(0.0);
        if snap.truth.is_some_and(|t| t.last) {
            stopped = "end of the simulated world sequence".into();
            if frames == 1 {
                let w = "the simulated world sequence had already ended when following began (1 frame seen); \
                         restart the simulator or use --clock step"
                    .to_string();
                warn(w.clone(), &mut warnings);
                fatal = Some(w);
            }
            break;
        }
    }
    if cfg.strategy == Strategy::Servo && (last_cmd.0 != 0 || last_cmd.1 != 0 || last_cmd.2 != 0) {
        if let Err(e) = cam.stop() {
            errors += 1;
            last_error = Some(plain(&e));
        }
    }
    if reseat_failures > 1 {
        warnings.push(format!("{reseat_failures} re-seats of the tracker failed in all"));
    }
    let coverage = world_coverage(&mut seen);
    let (world_frames, in_view_world_fraction) = (coverage.map(|c| c.0), coverage.map(|c| c.1));
    let nf = frames.max(1) as f64;
    let nv = n_view.max(1) as f64;
    let some_if = |c: bool, v: f64| if c { Some(v) } else { None };
    Ok(FollowReport {
        strategy: cfg.strategy,
        backend: engine.backend().to_string(),
        complete: fatal.is_none(),
        error: fatal,
        warnings,
        world_frames,
        in_view_world_fraction,
        frames,
        frames_with_truth: n_truth,
        in_view_fraction: some_if(n_truth > 0, n_view as f64 / n_truth.max(1) as f64),
        mean_centring_error_px: some_if(n_view > 0, sum_c / nv),
        mean_centring_error_rel: some_if(n_view > 0, sum_cr / nv),
        mean_size_error: some_if(n_view > 0 && cfg.zoom_target.is_some(), sum_s / nv),
        mean_height_fraction: some_if(n_view > 0, sum_h / nv),
        mean_tracking_error_px: some_if(n_view > 0, sum_t / nv),
        commands: cam.commands_sent() - cmd0,
        position_queries: queries,
        camera_errors: errors,
        last_error,
        stopped,
        overhead_ms_per_frame: overhead / nf * 1e3,
        tracking_ms_per_frame: tm.track / nf * 1e3,
        camera_ms_per_frame: tm.cam / nf * 1e3,
        per_frame,
    })
}
