//! RGB-D sensor calibration: the one definition of a depth sensor's `calib.json` (pinhole
//! intrinsics, depth units and range, and the pose of the sensor in the room), with the
//! projection and back-projection every layer uses. The simulated lab school writes it,
//! sequence readers read it, the depth features and the master system back-project with
//! it; a real recording in the same layout is read the same way.
//!
//! Conventions: pixel `(u, v)` has its origin at the centre of the top-left pixel, `u`
//! to the right and `v` down; sensor coordinates have `x` right, `y` down, `z` forward
//! (metres); the extrinsics map a world point into the sensor, `p_s = R p_w + t`, so the
//! world point of a pixel at depth `z` is `p_w = R^T (z K^-1 [u v 1]^T - t)`. Depth images
//! are 16-bit, `depth_scale` metres per unit (0.001: millimetres), and 0 means no
//! measurement (a hole), never a distance.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Pinhole intrinsics of one sensor's images (colour and depth are registered: one
/// camera model for both).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// Rigid pose, world to sensor: `p_s = r p_w + t` (`r` row-major, orthonormal).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Extrinsics {
    pub r: [[f64; 3]; 3],
    pub t: [f64; 3],
}

impl Extrinsics {
    /// The sensor at world position `eye` looking at `target`, with world `up` (its image's
    /// `-y` points as near to `up` as the view direction allows).
    pub fn look_at(eye: [f64; 3], target: [f64; 3], up: [f64; 3]) -> Result<Extrinsics> {
        let z = normalise(sub(target, eye)).ok_or_else(|| Error::input("look_at: eye and target coincide"))?;
        // image x = z x up (right), image y = z x x (down)
        let x = normalise(cross(z, up)).ok_or_else(|| Error::input("look_at: view direction parallel to up"))?;
        let y = cross(z, x);
        let r = [x, y, z];
        let t = [-dot(r[0], eye), -dot(r[1], eye), -dot(r[2], eye)];
        Ok(Extrinsics { r, t })
    }

    /// World point to sensor coordinates.
    pub fn to_sensor(&self, p: [f64; 3]) -> [f64; 3] {
        [dot(self.r[0], p) + self.t[0], dot(self.r[1], p) + self.t[1], dot(self.r[2], p) + self.t[2]]
    }

    /// Sensor point to world coordinates, `R^T (p - t)`.
    pub fn to_world(&self, p: [f64; 3]) -> [f64; 3] {
        let q = sub(p, self.t);
        let r = &self.r;
        [
            r[0][0] * q[0] + r[1][0] * q[1] + r[2][0] * q[2],
            r[0][1] * q[0] + r[1][1] * q[1] + r[2][1] * q[2],
            r[0][2] * q[0] + r[1][2] * q[1] + r[2][2] * q[2],
        ]
    }

    /// The sensor's centre in world coordinates, `-R^T t`.
    pub fn eye(&self) -> [f64; 3] {
        self.to_world([0.0; 3])
    }
}

/// One RGB-D sensor's `calib.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorCalib {
    /// A name for messages and reports ("kinect0").
    #[serde(default)]
    pub name: String,
    pub intrinsics: Intrinsics,
    /// Metres per depth unit (0.001 for millimetres).
    pub depth_scale: f64,
    /// The range the sensor measures, metres; readings outside it are holes.
    pub depth_min: f64,
    pub depth_max: f64,
    /// Frames per second of the recording (0 when unknown).
    #[serde(default)]
    pub fps: f64,
    /// World to sensor.
    pub sensor_from_world: Extrinsics,
}

impl SensorCalib {
    /// Reads and checks a `calib.json`; errors name the file and the value at fault.
    pub fn load(path: &Path) -> Result<SensorCalib> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let calib: SensorCalib = serde_json::from_str(&text)
            .map_err(|e| Error::file(path, Some(e.line()), format!("not a sensor calibration: {e}")))?;
        calib.check().map_err(|msg| Error::file(path, None, msg))?;
        Ok(calib)
    }

    /// Writes the calibration as pretty JSON.
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self)?;
        std::fs::write(path, text + "\n").map_err(|e| Error::io(path, e))
    }

    /// The checks `load` applies: positive sizes and focal lengths, a positive depth scale,
    /// `0 <= depth_min < depth_max`, finite values and an orthonormal rotation.
    pub fn check(&self) -> std::result::Result<(), String> {
        let k = &self.intrinsics;
        if k.width == 0 || k.height == 0 {
            return Err(format!("image size {}x{} is empty", k.width, k.height));
        }
        for (name, v) in [("fx", k.fx), ("fy", k.fy)] {
            if !(v > 0.0) || !v.is_finite() {
                return Err(format!("{name} = {v} must be a positive focal length in pixels"));
            }
        }
        if !k.cx.is_finite() || !k.cy.is_finite() {
            return Err(format!("principal point ({}, {}) is not finite", k.cx, k.cy));
        }
        if !(self.depth_scale > 0.0) || !self.depth_scale.is_finite() {
            return Err(format!("depth_scale = {} must be positive (metres per unit)", self.depth_scale));
        }
        if !(self.depth_min >= 0.0) || !(self.depth_max > self.depth_min) || !self.depth_max.is_finite() {
            return Err(format!("depth range [{}, {}] m is not a range", self.depth_min, self.depth_max));
        }
        let e = &self.sensor_from_world;
        if e.r.iter().flatten().chain(e.t.iter()).any(|v| !v.is_finite()) {
            return Err("sensor_from_world has a value that is not finite".into());
        }
        for i in 0..3 {
            for j in 0..3 {
                let d = dot(e.r[i], e.r[j]) - if i == j { 1.0 } else { 0.0 };
                if d.abs() > 1e-6 {
                    return Err(format!("sensor_from_world.r is not a rotation (row {i} . row {j} off by {d:.2e})"));
                }
            }
        }
        Ok(())
    }

    /// Metres of a raw depth reading, `None` for a hole (0) or a reading outside the range.
    pub fn metres(&self, raw: u16) -> Option<f64> {
        let z = raw as f64 * self.depth_scale;
        (raw != 0 && z >= self.depth_min && z <= self.depth_max).then_some(z)
    }

    /// Sensor coordinates of pixel `(u, v)` at depth `z` metres, `z K^-1 [u v 1]^T`.
    pub fn unproject(&self, u: f64, v: f64, z: f64) -> [f64; 3] {
        let k = &self.intrinsics;
        [(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z]
    }

    /// World point of pixel `(u, v)` at depth `z` metres.
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> [f64; 3] {
        self.sensor_from_world.to_world(self.unproject(u, v, z))
    }

    /// Pixel and depth of a world point; `None` behind the sensor.
    pub fn project(&self, p: [f64; 3]) -> Option<(f64, f64, f64)> {
        let s = self.sensor_from_world.to_sensor(p);
        if !(s[2] > 1e-9) {
            return None;
        }
        let k = &self.intrinsics;
        Some((k.fx * s[0] / s[2] + k.cx, k.fy * s[1] / s[2] + k.cy, s[2]))
    }
}

// Small 3-vector helpers, shared with the lab world (one copy in the crate).
#[inline]
pub(crate) fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline]
pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
pub(crate) fn mul(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
#[inline]
pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
pub(crate) fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}
#[inline]
pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
pub(crate) fn normalise(a: [f64; 3]) -> Option<[f64; 3]> {
    let n = norm(a);
    (n > 1e-12).then(|| [a[0] / n, a[1] / n, a[2] / n])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kinect() -> SensorCalib {
        SensorCalib {
            name: "k0".into(),
            intrinsics: Intrinsics { width: 640, height: 480, fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5 },
            depth_scale: 0.001,
            depth_min: 0.5,
            depth_max: 4.5,
            fps: 30.0,
            sensor_from_world: Extrinsics::look_at([0.2, -0.3, 2.4], [3.0, 2.5, 0.8], [0.0, 0.0, 1.0]).unwrap(),
        }
    }

    #[test]
    fn projection_and_back_projection_invert_each_other() {
        let c = kinect();
        c.check().unwrap();
        let p = [2.1, 1.7, 0.9];
        let (u, v, z) = c.project(p).unwrap();
        let q = c.back_project(u, v, z);
        for i in 0..3 {
            assert!((p[i] - q[i]).abs() < 1e-12, "{p:?} came back as {q:?}");
        }
        // the target of look_at is on the optical axis
        let (u, v, _) = c.project([3.0, 2.5, 0.8]).unwrap();
        assert!((u - 319.5).abs() < 1e-9 && (v - 239.5).abs() < 1e-9, "({u}, {v})");
        // world up is image up
        let (_, v_high, _) = c.project([3.0, 2.5, 1.3]).unwrap();
        assert!(v_high < 239.5);
        let e = c.sensor_from_world.eye();
        assert!((e[0] - 0.2).abs() < 1e-12 && (e[1] + 0.3).abs() < 1e-12 && (e[2] - 2.4).abs() < 1e-12);
    }

    #[test]
    fn load_names_the_file_and_refuses_bad_values() {
        let dir = std::env::temp_dir().join(format!("covtrack-rgbd-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("calib.json");
        let c = kinect();
        c.save(&path).unwrap();
        assert_eq!(SensorCalib::load(&path).unwrap(), c);
        let mut bad = c.clone();
        bad.sensor_from_world.r[0][0] = 2.0;
        bad.save(&path).unwrap();
        let err = SensorCalib::load(&path).unwrap_err().to_string();
        assert!(err.contains("calib.json") && err.contains("not a rotation"), "{err}");
        std::fs::write(&path, "{\"intrinsics\": 3}").unwrap();
        let err = SensorCalib::load(&path).unwrap_err().to_string();
        assert!(err.contains("calib.json:1") && err.contains("not a sensor calibration"), "{err}");
        assert_eq!(c.metres(0), None);
        assert_eq!(c.metres(400), None);
        assert_eq!(c.metres(1500), Some(1.5));
        std::fs::remove_dir_all(&dir).ok();
    }
}
