//! Simulated PTZ camera served over real HTTP (the VAPIX subset of [`super::vapix`],
//! with Digest or Basic auth). Its "world" is a still image or a tracking sequence
//! played as the wide view (in real time, or one world frame per served image with
//! `Clock::Step`, which makes runs reproducible). The view is rendered from pan/tilt/
//! zoom with a pinhole model (world = the image plane of a camera at pan = tilt = 0 with
//! horizontal FOV `world_hfov`); the head moves at finite speed; faults are injected as
//! configured from a seeded RNG: per-command offset error, variable stop delay after
//! continuous moves, zoom repeatability error, request latency, dropped commands,
//! unanswered requests, truncated images, garbled position replies, a stalling stream.
//! Served images carry `X-Sim-*` headers with the truth (world frame, true position,
//! ground-truth box projected into the view).

use super::{PtzLimits, PtzPosition};
use crate::calibration::{magnification, pixel_to_pan_tilt, rot, Intrinsics};
use crate::error::{Error, Result};
use crate::features::Frame;
use crate::geometry::BBox;
use crate::sequence::{load_image, Sequence};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Faults injected by the simulator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Faults {
    /// std dev of the pan/tilt error of each positioning command, degrees
    pub offset_deg: f64,
    /// uniform range of the delay before a continuous move actually stops, s
    pub stop_delay: (f64, f64),
    /// std dev of the zoom reached by zoom commands, zoom units
    pub zoom_error: f64,
    /// uniform range of the latency added to every request, ms
    pub latency_ms: (f64, f64),
    /// probability that a PTZ command is acknowledged but not executed
    pub drop_prob: f64,
    /// probability that a request is never answered (the connection is held, then closed)
    pub hang_prob: f64,
    /// probability that an image reply is cut short
    pub truncate_prob: f64,
    /// `query=position` answers garbage
    pub garble_position: bool,
    /// the MJPEG stream stops sending (connection kept open) after this many frames
    pub stream_stall_after: Option<usize>,
}

impl Faults {
    pub fn none() -> Faults {
        Faults {
            offset_deg: 0.0,
            stop_delay: (0.0, 0.0),
            zoom_error: 0.0,
            latency_ms: (0.0, 0.0),
            drop_prob: 0.0,
            hang_prob: 0.0,
            truncate_prob: 0.0,
            garble_position: false,
            stream_stall_after: None,
        }
    }
    /// The default fault setting: modest errors of the kinds the original work measured.
    pub fn default_faults() -> Faults {
        Faults {
            offset_deg: 0.2,
            stop_delay: (0.05, 0.25),
            zoom_error: 40.0,
            latency_ms: (1.0, 6.0),
            drop_prob: 0.02,
            ..Faults::none()
        }
    }
    pub fn heavy() -> Faults {
        Faults {
            offset_deg: 0.6,
            stop_delay: (0.1, 0.5),
            zoom_error: 150.0,
            latency_ms: (5.0, 20.0),
            drop_prob: 0.08,
            ..Faults::none()
        }
    }
    pub fn by_name(s: &str) -> Result<Faults> {
        match s {
            "none" => Ok(Faults::none()),
            "default" => Ok(Faults::default_faults()),
            "heavy" => Ok(Faults::heavy()),
            _ => Err(Error::input(format!("unknown fault setting '{s}' (none, default, heavy)"))),
        }
    }
}

/// How simulated time advances.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Clock {
    /// wall-clock time
    Real,
    /// each served image advances time by one world frame (1/fps): reproducible
    Step,
}

/// What the camera looks at.
#[derive(Clone)]
pub enum World {
    Still { frame: Arc<Frame>, target: Option<BBox> },
    Sequence { frames: Vec<PathBuf>, gt: Option<Vec<Option<BBox>>>, width: u32, height: u32 },
}

impl World {
    /// A still image or an image-folder sequence (OTB folder or folder of frames).
    pub fn open(p: &Path) -> Result<World> {
        if p.is_file() {
            let f = load_image(p)?;
            return Ok(World::Still { frame: Arc::new(f), target: None });
        }
        let seq = Sequence::open(p)?;
        let frames = match seq.source {
            crate::sequence::FrameSource::Images(v) => v,
            _ => return Err(Error::file(p, None, "the simulator plays image sequences only")),
        };
        if frames.is_empty() {
            return Err(Error::file(p, None, "sequence has no frames"));
        }
        let f0 = load_image(&frames[0])?;
        Ok(World::Sequence { frames, gt: seq.ground_truth, width: f0.width, height: f0.height })
    }
    pub fn size(&self) -> (u32, u32) {
        match self {
            World::Still { frame, .. } => (frame.width, frame.height),
            World::Sequence { width, height, .. } => (*width, *height),
        }
    }
    pub fn len(&self) -> usize {
        match self {
            World::Still { .. } => 1,
            World::Sequence { frames, .. } => frames.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        false
    }
    fn target(&self, i: usize) -> Option<BBox> {
        match self {
            World::Still { target, .. } => *target,
            World::Sequence { gt, .. } => gt.as_ref().and_then(|g| g.get(i).copied().flatten()),
        }
    }
}

/// Simulator settings.
#[derive(Clone)]
pub struct SimConfig {
    pub world: World,
    /// output image size (default: the world's)
    pub out_size: Option<(u32, u32)>,
    /// horizontal FOV of the world image, degrees
    pub world_hfov: f64,
    /// horizontal FOV of the camera at zoom 1, degrees
    pub hfov1: f64,
    /// magnification at zoom 9999 (linear zoom law, see `calibration::magnification`)
    pub max_mag: f64,
    /// pan/tilt speed at VAPIX speed 100 and of positioning moves, degrees/s
    pub max_speed: f64,
    /// zoom speed, zoom units/s
    pub zoom_speed: f64,
    pub fps: f64,
    pub clock: Clock,
    pub faults: Faults,
    pub seed: u64,
    /// user and password; `None` = no authentication
    pub auth: Option<(String, String)>,
    /// offer Basic instead of Digest
    pub basic_auth: bool,
    /// start position; `None` = aim at the first ground-truth box, zoom 1
    pub start: Option<PtzPosition>,
    pub limits: PtzLimits,
    pub max_presets: usize,
    pub jpeg_quality: u8,
}

impl SimConfig {
    pub fn new(world: World) -> SimConfig {
        SimConfig {
            world,
            out_size: None,
            world_hfov: 60.0,
            hfov1: 60.0,
            max_mag: 10.0,
            max_speed: 40.0,
            zoom_speed: 4000.0,
            fps: 30.0,
            clock: Clock::Step,
            faults: Faults::default_faults(),
            seed: 1,
            auth: None,
            basic_auth: false,
            start: None,
            limits: PtzLimits {
                min_pan: -170.0,
                max_pan: 170.0,
                min_tilt: -90.0,
                max_tilt: 30.0,
                min_zoom: 1.0,
                max_zoom: 9999.0,
            },
            max_presets: 256,
            jpeg_quality: 90,
        }
    }
    pub fn out_size(&self) -> (u32, u32) {
        self.out_size.unwrap_or_else(|| self.world.size())
    }
    /// The camera's intrinsics at `zoom`.
    pub fn intrinsics(&self, zoom: f64) -> Intrinsics {
        let (w, h) = self.out_size();
        let k = Intrinsics::from_hfov(self.hfov1, w, h);
        let m = magnification(zoom, self.max_mag);
        Intrinsics { fx: k.fx * m, fy: k.fy * m, ..k }
    }
    fn world_k(&self) -> Intrinsics {
        let (w, h) = self.world.size();
        Intrinsics::from_hfov(self.world_hfov, w, h)
    }
}

#[derive(Clone, Copy, Debug)]
enum Motion {
    Idle,
    Continuous { vp: f64, vt: f64 },
    To { pan: f64, tilt: f64 },
}

#[derive(Clone, Copy, Debug)]
enum ZMotion {
    Idle,
    Continuous(f64),
    To(f64),
}

struct State {
    cfg: SimConfig,
    pos: PtzPosition,
    motion: Motion,
    zmotion: ZMotion,
    /// continuous pan/tilt (and zoom) keep going until this time, then stop
    stop_at: Option<f64>,
    zstop_at: Option<f64>,
    t: f64,
    ticks: u64,
    started: Instant,
    rng: ChaCha8Rng,
    presets: BTreeMap<String, PtzPosition>,
    cache: Option<(usize, Arc<Frame>)>,
    nonce: String,
    commands: u64,
    dropped: u64,
}

fn gauss(rng: &mut ChaCha8Rng, sd: f64) -> f64 {
    if sd <= 0.0 {
        return 0.0;
    }
    let u1: f64 = rng.gen_range(1e-12..1.0);
    let u2: f64 = rng.gen();
    sd * (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

fn uniform(rng: &mut ChaCha8Rng, r: (f64, f64)) -> f64 {
    if r.1 > r.0 {
        rng.gen_range(r.0..r.1)
    } else {
        r.0
    }
}

impl State {
    fn new(cfg: SimConfig) -> State {
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let nonce = format!("{:016x}{:016x}", rng.gen::<u64>(), rng.gen::<u64>());
        let start = cfg.start.unwrap_or_else(|| {
            let wk = cfg.world_k();
            match cfg.world.target(0) {
                Some(b) => {
                    let (cx, cy) = b.centre();
                    let (p, t) = pixel_to_pan_tilt(&wk, 0.0, 0.0, cx - 1.0, cy - 1.0);
                    PtzPosition { pan: p, tilt: t, zoom: 1.0 }
                }
                None => PtzPosition { pan: 0.0, tilt: 0.0, zoom: 1.0 },
            }
        });
        State {
            cfg,
            pos: start,
            motion: Motion::Idle,
            zmotion: ZMotion::Idle,
            stop_at: None,
            zstop_at: None,
            t: 0.0,
            ticks: 0,
            started: Instant::now(),
            rng,
            presets: BTreeMap::new(),
            cache: None,
            nonce,
            commands: 0,
            dropped: 0,
        }
    }

    /// Advances the head to time `t`.
    fn advance(&mut self, t: f64) {
        let mut now = self.t;
        loop {
            if self.stop_at.is_some_and(|s| s <= now) {
                self.stop_at = None;
                self.motion = Motion::Idle;
            }
            if self.zstop_at.is_some_and(|s| s <= now) {
                self.zstop_at = None;
                self.zmotion = ZMotion::Idle;
            }
            if now >= t {
                break;
            }
            // split at pending stops
            let mut end = t;
            if let Some(s) = self.stop_at {
                if s > now && s < end {
                    end = s;
                }
            }
            if let Some(s) = self.zstop_at {
                if s > now && s < end {
                    end = s;
                }
            }
            let dt = end - now;
            let l = self.cfg.limits;
            match self.motion {
                Motion::Idle => {}
                Motion::Continuous { vp, vt } => {
                    self.pos.pan = (self.pos.pan + vp * dt).clamp(l.min_pan, l.max_pan);
                    self.pos.tilt = (self.pos.tilt + vt * dt).clamp(l.min_tilt, l.max_tilt);
                }
                Motion::To { pan, tilt } => {
                    let step = self.cfg.max_speed * dt;
                    let mv = |a: f64, b: f64| if (b - a).abs() <= step { b } else { a + step * (b - a).signum() };
                    self.pos.pan = mv(self.pos.pan, pan);
                    self.pos.tilt = mv(self.pos.tilt, tilt);
                    if self.pos.pan == pan && self.pos.tilt == tilt {
                        self.motion = Motion::Idle;
                    }
                }
            }
            match self.zmotion {
                ZMotion::Idle => {}
                ZMotion::Continuous(v) => self.pos.zoom = (self.pos.zoom + v * dt).clamp(l.min_zoom, l.max_zoom),
                ZMotion::To(z) => {
                    let step = self.cfg.zoom_speed * dt;
                    let a = self.pos.zoom;
                    self.pos.zoom = if (z - a).abs() <= step { z } else { a + step * (z - a).signum() };
                    if self.pos.zoom == z {
                        self.zmotion = ZMotion::Idle;
                    }
                }
            }
            now = end;
        }
        self.t = self.t.max(t);
    }

    fn sync_real(&mut self) {
        if self.cfg.clock == Clock::Real {
            let t = self.started.elapsed().as_secs_f64();
            self.advance(t);
        }
    }

    /// Index of the world frame shown now (advancing the step clock).
    fn next_image_time(&mut self) -> usize {
        match self.cfg.clock {
            Clock::Step => {
                if self.ticks > 0 {
                    let t = self.ticks as f64 / self.cfg.fps;
                    self.advance(t);
                }
                self.ticks += 1;
                ((self.ticks - 1) as usize).min(self.cfg.world.len() - 1)
            }
            Clock::Real => {
                self.sync_real();
                ((self.t * self.cfg.fps).floor() as usize).min(self.cfg.world.len() - 1)
            }
        }
    }

    fn world_frame(&mut self, i: usize) -> Result<Arc<Frame>> {
        if let Some((j, f)) = &self.cache {
            if *j == i {
                return Ok(f.clone());
            }
        }
        let f = match &self.cfg.world {
            World::Still { frame, .. } => frame.clone(),
            World::Sequence { frames, .. } => Arc::new(load_image(&frames[i])?),
        };
        self.cache = Some((i, f.clone()));
        Ok(f)
    }

    fn clamp_target(&self, pan: f64, tilt: f64) -> (f64, f64) {
        let l = self.cfg.limits;
        (pan.clamp(l.min_pan, l.max_pan), tilt.clamp(l.min_tilt, l.max_tilt))
    }

    fn goto(&mut self, pan: f64, tilt: f64) {
        let (ep, et) =
            (gauss(&mut self.rng, self.cfg.faults.offset_deg), gauss(&mut self.rng, self.cfg.faults.offset_deg));
        let (p, t) = self.clamp_target(pan + ep, tilt + et);
        self.motion = Motion::To { pan: p, tilt: t };
        self.stop_at = None;
    }

    fn zoom_to(&mut self, z: f64) {
        let e = gauss(&mut self.rng, self.cfg.faults.zoom_error);
        let l = self.cfg.limits;
        self.zmotion = ZMotion::To((z + e).clamp(l.min_zoom, l.max_zoom));
        self.zstop_at = None;
    }

    fn stop_delay(&mut self) -> f64 {
        uniform(&mut self.rng, self.cfg.faults.stop_delay)
    }

    /// Renders the view and the projected target box.
    fn render(&mut self, i: usize) -> Result<(Frame, Option<BBox>)> {
        let wf = self.world_frame(i)?;
        let (w, h) = self.cfg.out_size();
        let k = self.cfg.intrinsics(self.pos.zoom);
        let wk = self.cfg.world_k();
        let r = rot(self.pos.pan, self.pos.tilt);
        let mut rgb = vec![0u8; w as usize * h as usize * 3];
        let (ww, wh) = (wf.width as i64, wf.height as i64);
        let b = r * Vector3::new(1.0 / k.fx, 0.0, 0.0);
        for y in 0..h {
            let a = r * Vector3::new(-k.cx / k.fx, (y as f64 - k.cy) / k.fy, 1.0);
            for x in 0..w {
                let d = a + b * x as f64;
                let o = (y as usize * w as usize + x as usize) * 3;
                let px = if d.z > 1e-9 {
                    let u = wk.cx + wk.fx * d.x / d.z;
                    let v = wk.cy + wk.fy * d.y / d.z;
                    sample(&wf, ww, wh, u, v)
                } else {
                    None
                };
                let c = px.unwrap_or([96, 96, 96]);
                rgb[o..o + 3].copy_from_slice(&c);
            }
        }
        let target = self.cfg.world.target(i).and_then(|bb| {
            let rt = r.transpose();
            let corners = [
                (bb.x - 1.0, bb.y - 1.0),
                (bb.x + bb.w - 2.0, bb.y - 1.0),
                (bb.x - 1.0, bb.y + bb.h - 2.0),
                (bb.x + bb.w - 2.0, bb.y + bb.h - 2.0),
            ];
            let mut xs = Vec::new();
            let mut ys = Vec::new();
            for (u, v) in corners {
                let p = k.project(&(rt * wk.ray(u, v)))?;
                xs.push(p.0);
                ys.push(p.1);
            }
            let (x0, x1) = (
                xs.iter().cloned().fold(f64::INFINITY, f64::min),
                xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
            );
            let (y0, y1) = (
                ys.iter().cloned().fold(f64::INFINITY, f64::min),
                ys.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
            );
            Some(BBox::new(x0 + 1.0, y0 + 1.0, x1 - x0 + 1.0, y1 - y0 + 1.0))
        });
        Ok((Frame::new(w, h, rgb), target))
    }

    fn truth_headers(&self, i: usize, target: Option<BBox>) -> Vec<(String, String)> {
        let mut v = vec![
            ("X-Sim-Frame".to_string(), i.to_string()),
            (
                "X-Sim-Last".to_string(),
                if i + 1 >= self.cfg.world.len() && self.cfg.world.len() > 1 { "1".into() } else { "0".into() },
            ),
            ("X-Sim-Position".to_string(), format!("{:.5},{:.5},{:.3}", self.pos.pan, self.pos.tilt, self.pos.zoom)),
        ];
        if let Some(b) = target {
            v.push(("X-Sim-Target".to_string(), format!("{:.3},{:.3},{:.3},{:.3}", b.x, b.y, b.w, b.h)));
        }
        v
    }

    /// Renders the next image as JPEG with its truth headers.
    fn image(&mut self) -> Result<(Vec<u8>, Vec<(String, String)>)> {
        let i = self.next_image_time();
        let (f, target) = self.render(i)?;
        let mut buf = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, self.cfg.jpeg_quality)
            .encode(&f.rgb, f.width, f.height, image::ExtendedColorType::Rgb8)
            .map_err(|e| Error::Other(format!("JPEG encoding: {e}")))?;
        Ok((buf, self.truth_headers(i, target)))
    }
}

#[inline]
fn sample(f: &Frame, w: i64, h: i64, u: f64, v: f64) -> Option<[u8; 3]> {
    if !(u > -0.5 && v > -0.5 && u < w as f64 - 0.5 && v < h as f64 - 0.5) {
        return None;
    }
    let u = u.clamp(0.0, (w - 1) as f64);
    let v = v.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (u.floor() as i64, v.floor() as i64);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (u - x0 as f64, v - y0 as f64);
    let p = |x: i64, y: i64| f.pixel(x as u32, y as u32);
    let (a, b, c, d) = (p(x0, y0), p(x1, y0), p(x0, y1), p(x1, y1));
    let mut o = [0u8; 3];
    for ch in 0..3 {
        let top = a[ch] as f64 * (1.0 - fx) + b[ch] as f64 * fx;
        let bot = c[ch] as f64 * (1.0 - fx) + d[ch] as f64 * fx;
        o[ch] = (top * (1.0 - fy) + bot * fy).round() as u8;
    }
    Some(o)
}

/// A running simulator; stops when dropped.
pub struct SimHandle {
    server: Arc<tiny_http::Server>,
    state: Arc<Mutex<State>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    addr: std::net::SocketAddr,
}

impl SimHandle {
    pub fn addr(&self) -> std::net::SocketAddr {
        self.addr
    }
    /// `http://ADDR` (no credentials).
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }
    /// True head position now.
    pub fn true_position(&self) -> PtzPosition {
        let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        s.sync_real();
        s.pos
    }
    /// (commands received, commands dropped by fault injection)
    pub fn command_counts(&self) -> (u64, u64) {
        let s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        (s.commands, s.dropped)
    }
    /// Changes the faults of the running simulator.
    pub fn set_faults(&self, f: Faults) {
        self.state.lock().unwrap_or_else(|e| e.into_inner()).cfg.faults = f;
    }
    /// Serves until the process ends.
    pub fn wait(mut self) {
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for SimHandle {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        self.server.unblock();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Starts the simulator on `listen` (port 0 = ephemeral).
pub fn start(cfg: SimConfig, listen: &str) -> Result<SimHandle> {
    if !(cfg.fps > 0.0)
        || !(cfg.hfov1 > 0.0 && cfg.hfov1 < 179.0)
        || !(cfg.world_hfov > 0.0 && cfg.world_hfov < 179.0)
        || !(cfg.max_mag >= 1.0)
        || !(cfg.max_speed > 0.0)
    {
        return Err(Error::input(
            "simulator: fps, FOVs (0..179), max magnification (>= 1) and speed (> 0) must be valid",
        ));
    }
    let server =
        tiny_http::Server::http(listen).map_err(|e| Error::input(format!("cannot listen on {listen}: {e}")))?;
    let addr = server.server_addr().to_ip().ok_or_else(|| Error::input(format!("{listen} is not an IP address")))?;
    let server = Arc::new(server);
    let state = Arc::new(Mutex::new(State::new(cfg)));
    let stop = Arc::new(AtomicBool::new(false));
    let (srv, st, sp) = (server.clone(), state.clone(), stop.clone());
    let thread = std::thread::spawn(move || {
        for req in srv.incoming_requests() {
            if sp.load(Ordering::SeqCst) {
                break;
            }
            let (st, sp) = (st.clone(), sp.clone());
            std::thread::spawn(move || handle(req, st, sp));
        }
    });
    Ok(SimHandle { server, state, stop, thread: Some(thread), addr })
}

fn text(code: u16, body: &str) -> tiny_http::Response<std::io::Cursor<Vec<u8>>> {
    tiny_http::Response::from_string(body).with_status_code(code).with_header(header("Content-Type", "text/plain"))
}

fn header(k: &str, v: &str) -> tiny_http::Header {
    tiny_http::Header::from_bytes(k.as_bytes(), v.as_bytes()).expect("valid header")
}

fn lock(st: &Arc<Mutex<State>>) -> std::sync::MutexGuard<'_, State> {
    st.lock().unwrap_or_else(|e| e.into_inner())
}

fn authorised(
    req: &tiny_http::Request,
    s: &State,
) -> std::result::Result<(), tiny_http::Response<std::io::Cursor<Vec<u8>>>> {
    let Some((user, pass)) = s.cfg.auth.clone() else { return Ok(()) };
    let realm = "AXIS_SIM";
    let challenge = if s.cfg.basic_auth {
        format!("Basic realm=\"{realm}\"")
    } else {
        format!("Digest realm=\"{realm}\", nonce=\"{}\", qop=\"auth\", algorithm=MD5", s.nonce)
    };
    let deny = || Err(text(401, "Unauthorized").with_header(header("WWW-Authenticate", &challenge)));
    let Some(h) = req.headers().iter().find(|h| h.field.equiv("Authorization")) else { return deny() };
    let v = h.value.as_str();
    let (scheme, params) = v.split_once(' ').unwrap_or((v, ""));
    if s.cfg.basic_auth {
        if scheme.eq_ignore_ascii_case("basic") && params.trim() == basic_token(&user, &pass) {
            return Ok(());
        }
        return deny();
    }
    if !scheme.eq_ignore_ascii_case("digest") {
        return deny();
    }
    let p = super::vapix::parse_auth_params(params);
    let get = |k: &str| p.get(k).map(String::as_str).unwrap_or("");
    if get("username") != user || get("realm") != realm || get("nonce") != s.nonce || get("uri") != req.url() {
        return deny();
    }
    let qop = p.get("qop").map(String::as_str);
    let expect = super::vapix::digest_response(
        &user,
        realm,
        &pass,
        req.method().as_str(),
        req.url(),
        &s.nonce,
        get("nc"),
        get("cnonce"),
        qop,
    );
    if get("response") == expect {
        Ok(())
    } else {
        deny()
    }
}

fn basic_token(u: &str, p: &str) -> String {
    // same encoding the client uses
    super::vapix::base64(format!("{u}:{p}").as_bytes())
}

fn handle(req: tiny_http::Request, st: Arc<Mutex<State>>, stop: Arc<AtomicBool>) {
    let (latency, hang, path, query) = {
        let mut s = lock(&st);
        let f = s.cfg.faults.clone();
        let lat = uniform(&mut s.rng, f.latency_ms);
        let hang = f.hang_prob > 0.0 && s.rng.gen_bool(f.hang_prob.min(1.0));
        let url = req.url().to_string();
        let (path, query) =
            url.split_once('?').map(|(a, b)| (a.to_string(), b.to_string())).unwrap_or((url.clone(), String::new()));
        if let Err(resp) = authorised(&req, &s) {
            drop(s);
            let _ = req.respond(resp);
            return;
        }
        (lat, hang, path, query)
    };
    if hang {
        // hold the connection without answering, then close it
        let until = Instant::now() + Duration::from_secs(10);
        while Instant::now() < until && !stop.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(50));
        }
        return;
    }
    if latency > 0.0 {
        std::thread::sleep(Duration::from_secs_f64(latency / 1e3));
    }
    let params: Vec<(String, String)> = query
        .split('&')
        .filter(|s| !s.is_empty())
        .map(|kv| {
            let (k, v) = kv.split_once('=').unwrap_or((kv, ""));
            (k.to_ascii_lowercase(), v.to_string())
        })
        .collect();
    match path.as_str() {
        "/axis-cgi/com/ptz.cgi" => {
            let r = ptz(&st, &params);
            let _ = match r {
                Ok(Some(body)) => req.respond(text(200, &body)),
                Ok(None) => req.respond(tiny_http::Response::empty(204)),
                Err((code, msg)) => req.respond(text(code, &format!("Error: {msg}\n"))),
            };
        }
        "/axis-cgi/jpg/image.cgi" => {
            let r = {
                let mut s = lock(&st);
                let trunc = s.cfg.faults.truncate_prob > 0.0 && {
                    let p = s.cfg.faults.truncate_prob.min(1.0);
                    s.rng.gen_bool(p)
                };
                s.image().map(|x| (x, trunc))
            };
            match r {
                Ok(((jpeg, hs), trunc)) => {
                    let n = jpeg.len();
                    // a truncated reply: half the bytes, then the connection breaks
                    let body: Box<dyn Read + Send> = if trunc {
                        Box::new(std::io::Cursor::new(jpeg[..n / 2].to_vec()).chain(Broken))
                    } else {
                        Box::new(std::io::Cursor::new(jpeg))
                    };
                    let mut resp = tiny_http::Response::new(
                        tiny_http::StatusCode(200),
                        vec![header("Content-Type", "image/jpeg")],
                        body,
                        Some(n),
                        None,
                    );
                    for (k, v) in hs {
                        resp.add_header(header(&k, &v));
                    }
                    let _ = req.respond(resp);
                }
                Err(e) => {
                    let _ = req.respond(text(500, &format!("Error: {e}\n")));
                }
            }
        }
        "/axis-cgi/mjpg/video.cgi" => {
            let (stall, real, fps) = {
                let s = lock(&st);
                (s.cfg.faults.stream_stall_after, s.cfg.clock == Clock::Real, s.cfg.fps)
            };
            let reader = MjpegReader {
                st: st.clone(),
                stop: stop.clone(),
                buf: Vec::new(),
                pos: 0,
                sent: 0,
                stall,
                real,
                period: 1.0 / fps,
                last: None,
                ended: false,
            };
            let resp = tiny_http::Response::new(
                tiny_http::StatusCode(200),
                vec![header("Content-Type", "multipart/x-mixed-replace; boundary=simboundary")],
                reader,
                None,
                None,
            );
            let _ = req.respond(resp);
        }
        _ => {
            let _ = req.respond(text(404, "Not Found\n"));
        }
    }
}

type Fail = (u16, String);

struct Broken;

impl Read for Broken {
    fn read(&mut self, _: &mut [u8]) -> std::io::Result<usize> {
        Err(std::io::Error::new(std::io::ErrorKind::ConnectionAborted, "simulated truncation"))
    }
}

fn num(v: &str, k: &str) -> std::result::Result<f64, Fail> {
    v.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| (400, format!("bad value '{v}' for {k}")))
}

fn pair(v: &str, k: &str) -> std::result::Result<(f64, f64), Fail> {
    let (a, b) = v.split_once(',').ok_or_else(|| (400, format!("{k} needs two values")))?;
    Ok((num(a, k)?, num(b, k)?))
}

fn ptz(st: &Arc<Mutex<State>>, params: &[(String, String)]) -> std::result::Result<Option<String>, Fail> {
    let mut s = lock(st);
    s.sync_real();
    let get = |k: &str| params.iter().find(|(a, _)| a == k).map(|(_, v)| v.as_str());
    if let Some(q) = get("query") {
        return match q {
            "position" => {
                if s.cfg.faults.garble_position {
                    Ok(Some("pan=1x.5\ntilt=\u{1}\n".into()))
                } else {
                    Ok(Some(format!(
                        "pan={:.4}\ntilt={:.4}\nzoom={:.0}\niris=1000\nfocus=5000\nautofocus=on\n",
                        s.pos.pan, s.pos.tilt, s.pos.zoom
                    )))
                }
            }
            "limits" => {
                let l = s.cfg.limits;
                Ok(Some(format!("MinPan={}\nMaxPan={}\nMinTilt={}\nMaxTilt={}\nMinZoom={}\nMaxZoom={}\nMinFieldAngle={:.1}\nMaxFieldAngle={:.1}\n", l.min_pan, l.max_pan, l.min_tilt, l.max_tilt, l.min_zoom, l.max_zoom, s.cfg.hfov1 / s.cfg.max_mag, s.cfg.hfov1)))
            }
            "presetposall" => {
                let mut out = String::from("Preset Positions for camera 1\n");
                for (i, n) in s.presets.keys().enumerate() {
                    out.push_str(&format!("presetposno{}={n}\n", i + 1));
                }
                Ok(Some(out))
            }
            other => Err((400, format!("unknown query '{other}'"))),
        };
    }
    const KNOWN: [&str; 17] = [
        "camera",
        "pan",
        "tilt",
        "zoom",
        "rpan",
        "rtilt",
        "rzoom",
        "continuouspantiltmove",
        "continuouszoommove",
        "move",
        "center",
        "areazoom",
        "imagewidth",
        "imageheight",
        "gotoserverpresetname",
        "setserverpresetname",
        "removeserverpresetname",
    ];
    if let Some((k, _)) = params.iter().find(|(k, _)| !KNOWN.contains(&k.as_str())) {
        return Err((400, format!("unknown parameter '{k}'")));
    }
    // validate everything before acting
    let (ow, oh) = s.cfg.out_size();
    let iw = get("imagewidth").map(|v| num(v, "imagewidth")).transpose()?.unwrap_or(ow as f64);
    let ih = get("imageheight").map(|v| num(v, "imageheight")).transpose()?.unwrap_or(oh as f64);
    let absp = get("pan").map(|v| num(v, "pan")).transpose()?;
    let abst = get("tilt").map(|v| num(v, "tilt")).transpose()?;
    let absz = get("zoom").map(|v| num(v, "zoom")).transpose()?;
    let rp = get("rpan").map(|v| num(v, "rpan")).transpose()?;
    let rt = get("rtilt").map(|v| num(v, "rtilt")).transpose()?;
    let rz = get("rzoom").map(|v| num(v, "rzoom")).transpose()?;
    let cpt = get("continuouspantiltmove").map(|v| pair(v, "continuouspantiltmove")).transpose()?;
    let cz = get("continuouszoommove").map(|v| num(v, "continuouszoommove")).transpose()?;
    let centre = get("center").map(|v| pair(v, "center")).transpose()?;
    let area = get("areazoom")
        .map(|v| {
            let p: Vec<&str> = v.split(',').collect();
            if p.len() != 3 {
                return Err((400, "areazoom needs x,y,z".to_string()));
            }
            Ok((num(p[0], "areazoom")?, num(p[1], "areazoom")?, num(p[2], "areazoom")?))
        })
        .transpose()?;
    let mv = get("move");
    s.commands += 1;
    let drop_p = s.cfg.faults.drop_prob;
    if drop_p > 0.0 && s.rng.gen_bool(drop_p.min(1.0)) {
        s.dropped += 1;
        return Ok(None);
    }
    let pos = s.pos;
    let max = s.cfg.max_speed;
    if let Some(n) = get("setserverpresetname") {
        if !s.presets.contains_key(n) && s.presets.len() >= s.cfg.max_presets {
            return Err((400, format!("preset limit of {} reached", s.cfg.max_presets)));
        }
        s.presets.insert(n.to_string(), pos);
    }
    if let Some(n) = get("removeserverpresetname") {
        if s.presets.remove(n).is_none() {
            return Err((400, format!("no preset named '{n}'")));
        }
    }
    if let Some(n) = get("gotoserverpresetname") {
        let p = *s.presets.get(n).ok_or_else(|| (400, format!("no preset named '{n}'")))?;
        s.goto(p.pan, p.tilt);
        s.zoom_to(p.zoom);
    }
    if absp.is_some() || abst.is_some() || rp.is_some() || rt.is_some() {
        let p = absp.unwrap_or(pos.pan) + rp.unwrap_or(0.0);
        let t = abst.unwrap_or(pos.tilt) + rt.unwrap_or(0.0);
        s.goto(p, t);
    }
    if absz.is_some() || rz.is_some() {
        let z = absz.unwrap_or(pos.zoom) + rz.unwrap_or(0.0);
        s.zoom_to(z);
    }
    if let Some((vp, vt)) = cpt {
        let (vp, vt) = (vp.clamp(-100.0, 100.0) / 100.0 * max, vt.clamp(-100.0, 100.0) / 100.0 * max);
        if vp == 0.0 && vt == 0.0 {
            if matches!(s.motion, Motion::Continuous { .. }) && s.stop_at.is_none() {
                let d = s.stop_delay();
                s.stop_at = Some(s.t + d);
            }
        } else {
            s.motion = Motion::Continuous { vp, vt };
            s.stop_at = None;
        }
    }
    if let Some(v) = cz {
        let v = v.clamp(-100.0, 100.0) / 100.0 * s.cfg.zoom_speed;
        if v == 0.0 {
            if matches!(s.zmotion, ZMotion::Continuous(_)) && s.zstop_at.is_none() {
                let d = s.stop_delay();
                s.zstop_at = Some(s.t + d);
            }
        } else {
            s.zmotion = ZMotion::Continuous(v);
            s.zstop_at = None;
        }
    }
    let k = s.cfg.intrinsics(pos.zoom);
    let to_out = |x: f64, y: f64| (x * ow as f64 / iw.max(1.0), y * oh as f64 / ih.max(1.0));
    if let Some((x, y)) = centre {
        let (x, y) = to_out(x, y);
        let (p, t) = pixel_to_pan_tilt(&k, pos.pan, pos.tilt, x, y);
        s.goto(p, t);
    }
    if let Some((x, y, z)) = area {
        let (x, y) = to_out(x, y);
        let (p, t) = pixel_to_pan_tilt(&k, pos.pan, pos.tilt, x, y);
        s.goto(p, t);
        let m = magnification(pos.zoom, s.cfg.max_mag) * (z / 100.0).max(0.01);
        let zu = 1.0 + (m - 1.0) / (s.cfg.max_mag - 1.0).max(1e-9) * 9998.0;
        s.zoom_to(zu);
    }
    if let Some(m) = mv {
        let hf = s.cfg.hfov1 / magnification(pos.zoom, s.cfg.max_mag) / 4.0;
        let (dp, dt) = match m {
            "home" => {
                s.goto(0.0, 0.0);
                s.zoom_to(1.0);
                (0.0, 0.0)
            }
            "stop" => {
                s.motion = Motion::Idle;
                s.zmotion = ZMotion::Idle;
                (0.0, 0.0)
            }
            "up" => (0.0, hf),
            "down" => (0.0, -hf),
            "left" => (-hf, 0.0),
            "right" => (hf, 0.0),
            "upleft" => (-hf, hf),
            "upright" => (hf, hf),
            "downleft" => (-hf, -hf),
            "downright" => (hf, -hf),
            o => return Err((400, format!("unknown move '{o}'"))),
        };
        if dp != 0.0 || dt != 0.0 {
            s.goto(pos.pan + dp, pos.tilt + dt);
        }
    }
    Ok(None)
}

/// The body of an MJPEG stream, produced as it is read.
struct MjpegReader {
    st: Arc<Mutex<State>>,
    stop: Arc<AtomicBool>,
    buf: Vec<u8>,
    pos: usize,
    sent: usize,
    stall: Option<usize>,
    real: bool,
    period: f64,
    last: Option<Instant>,
    ended: bool,
}

impl Read for MjpegReader {
    fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
        if self.pos >= self.buf.len() {
            if self.ended || self.stop.load(Ordering::SeqCst) {
                return Ok(0);
            }
            if self.stall.is_some_and(|n| self.sent >= n) {
                // stop sending but keep the connection open for a while
                let until = Instant::now() + Duration::from_secs(20);
                while Instant::now() < until && !self.stop.load(Ordering::SeqCst) {
                    std::thread::sleep(Duration::from_millis(50));
                }
                return Ok(0);
            }
            if self.real {
                if let Some(l) = self.last {
                    let wait = self.period - l.elapsed().as_secs_f64();
                    if wait > 0.0 {
                        std::thread::sleep(Duration::from_secs_f64(wait));
                    }
                }
                self.last = Some(Instant::now());
            }
            let (jpeg, hs, last) = {
                let mut s = lock(&self.st);
                let (j, h) = s.image().map_err(|e| std::io::Error::other(e.to_string()))?;
                let last = h.iter().any(|(k, v)| k == "X-Sim-Last" && v == "1") && !self.real;
                (j, h, last)
            };
            let mut part =
                format!("--simboundary\r\nContent-Type: image/jpeg\r\nContent-Length: {}\r\n", jpeg.len()).into_bytes();
            for (k, v) in hs {
                part.extend_from_slice(format!("{k}: {v}\r\n").as_bytes());
            }
            part.extend_from_slice(b"\r\n");
            part.extend_from_slice(&jpeg);
            part.extend_from_slice(b"\r\n");
            if last {
                part.extend_from_slice(b"--simboundary--\r\n");
                self.ended = true;
            }
            self.buf = part;
            self.pos = 0;
            self.sent += 1;
        }
        let n = out.len().min(self.buf.len() - self.pos);
        out[..n].copy_from_slice(&self.buf[self.pos..self.pos + n]);
        self.pos += n;
        Ok(n)
    }
}
