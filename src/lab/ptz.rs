//! Where the PTZ camera hangs in the lab school, and the landmarks a researcher would
//! click in its zoom-1 view to calibrate it against the room (`calibrate pose`).
//!
//! The mount is the head's base frame: the pose of the camera at pan = tilt = 0, written
//! as `ptz.json` beside the RGB-D sensors' `calib.json`. The PTZ simulator renders the
//! room through it (the truth); the follow loop never reads it, it uses the pose a DLT on
//! `ptz_markers.csv` finds. The markers are the room's and the furniture's corners that
//! the zoom-1 view shows unoccluded, with their pixels perturbed as a click is
//! (Gaussian, [`CLICK_SIGMA_PX`]), so a calibrated pose carries a realistic error.

use serde::{Deserialize, Serialize};

use super::render::Renderer;
use super::world::World;
use super::{mix64, norm, sub, V3};
use crate::error::{Error, Result};
use crate::rgbd::{Extrinsics, Intrinsics};

/// Standard deviation of a clicked marker's pixel, px.
pub const CLICK_SIGMA_PX: f64 = 0.5;

/// The PTZ camera's mount: its image size, zoom-1 horizontal field of view, and the
/// world-to-base pose (the camera frame at pan = tilt = 0: `x` right, `y` down, `z` ahead).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PtzMount {
    pub width: u32,
    pub height: u32,
    /// Horizontal field of view at zoom 1, degrees.
    pub hfov: f64,
    pub base_from_world: Extrinsics,
}

impl PtzMount {
    /// The default mount of a room: at the middle of the wall `y = 0`, 2.4 m up, facing
    /// the room's centre 0.6 m above the floor (the RGB-D sensors hang in the corners).
    pub fn default_for(room: [f64; 3], width: u32, height: u32, hfov: f64) -> Result<PtzMount> {
        if width == 0 || height == 0 || !(hfov > 1.0 && hfov < 170.0) {
            return Err(Error::input(format!("PTZ view {width}x{height} at hfov {hfov}: not a camera")));
        }
        let eye = [room[0] / 2.0, 0.1, (room[2] - 0.4).min(2.4)];
        let target = [room[0] / 2.0, room[1] / 2.0, 0.6];
        Ok(PtzMount { width, height, hfov, base_from_world: Extrinsics::look_at(eye, target, [0.0, 0.0, 1.0])? })
    }

    /// Zoom-1 intrinsics (square pixels, principal point at the image centre: the same
    /// model as the camera module's `Intrinsics::from_hfov`).
    pub fn intrinsics(&self) -> Intrinsics {
        let f = (self.width as f64 / 2.0) / (self.hfov.to_radians() / 2.0).tan();
        let (cx, cy) = ((self.width as f64 - 1.0) / 2.0, (self.height as f64 - 1.0) / 2.0);
        Intrinsics { width: self.width, height: self.height, fx: f, fy: f, cx, cy }
    }

    pub fn load(path: &std::path::Path) -> Result<PtzMount> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let m: PtzMount = serde_json::from_str(&text).map_err(|e| {
            Error::file(path, Some(e.line()), format!("not a PTZ mount {{width, height, hfov, base_from_world}}: {e}"))
        })?;
        if m.width == 0 || m.height == 0 || !(m.hfov > 1.0 && m.hfov < 170.0) {
            return Err(Error::file(
                path,
                None,
                format!("PTZ view {}x{} at hfov {}: not a camera", m.width, m.height, m.hfov),
            ));
        }
        Ok(m)
    }
}

/// One calibration marker: a world point and its clicked pixel (0-based) in the zoom-1
/// view at pan = tilt = 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Marker {
    pub world: V3,
    pub pixel: [f64; 2],
}

/// Candidate landmarks: the room's eight corners and every furniture block's corners.
pub fn landmarks(world: &World) -> Vec<V3> {
    let [w, d, h] = world.settings.room;
    let mut v = Vec::new();
    for z in [0.0, h] {
        for (x, y) in [(0.0, 0.0), (w, 0.0), (0.0, d), (w, d)] {
            v.push([x, y, z]);
        }
    }
    for b in &world.blocks {
        for z in [b.min[2], b.max[2]] {
            for (x, y) in [(b.min[0], b.min[1]), (b.max[0], b.min[1]), (b.min[0], b.max[1]), (b.max[0], b.max[1])] {
                v.push([x, y, z]);
            }
        }
    }
    v
}

/// The landmarks the mount's zoom-1 view shows without occlusion (an empty room: the
/// children are not there when the room is calibrated), each clicked with seeded noise.
pub fn markers(world: &World, mount: &PtzMount, seed: u64) -> Vec<Marker> {
    let k = mount.intrinsics();
    let e = mount.base_from_world;
    let renderer = Renderer::new(world, k, e);
    let mut out = Vec::new();
    for (i, p) in landmarks(world).into_iter().enumerate() {
        let s = e.to_sensor(p);
        if s[2] <= 0.1 {
            continue;
        }
        let (u, v) = (k.cx + k.fx * s[0] / s[2], k.cy + k.fy * s[1] / s[2]);
        if !(u >= 2.0 && v >= 2.0 && u <= k.width as f64 - 3.0 && v <= k.height as f64 - 3.0) {
            continue;
        }
        // seen: the ray through the nearest pixel centre meets a surface within 4 cm of
        // the corner (a corner hidden behind furniture is not clicked)
        let hit = renderer.cast(world, &[], u.round() as usize, v.round() as usize);
        if norm(sub(hit.point, p)) > 0.04 + 2.0 * s[2] / k.fx {
            continue;
        }
        let key = mix64(seed ^ 0x5054_5a4d_4152_4b53 ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let (a, b) = gauss_pair(key);
        out.push(Marker { world: p, pixel: [u + CLICK_SIGMA_PX * a, v + CLICK_SIGMA_PX * b] });
    }
    out
}

/// Two standard normal draws from one key (Box-Muller).
fn gauss_pair(key: u64) -> (f64, f64) {
    let u1 = ((mix64(key) >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let u2 = ((mix64(key ^ 0xD1B5_4A32_D192_ED03) >> 11) as f64) / (1u64 << 53) as f64;
    let r = (-2.0 * u1.ln()).sqrt();
    let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
    (r * c, r * s)
}

/// `ptz_markers.csv`: a header, then `X,Y,Z,u,v` per marker (the `calibrate pose` input).
pub fn markers_csv(markers: &[Marker]) -> String {
    let mut s = String::from("X,Y,Z,u,v\n");
    for m in markers {
        s.push_str(&format!(
            "{:.4},{:.4},{:.4},{:.3},{:.3}\n",
            m.world[0], m.world[1], m.world[2], m.pixel[0], m.pixel[1]
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lab::WorldSettings;

    #[test]
    fn markers_lie_in_the_view_and_are_enough_for_a_dlt() {
        let world = World::new(&WorldSettings { frames: 2, ..Default::default() }).unwrap();
        let mount = PtzMount::default_for(world.settings.room, 320, 240, 60.0).unwrap();
        let m = markers(&world, &mount, 1);
        assert!(m.len() >= 8, "only {} markers", m.len());
        for x in &m {
            assert!(x.pixel[0] > 0.0 && x.pixel[0] < 320.0 && x.pixel[1] > 0.0 && x.pixel[1] < 240.0, "{x:?}");
        }
        // not all on one plane (a DLT needs depth spread): some floor, some above it
        assert!(m.iter().any(|x| x.world[2] == 0.0) && m.iter().any(|x| x.world[2] > 0.3));
        assert_eq!(m, markers(&world, &mount, 1), "markers depend on the seed only");
    }
}
