//! The simulated head: position, motion at finite speed, fault-injected moves, presets,
//! and rendering of the view from the world through a pinhole model (a lab world is
//! ray cast in 3D from the head's pose instead).

use crate::camera::geometry::{dir_to_pan_tilt, pixel_to_pan_tilt, rot};
use crate::camera::ptz::PtzPosition;
use crate::error::{Error, Result};
use crate::geometry::BBox;
use crate::image::Frame;
use crate::lab::{PtzMount, Renderer};
use crate::rgbd::Extrinsics;
use crate::sequence::load_image;
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Instant;

use super::config::{Clock, LabScene, SimConfig, World};

#[derive(Clone, Copy, Debug)]
pub(super) enum Motion {
    Idle,
    Continuous { vp: f64, vt: f64 },
    To { pan: f64, tilt: f64 },
}

#[derive(Clone, Copy, Debug)]
pub(super) enum ZMotion {
    Idle,
    Continuous(f64),
    To(f64),
}

pub(super) struct State {
    pub(super) cfg: SimConfig,
    pub(super) pos: PtzPosition,
    pub(super) motion: Motion,
    pub(super) zmotion: ZMotion,
    /// continuous pan/tilt (and zoom) keep going until this time, then stop
    pub(super) stop_at: Option<f64>,
    pub(super) zstop_at: Option<f64>,
    pub(super) t: f64,
    pub(super) ticks: u64,
    pub(super) started: Instant,
    pub(super) rng: ChaCha8Rng,
    pub(super) presets: BTreeMap<String, PtzPosition>,
    pub(super) cache: Option<(usize, Arc<Frame>)>,
    pub(super) nonces: super::nonce::Nonces,
    pub(super) commands: u64,
    pub(super) dropped: u64,
}

pub(super) fn gauss(rng: &mut ChaCha8Rng, sd: f64) -> f64 {
    if sd <= 0.0 {
        return 0.0;
    }
    let u1: f64 = rng.gen_range(1e-12..1.0);
    let u2: f64 = rng.gen();
    sd * (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

pub(super) fn uniform(rng: &mut ChaCha8Rng, r: (f64, f64)) -> f64 {
    if r.1 > r.0 {
        rng.gen_range(r.0..r.1)
    } else {
        r.0
    }
}

impl State {
    pub(super) fn new(cfg: SimConfig) -> State {
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        // two draws kept so that the seeded fault sequence stays what it was; the nonces
        // themselves come from per-process entropy (see `auth::Nonces`)
        let _ = (rng.gen::<u64>(), rng.gen::<u64>());
        let start = cfg.start.unwrap_or_else(|| {
            if let World::Lab(scene) = &cfg.world {
                // aimed at the target child's centroid in the first frame, zoom 1
                let body = &scene.world.bodies(0)[scene.target as usize - 1];
                let (p, t) = dir_to_pan_tilt(&lab_base(&scene.mount, body.centroid()));
                return PtzPosition { pan: p, tilt: t, zoom: 1.0 };
            }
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
            nonces: super::nonce::Nonces::new(),
            commands: 0,
            dropped: 0,
        }
    }

    /// Advances the head to time `t`.
    pub(super) fn advance(&mut self, t: f64) {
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

    pub(super) fn sync_real(&mut self) {
        if self.cfg.clock == Clock::Real {
            let t = self.started.elapsed().as_secs_f64();
            self.advance(t);
        }
    }

    /// Index of the world frame shown now (advancing the step clock).
    pub(super) fn next_image_time(&mut self) -> usize {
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

    pub(super) fn world_frame(&mut self, i: usize) -> Result<Arc<Frame>> {
        if let Some((j, f)) = &self.cache {
            if *j == i {
                return Ok(f.clone());
            }
        }
        let f = match &self.cfg.world {
            World::Still { frame, .. } => frame.clone(),
            World::Sequence { frames, .. } => Arc::new(load_image(&frames[i])?),
            World::Lab(_) => return Err(Error::input("a lab world has no world image: its views are rendered in 3D")),
        };
        self.cache = Some((i, f.clone()));
        Ok(f)
    }

    pub(super) fn clamp_target(&self, pan: f64, tilt: f64) -> (f64, f64) {
        let l = self.cfg.limits;
        (pan.clamp(l.min_pan, l.max_pan), tilt.clamp(l.min_tilt, l.max_tilt))
    }

    pub(super) fn goto(&mut self, pan: f64, tilt: f64) {
        let (ep, et) =
            (gauss(&mut self.rng, self.cfg.faults.offset_deg), gauss(&mut self.rng, self.cfg.faults.offset_deg));
        let (p, t) = self.clamp_target(pan + ep, tilt + et);
        self.motion = Motion::To { pan: p, tilt: t };
        self.stop_at = None;
    }

    pub(super) fn zoom_to(&mut self, z: f64) {
        let e = gauss(&mut self.rng, self.cfg.faults.zoom_error);
        let l = self.cfg.limits;
        self.zmotion = ZMotion::To((z + e).clamp(l.min_zoom, l.max_zoom));
        self.zstop_at = None;
    }

    pub(super) fn stop_delay(&mut self) -> f64 {
        uniform(&mut self.rng, self.cfg.faults.stop_delay)
    }

    /// Renders the view and the projected target box.
    pub(super) fn render(&mut self, i: usize) -> Result<(Frame, Option<BBox>)> {
        if let World::Lab(scene) = &self.cfg.world {
            return Ok(self.render_lab(&scene.clone(), i));
        }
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

    /// The lab room from the head's pose: camera-from-world rotation
    /// `rot(pan, tilt)^T R0` about the mount's centre, the zoom's intrinsics. The truth box
    /// is the projection of the child's body bounds (occluded or not, as a sequence
    /// world's ground truth is), `None` when a corner is behind the camera.
    fn render_lab(&self, scene: &LabScene, i: usize) -> (Frame, Option<BBox>) {
        let (w, h) = self.cfg.out_size();
        let k = self.cfg.intrinsics(self.pos.zoom);
        let e0 = scene.mount.base_from_world;
        let r0 = Matrix3::from_fn(|r, c| e0.r[r][c]);
        let r = rot(self.pos.pan, self.pos.tilt).transpose() * r0;
        let eye = Vector3::from(e0.eye());
        let t = -(r * eye);
        let ext = Extrinsics {
            r: [
                [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
                [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
                [r[(2, 0)], r[(2, 1)], r[(2, 2)]],
            ],
            t: [t.x, t.y, t.z],
        };
        let ki = crate::rgbd::Intrinsics { width: w, height: h, fx: k.fx, fy: k.fy, cx: k.cx, cy: k.cy };
        let bodies = scene.world.bodies(i);
        let out = Renderer::new(&scene.world, ki, ext).render_new(&scene.world, &bodies);
        let target = bodies.iter().find(|b| b.id == scene.target).and_then(|b| {
            let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
            for p in &b.prims {
                for q in [p.a, p.b] {
                    for a in 0..3 {
                        lo[a] = lo[a].min(q[a] - p.r);
                        hi[a] = hi[a].max(q[a] + p.r);
                    }
                }
            }
            let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
            for c in 0..8 {
                let p = [
                    if c & 1 == 0 { lo[0] } else { hi[0] },
                    if c & 2 == 0 { lo[1] } else { hi[1] },
                    if c & 4 == 0 { lo[2] } else { hi[2] },
                ];
                let s = ext.to_sensor(p);
                if s[2] <= 1e-6 {
                    return None;
                }
                let (u, v) = (k.cx + k.fx * s[0] / s[2], k.cy + k.fy * s[1] / s[2]);
                (x0, y0, x1, y1) = (x0.min(u), y0.min(v), x1.max(u), y1.max(v));
            }
            Some(BBox::new(x0 + 1.0, y0 + 1.0, x1 - x0 + 1.0, y1 - y0 + 1.0))
        });
        (Frame::new(w, h, out.rgb), target)
    }

    pub(super) fn truth_headers(&self, i: usize, target: Option<BBox>) -> Vec<(String, String)> {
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
    #[allow(clippy::type_complexity)]
    pub(super) fn image(&mut self) -> Result<(Vec<u8>, Vec<(String, String)>)> {
        let i = self.next_image_time();
        let (f, target) = self.render(i)?;
        let mut buf = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, self.cfg.jpeg_quality)
            .encode(&f.rgb, f.width, f.height, image::ExtendedColorType::Rgb8)
            .map_err(|e| Error::Output(format!("JPEG encoding: {e}")))?;
        Ok((buf, self.truth_headers(i, target)))
    }
}

/// World point `p` in the lab mount's base frame (the camera frame at pan = tilt = 0).
fn lab_base(mount: &PtzMount, p: [f64; 3]) -> Vector3<f64> {
    Vector3::from(mount.base_from_world.to_sensor(p))
}

#[inline]
pub(super) fn sample(f: &Frame, w: i64, h: i64, u: f64, v: f64) -> Option<[u8; 3]> {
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
