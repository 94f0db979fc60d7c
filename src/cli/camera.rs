//! `camera-sim`, `follow` (with optional master input), `presets-plan` and `calibrate`
//! (in [`super::calibrate`]): the camera
//! module's command line, wired into [`super::Cmd`] as one flattened variant.

use super::opts::{parse_box, TrackerOpts};
use crate::camera::follow::{follow, FollowConfig, FollowReport, Init, Strategy};
use crate::camera::geometry::{PanTiltLut, PtzPose, ZoomTable};
use crate::camera::master::{run_hybrid, run_strict, tcp_input, Mapper, StrictOptions, ZoomAim};
use crate::camera::presets::{draw_png, plan, PlanInput};
use crate::camera::ptz::PtzPosition;
use crate::camera::sim::{self, Clock, Faults, SimConfig, World};
use crate::camera::vapix::{redact_url, Credentials, VapixCamera, VapixConfig};
use crate::error::{Error, Result};
use clap::{Args, Subcommand};
use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Subcommand)]
pub enum CameraCmd {
    /// Serve a simulated PTZ camera (VAPIX over HTTP) looking at a still image or a sequence.
    CameraSim(SimArgs),
    /// Follow a target with a PTZ camera: grab, track, command.
    Follow(FollowArgs),
    /// Plan preset positions covering a pan x tilt range at several zoom levels.
    PresetsPlan(PresetsArgs),
    /// Measure camera geometry: zoom table (focal), pose (DLT), look-up table (lut).
    Calibrate {
        #[command(subcommand)]
        cmd: super::calibrate::CalibrateCmd,
    },
}

#[derive(Args)]
pub struct SimArgs {
    /// World: an OTB sequence folder, a folder of frames, a still image, or `lab:DIR`
    /// (a `lab-sim` recording's room in 3D, seen from the mount in DIR/ptz.json).
    #[arg(long)]
    pub world: PathBuf,
    #[arg(long, default_value = "127.0.0.1:0")]
    pub listen: String,
    /// Fault setting: none, default or heavy (the options below override parts of it).
    #[arg(long, default_value = "default")]
    pub faults: String,
    /// Std dev of the pan/tilt error of each positioning command, degrees.
    #[arg(long)]
    pub offset_deg: Option<f64>,
    /// Delay before a continuous move stops: MIN,MAX seconds.
    #[arg(long, allow_hyphen_values = true)]
    pub stop_delay: Option<String>,
    /// Std dev of the zoom reached, zoom units.
    #[arg(long)]
    pub zoom_error: Option<f64>,
    /// Request latency MIN,MAX ms.
    #[arg(long)]
    pub latency_ms: Option<String>,
    /// Probability that a command is acknowledged but ignored.
    #[arg(long)]
    pub drop_prob: Option<f64>,
    /// Probability that a request is never answered.
    #[arg(long)]
    pub hang_prob: Option<f64>,
    /// Probability that an image reply is cut short.
    #[arg(long)]
    pub truncate_prob: Option<f64>,
    /// Answer query=position with garbage.
    #[arg(long)]
    pub garble_position: bool,
    /// The MJPEG stream stalls after this many frames.
    #[arg(long)]
    pub stream_stall_after: Option<usize>,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// real (wall clock) or step (one world frame per served image; reproducible).
    #[arg(long, default_value = "real")]
    pub clock: String,
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// Horizontal FOV of the camera at zoom 1, degrees.
    #[arg(long, default_value_t = 60.0)]
    pub hfov: f64,
    /// Horizontal FOV of the world image, degrees.
    #[arg(long, default_value_t = 60.0)]
    pub world_hfov: f64,
    /// Magnification at zoom 9999.
    #[arg(long, default_value_t = 10.0)]
    pub max_mag: f64,
    /// Pan/tilt speed at VAPIX speed 100, degrees/s.
    #[arg(long, default_value_t = 40.0)]
    pub max_speed: f64,
    /// Ground-truth box of the target in a still world image (x,y,w,h); in a lab world,
    /// the child id whose box is the truth (default: the recording's target).
    #[arg(long)]
    pub target: Option<String>,
    /// Start position pan,tilt,zoom (default: aimed at the first ground-truth box, zoom 1).
    #[arg(long, allow_hyphen_values = true)]
    pub start: Option<String>,
    /// Require authentication with COVTRACK_CAMERA_USER / COVTRACK_CAMERA_PASSWORD.
    #[arg(long)]
    pub auth: bool,
    /// Offer Basic instead of Digest authentication.
    #[arg(long, requires = "auth")]
    pub basic: bool,
}

#[derive(Args)]
pub struct FollowArgs {
    /// Camera base URL, e.g. http://127.0.0.1:8080 (credentials: userinfo or COVTRACK_CAMERA_USER/PASSWORD).
    #[arg(long)]
    pub camera: String,
    /// Initial box x,y,w,h in the first frame, or `sim` (the simulator's ground truth).
    #[arg(long)]
    pub init: Option<String>,
    #[arg(long, default_value = "servo")]
    pub strategy: Strategy,
    /// Keep the target's height at this fraction of the frame height.
    #[arg(long)]
    pub zoom_target: Option<f64>,
    /// limits: inner box as a fraction of the frame.
    #[arg(long, default_value_t = 0.5)]
    pub inner: f64,
    /// servo: angular speed per degree of error, 1/s.
    #[arg(long, default_value_t = 3.0)]
    pub gain: f64,
    /// Camera pan/tilt speed at VAPIX speed 100, degrees/s.
    #[arg(long, default_value_t = 40.0)]
    pub max_speed: f64,
    /// Horizontal FOV at zoom 1 (when no --intrinsics).
    #[arg(long, default_value_t = 60.0)]
    pub hfov: f64,
    /// Magnification at zoom 9999 (when no --intrinsics).
    #[arg(long, default_value_t = 10.0)]
    pub max_mag: f64,
    /// Zoom table JSON ({"rows": [[zoom, {fx,fy,cx,cy}], ...]}).
    #[arg(long)]
    pub intrinsics: Option<PathBuf>,
    #[arg(long)]
    pub frames: Option<usize>,
    #[arg(long, default_value_t = 10)]
    pub max_errors: usize,
    /// Read the MJPEG stream instead of snapshots.
    #[arg(long)]
    pub stream: bool,
    /// Per-request timeout, ms.
    #[arg(long, default_value_t = 3000)]
    pub timeout_ms: u64,
    #[arg(long, default_value_t = 2)]
    pub retries: u32,
    #[command(flatten)]
    pub tracker: TrackerOpts,
    /// Master input: `stdin` or `tcp:127.0.0.1:PORT` (JSON lines {"x","y","z"}).
    #[arg(long)]
    pub master: Option<String>,
    /// strict (aim at every point) or hybrid (aim at the first, then track).
    #[arg(long, default_value = "strict")]
    pub master_mode: String,
    /// Camera pose JSON {r0, c} for master points.
    #[arg(long)]
    pub pose: Option<PathBuf>,
    /// Look-up table JSON {records: [[[x,y,z], pan, tilt], ...]} for master points.
    #[arg(long)]
    pub lut: Option<PathBuf>,
    /// Use only the master's points of this identity (`"id"` in its lines).
    #[arg(long)]
    pub target_id: Option<u32>,
    /// strict: grab an image after each aim and report how often the target is in view
    /// (the simulator's truth).
    #[arg(long)]
    pub observe: bool,
    /// hybrid: box size w,h handed to the tracker when the point gives none.
    #[arg(long, default_value = "24,64")]
    pub handover_size: String,
    /// Write the JSON report (with per-frame boxes) here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Args)]
pub struct PresetsArgs {
    /// Pan range MIN,MAX degrees.
    #[arg(long, default_value = "-170,170", allow_hyphen_values = true)]
    pub pan: String,
    /// Tilt range MIN,MAX degrees.
    #[arg(long, default_value = "-90,0", allow_hyphen_values = true)]
    pub tilt: String,
    #[arg(long, default_value_t = 55.0)]
    pub hfov: f64,
    #[arg(long, default_value_t = 31.0)]
    pub vfov: f64,
    /// Magnifications of the zoom levels.
    #[arg(long, default_value = "1,2,4,8")]
    pub zooms: String,
    #[arg(long, default_value_t = 0.2)]
    pub overlap: f64,
    /// The camera's preset limit.
    #[arg(long, default_value_t = 256)]
    pub limit: usize,
    #[arg(long)]
    pub png: Option<PathBuf>,
    #[arg(long)]
    pub json: Option<PathBuf>,
}

fn floats(s: &str, n: usize, what: &str) -> Result<Vec<f64>> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| {
            p.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| Error::input(format!("{what}: bad number '{p}' in '{s}'")))
        })
        .collect::<Result<_>>()?;
    if n > 0 && v.len() != n {
        return Err(Error::input(format!("{what}: '{s}' must have {n} comma-separated values")));
    }
    Ok(v)
}

fn range(s: &str, what: &str) -> Result<(f64, f64)> {
    let v = floats(s, 2, what)?;
    Ok((v[0], v[1]))
}

fn prob(p: Option<f64>, what: &str, dflt: f64) -> Result<f64> {
    match p {
        Some(v) if !(0.0..=1.0).contains(&v) => {
            Err(Error::input(format!("{what} {v} must be a probability in [0, 1]")))
        }
        Some(v) => Ok(v),
        None => Ok(dflt),
    }
}

pub fn sim_config(a: &SimArgs) -> Result<SimConfig> {
    let mut world = World::open(&a.world)?;
    if let Some(t) = &a.target {
        match &mut world {
            World::Still { target, .. } => *target = Some(parse_box(t)?),
            World::Lab(scene) => {
                let id: u16 = t.trim().parse().map_err(|_| {
                    Error::input(format!("--target '{t}': a lab world's target is a child id (1, 2, ...)"))
                })?;
                let dir = a.world.to_str().and_then(|s| s.strip_prefix("lab:")).unwrap_or_default();
                *scene = std::sync::Arc::new(sim::LabScene::open(std::path::Path::new(dir), Some(id))?);
            }
            _ => return Err(Error::input("--target is for a still world image; a sequence has its own ground truth")),
        }
    }
    let mut f = Faults::by_name(&a.faults)?;
    if let Some(v) = a.offset_deg {
        f.offset_deg = v.abs();
    }
    if let Some(s) = &a.stop_delay {
        f.stop_delay = range(s, "--stop-delay")?;
    }
    if let Some(v) = a.zoom_error {
        f.zoom_error = v.abs();
    }
    if let Some(s) = &a.latency_ms {
        f.latency_ms = range(s, "--latency-ms")?;
    }
    f.drop_prob = prob(a.drop_prob, "--drop-prob", f.drop_prob)?;
    f.hang_prob = prob(a.hang_prob, "--hang-prob", f.hang_prob)?;
    f.truncate_prob = prob(a.truncate_prob, "--truncate-prob", f.truncate_prob)?;
    f.garble_position |= a.garble_position;
    f.stream_stall_after = a.stream_stall_after.or(f.stream_stall_after);
    let mut c = SimConfig::new(world);
    c.faults = f;
    c.seed = a.seed;
    c.clock = match a.clock.as_str() {
        "real" => Clock::Real,
        "step" => Clock::Step,
        o => return Err(Error::input(format!("--clock '{o}' must be real or step"))),
    };
    c.fps = a.fps;
    c.hfov1 = a.hfov;
    c.world_hfov = a.world_hfov;
    c.max_mag = a.max_mag;
    c.max_speed = a.max_speed;
    if let Some(s) = &a.start {
        let v = floats(s, 3, "--start")?;
        c.start = Some(PtzPosition { pan: v[0], tilt: v[1], zoom: v[2] });
    }
    if a.auth {
        let cr = Credentials::from_env().ok_or_else(|| {
            Error::input("--auth needs COVTRACK_CAMERA_USER (and COVTRACK_CAMERA_PASSWORD) in the environment")
        })?;
        c.auth = Some((cr.user, cr.password));
        c.basic_auth = a.basic;
    }
    Ok(c)
}

fn cmd_sim(a: &SimArgs) -> Result<()> {
    let cfg = sim_config(a)?;
    let h = sim::start(cfg, &a.listen)?;
    println!("camera-sim listening on {}", h.url());
    let _ = std::io::stdout().flush();
    h.wait();
    Ok(())
}

pub fn print_follow(r: &FollowReport) {
    let f = |v: Option<f64>, d: usize| v.map(|x| format!("{x:.d$}")).unwrap_or_else(|| "-".into());
    println!(
        "follow ({:?}): {} frames, in view {}, centring error {} px ({} of half-diagonal), size error {}, height fraction {}, tracking error {} px",
        r.strategy,
        r.frames,
        f(r.in_view_fraction, 3),
        f(r.mean_centring_error_px, 1),
        f(r.mean_centring_error_rel, 3),
        f(r.mean_size_error, 3),
        f(r.mean_height_fraction, 3),
        f(r.mean_tracking_error_px, 1)
    );
    println!(
        "  commands {}, position queries {}, camera errors {}, loop overhead {:.4} ms/frame, tracking {:.2} ms/frame, camera {:.2} ms/frame; {}",
        r.commands, r.position_queries, r.camera_errors, r.overhead_ms_per_frame, r.tracking_ms_per_frame, r.camera_ms_per_frame, r.stopped
    );
    if let Some(e) = &r.last_error {
        println!("  last camera error: {e}");
    }
    if let Some(w) = r.in_view_world_fraction {
        println!(
            "  world frames while following {}, in view on {w:.3} of them (unseen frames take the state of the last one seen)",
            r.world_frames.unwrap_or(0)
        );
    }
    println!("  backend {}, complete: {}", r.backend, r.complete);
}

fn cmd_follow(a: &FollowArgs) -> Result<()> {
    let vc = VapixConfig {
        connect_timeout: Duration::from_millis(a.timeout_ms.min(5000)),
        read_timeout: Duration::from_millis(a.timeout_ms),
        request_timeout: Duration::from_millis(a.timeout_ms * 2),
        retries: a.retries,
        ..VapixConfig::default()
    };
    let mut cam = VapixCamera::new(&a.camera, vc)?;
    let table = match &a.intrinsics {
        Some(p) => ZoomTable::load(p)?,
        None => {
            // the frame size comes from a first snapshot
            let s = crate::camera::ptz::Camera::snapshot(&mut cam).map_err(|e| match e {
                Error::Camera(m) => Error::Camera(format!("{m} ({})", redact_url(&a.camera))),
                e => e,
            })?;
            ZoomTable::from_zoom_law(a.hfov, s.frame.width, s.frame.height, a.max_mag, 11)
        }
    };
    let mut cfg = FollowConfig::new(a.strategy, table);
    cfg.zoom_target = a.zoom_target;
    cfg.inner = a.inner;
    cfg.gain = a.gain;
    cfg.max_speed = a.max_speed;
    // the loop's own tracker defaults (one scale, see FollowConfig::loop_tracker), then
    // whatever the options set
    cfg.tracker = a.tracker.config_over(FollowConfig::loop_tracker().improved)?;
    cfg.frames = a.frames;
    cfg.max_errors = a.max_errors.max(1);
    cfg.use_stream = a.stream;
    cfg.backend = a.tracker.backend;
    // for warnings about aims beyond the limits; a camera without the query still works
    cfg.limits = crate::camera::ptz::Camera::limits(&mut cam).ok();
    if let Some(m) = &a.master {
        let mapper = match (&a.pose, &a.lut) {
            (Some(p), None) => Mapper::Pose(PtzPose::load(p)?),
            (None, Some(l)) => {
                let s = std::fs::read_to_string(l).map_err(|e| Error::io(l, e))?;
                Mapper::Lut(
                    serde_json::from_str::<PanTiltLut>(&s)
                        .map_err(|e| Error::file(l, Some(e.line()), format!("not a look-up table: {e}")))?,
                )
            }
            _ => return Err(Error::input("--master needs exactly one of --pose FILE or --lut FILE")),
        };
        let (input, name): (Box<dyn std::io::BufRead>, String) = if m == "stdin" {
            (Box::new(std::io::BufReader::new(std::io::stdin())), "stdin".into())
        } else if let Some(addr) = m.strip_prefix("tcp:") {
            (Box::new(tcp_input(addr, Duration::from_secs(60))?), m.clone())
        } else {
            return Err(Error::input(format!("--master '{m}' must be stdin or tcp:127.0.0.1:PORT")));
        };
        match a.master_mode.as_str() {
            "strict" => {
                let zoom = match (a.zoom_target, &mapper) {
                    (Some(z), Mapper::Pose(pose)) => Some(ZoomAim {
                        target: z,
                        table: cfg.intrinsics.clone(),
                        frame_height: crate::camera::ptz::Camera::snapshot(&mut cam)?.frame.height,
                        pose: pose.clone(),
                    }),
                    (Some(_), Mapper::Lut(_)) => {
                        return Err(Error::input(
                            "--zoom-target with a strict master needs --pose (distances), not --lut",
                        ))
                    }
                    _ => None,
                };
                let opts = StrictOptions { max: a.frames, target_id: a.target_id, observe: a.observe, zoom };
                let s = run_strict(&mut cam, &mapper, input, &name, &opts)?;
                println!(
                    "master (strict): {} points, {} commands, {} bad lines, {} camera errors, {} aims clamped to the limits",
                    s.messages, s.commands, s.bad_lines, s.camera_errors, s.clamped
                );
                if let Some(f) = s.in_view_fraction {
                    println!("  target in view on {:.3} of {} observed frames", f, s.frames_with_truth);
                }
                if let Some(e) = &s.last_error {
                    println!("  last error: {e}");
                }
                if let Some(p) = &a.json {
                    std::fs::write(p, serde_json::to_string_pretty(&s).unwrap_or_default())
                        .map_err(|e| Error::io(p, e))?;
                }
                return Ok(());
            }
            "hybrid" => {
                let hs = floats(&a.handover_size, 2, "--handover-size")?;
                let (m, r) = run_hybrid(&mut cam, &mapper, input, &name, (hs[0], hs[1]), a.target_id, &cfg)?;
                println!("master (hybrid): handed over at world point ({}, {}, {})", m.x, m.y, m.z);
                print_follow(&r);
                write_report(a, &r)?;
                return follow_outcome(&r);
            }
            o => return Err(Error::input(format!("--master-mode '{o}' must be strict or hybrid"))),
        }
    }
    let init = match a.init.as_deref() {
        Some("sim") => Init::Truth,
        Some(s) => Init::Box(parse_box(s)?),
        None => return Err(Error::input("follow needs --init x,y,w,h (or --init sim with the simulator)")),
    };
    let r = follow(&mut cam, init, &cfg)?;
    print_follow(&r);
    write_report(a, &r)?;
    follow_outcome(&r)
}

/// A follow that did not complete is a failure of the command (after the report).
fn follow_outcome(r: &FollowReport) -> Result<()> {
    match &r.error {
        Some(e) if !r.complete => {
            Err(Error::Camera(format!("follow did not complete ({} frames followed): {e}", r.frames)))
        }
        _ => Ok(()),
    }
}

fn write_report(a: &FollowArgs, r: &FollowReport) -> Result<()> {
    if let Some(p) = &a.json {
        std::fs::write(p, serde_json::to_string_pretty(r).unwrap_or_default()).map_err(|e| Error::io(p, e))?;
    }
    Ok(())
}

fn cmd_presets(a: &PresetsArgs) -> Result<()> {
    let input = PlanInput {
        pan: range(&a.pan, "--pan")?,
        tilt: range(&a.tilt, "--tilt")?,
        hfov1: a.hfov,
        vfov1: a.vfov,
        mags: floats(&a.zooms, 0, "--zooms")?,
        overlap: a.overlap,
        limit: a.limit,
    };
    let p = plan(&input)?;
    println!("{:>6} {:>8} {:>8} {:>6} {:>6} {:>8}", "zoom", "hfov", "vfov", "pan", "tilt", "presets");
    for l in &p.levels {
        println!("{:>6.2} {:>8.2} {:>8.2} {:>6} {:>6} {:>8}", l.mag, l.hfov, l.vfov, l.n_pan, l.n_tilt, l.presets);
    }
    println!("total {} presets, limit {}: {}", p.total, p.limit, if p.fits { "fits" } else { "EXCEEDS the limit" });
    if let Some(png) = &a.png {
        draw_png(&input, &p, png)?;
        println!("layout -> {}", png.display());
    }
    if let Some(j) = &a.json {
        std::fs::write(j, serde_json::to_string_pretty(&p).unwrap_or_default()).map_err(|e| Error::io(j, e))?;
    }
    Ok(())
}

pub fn run(c: &CameraCmd) -> Result<()> {
    match c {
        CameraCmd::CameraSim(a) => cmd_sim(a),
        CameraCmd::Follow(a) => cmd_follow(a),
        CameraCmd::PresetsPlan(a) => cmd_presets(a),
        CameraCmd::Calibrate { cmd } => super::calibrate::run(cmd),
    }
}
