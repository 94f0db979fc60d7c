//! A Kinect v1-like RGB-D sensor: the default intrinsics (640x480, fx = fy = 525 px at
//! that width), range 0.5-4.5 m, millimetre `u16` depth, and what makes its depth
//! imperfect, applied to a noise-free [`Render`]:
//!
//! - **axial noise** growing with distance, the model of Nguyen, Izadi and Lovell
//!   ("Modeling Kinect sensor noise for improved 3D reconstruction and tracking", 3DIMPVT
//!   2012): `sigma_z(z) = 0.0012 + 0.0019 (z - 0.4)^2` metres (1.5 mm at 1 m, 2.5 cm at 4 m);
//!   drawn approximately Gaussian (a sum of four uniforms);
//! - **disparity quantisation**: the sensor measures disparity `f b / z` in 1/8 px steps
//!   (baseline `b` = 7.5 cm), so depth comes in steps of about `z^2 / (8 f b)` (Khoshelham
//!   and Elberink, "Accuracy and resolution of Kinect depth data", Sensors 2012): 3 mm at
//!   1 m, 4 cm at 4 m;
//! - **holes** (0): outside the range; the projector's shadow (surface points the IR
//!   projector, 7.5 cm to the right of the camera, cannot see: left of near objects); at
//!   depth edges (a neighbour more than `5 cm + 3% z` apart, lost with probability 0.6);
//!   on dark surfaces (albedo luminance under 8%, lost with probability 0.9); and a
//!   0.2% random dropout.
//!
//! Colour gets a small noise too (1.5 grey levels std by default). All noise is a pure
//! function of (seed, sensor, frame, pixel), so a recording is the same bytes every run.

use rayon::prelude::*;

use super::render::Render;
use super::{mix64, V3};
use crate::error::{Error, Result};
use crate::rgbd::{Extrinsics, Intrinsics, SensorCalib};

/// The depth (and colour noise) model of a sensor.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DepthModel {
    pub depth_min: f64,
    pub depth_max: f64,
    /// Metres per depth unit (0.001: millimetres).
    pub depth_scale: f64,
    /// Projector-camera baseline, metres.
    pub baseline: f64,
    /// Disparity steps per pixel (8 for the Kinect v1); 0 turns quantisation off.
    pub subpixel: f64,
    /// Focal length (px) of the native depth camera the disparity is measured at (the
    /// steps do not change when the images are written smaller or larger).
    pub disparity_focal: f64,
    /// Axial noise on (the Nguyen et al. model).
    pub noise: bool,
    /// Holes at shadows, edges, dark surfaces and random dropouts on.
    pub holes: bool,
    /// Colour noise, grey levels std.
    pub rgb_noise: f64,
}

impl DepthModel {
    /// The Kinect v1 as the module header describes it.
    pub fn kinect_v1() -> DepthModel {
        DepthModel {
            depth_min: 0.5,
            depth_max: 4.5,
            depth_scale: 0.001,
            baseline: 0.075,
            subpixel: 8.0,
            disparity_focal: 525.0,
            noise: true,
            holes: true,
            rgb_noise: 1.5,
        }
    }

    /// The Kinect v1 without noise and holes (quantisation and range kept).
    pub fn noise_free() -> DepthModel {
        DepthModel { noise: false, holes: false, rgb_noise: 0.0, ..DepthModel::kinect_v1() }
    }

    /// Axial noise std at depth `z`, metres.
    pub fn sigma(&self, z: f64) -> f64 {
        0.0012 + 0.0019 * (z - 0.4) * (z - 0.4)
    }

    fn disparity_scale(&self) -> f64 {
        self.disparity_focal * self.baseline * self.subpixel
    }

    /// Depth after disparity quantisation.
    pub fn quantise(&self, z: f64) -> f64 {
        if self.subpixel <= 0.0 {
            return z;
        }
        let k = self.disparity_scale();
        let d = (k / z).round().max(1.0);
        k / d
    }

    /// A bound on the gap between neighbouring quantised depths around `z` (metres, about
    /// `z^2 / (8 f b)`), plus the unit of the depth image: a reading is within half of it
    /// of the noise-free depth.
    pub fn step(&self, z: f64) -> f64 {
        let q = if self.subpixel > 0.0 { z * z / (self.disparity_scale() - z).max(1e-9) } else { 0.0 };
        q + self.depth_scale
    }

    /// The sensor's reading of a render: colour with noise, and `u16` depth (0 = hole)
    /// into `depth`. `fx` is the render's focal length (the projector's shadow is in its
    /// pixels); `key` is the (seed, sensor, frame) stream.
    pub fn apply(&self, r: &Render, fx: f64, key: u64, rgb: &mut Vec<u8>, depth: &mut Vec<u16>) {
        let (w, h) = (r.width, r.height);
        rgb.resize(3 * w * h, 0);
        depth.resize(w * h, 0);
        let fb = fx * self.baseline;
        rgb.par_chunks_mut(3 * w).zip(depth.par_chunks_mut(w)).enumerate().with_min_len(4).for_each(
            |(v, (crow, drow))| {
                let zrow = &r.depth[v * w..(v + 1) * w];
                // the projector's shadow: a pixel is lit only if its projector column is left
                // of every projector column to its right (sweep right to left)
                let mut shadow = vec![false; w];
                if self.holes {
                    let mut min_right = f64::INFINITY;
                    for u in (0..w).rev() {
                        let up = u as f64 - fb / zrow[u] as f64;
                        shadow[u] = up >= min_right;
                        min_right = min_right.min(up);
                    }
                }
                for u in 0..w {
                    let i = v * w + u;
                    let z = zrow[u] as f64;
                    let h1 = mix64(key ^ (i as u64));
                    let h2 = mix64(h1);
                    let h3 = mix64(h2);
                    // colour
                    for c in 0..3 {
                        let x = r.rgb[3 * i + c] as f64;
                        let n = if self.rgb_noise > 0.0 {
                            let b1 = ((h3 >> (16 * c)) & 0xFF) as f64;
                            let b2 = ((h3 >> (16 * c + 8)) & 0xFF) as f64;
                            (b1 + b2 - 255.0) / 255.0 / 0.408 * self.rgb_noise
                        } else {
                            0.0
                        };
                        crow[3 * u + c] = (x + n).round().clamp(0.0, 255.0) as u8;
                    }
                    // depth
                    let mut hole = false;
                    if self.holes {
                        let u01 = |x: u64| (x >> 11) as f64 / (1u64 << 53) as f64;
                        let p = u01(h2);
                        let mut edge = 0.0f64;
                        let near = |j: usize| (r.depth[j] as f64 - z).abs();
                        if u > 0 {
                            edge = edge.max(near(i - 1));
                        }
                        if u + 1 < w {
                            edge = edge.max(near(i + 1));
                        }
                        if v > 0 {
                            edge = edge.max(near(i - w));
                        }
                        if v + 1 < h {
                            edge = edge.max(near(i + w));
                        }
                        hole = shadow[u]
                            || (edge > 0.05 + 0.03 * z && p < 0.6)
                            || (r.albedo[i] < 20 && p < 0.9)
                            || u01(h3 ^ 0x5555) < 0.002;
                    }
                    let mut zm = z;
                    if self.noise {
                        let g = ((h1 & 0xFFFF) + ((h1 >> 16) & 0xFFFF) + ((h1 >> 32) & 0xFFFF) + (h1 >> 48)) as f64
                            / 65535.0;
                        zm += (g - 2.0) * 3f64.sqrt() * self.sigma(z);
                    }
                    let zq = self.quantise(zm);
                    drow[u] = if hole || !(zq >= self.depth_min && zq <= self.depth_max) {
                        0
                    } else {
                        (zq / self.depth_scale).round().clamp(1.0, u16::MAX as f64) as u16
                    };
                }
            },
        );
    }
}

/// Kinect v1 intrinsics scaled to `width` x `height` (fx = fy = 525 px at 640 wide).
pub fn kinect_intrinsics(width: u32, height: u32) -> Intrinsics {
    let f = 525.0 * width as f64 / 640.0;
    Intrinsics { width, height, fx: f, fy: f, cx: (width as f64 - 1.0) / 2.0, cy: (height as f64 - 1.0) / 2.0 }
}

/// Most sensors `default_sensors` places (four corners, then four wall middles).
pub const MAX_SENSORS: usize = 8;

/// Height of the default sensors, metres.
pub const SENSOR_HEIGHT: f64 = 2.2;

/// `n` sensors in a room of size `room`, 2.2 m up: in the corners first (opposite ones
/// first), then at the middles of the walls, each looking at the room's centre 0.5 m
/// above the floor. Names `sensor0`, `sensor1`, ...
pub fn default_sensors(
    room: [f64; 3],
    n: usize,
    k: Intrinsics,
    model: &DepthModel,
    fps: f64,
) -> Result<Vec<SensorCalib>> {
    if n == 0 || n > MAX_SENSORS {
        return Err(Error::input(format!("--sensors {n}: a room takes 1 to {MAX_SENSORS} sensors")));
    }
    let [w, d, _] = room;
    let m = 0.15;
    let spots: [[f64; 2]; MAX_SENSORS] = [
        [m, m],
        [w - m, d - m],
        [w - m, m],
        [m, d - m],
        [w / 2.0, m],
        [w / 2.0, d - m],
        [m, d / 2.0],
        [w - m, d / 2.0],
    ];
    let target: V3 = [w / 2.0, d / 2.0, 0.5];
    (0..n)
        .map(|i| {
            let eye = [spots[i][0], spots[i][1], SENSOR_HEIGHT];
            Ok(SensorCalib {
                name: format!("sensor{i}"),
                intrinsics: k,
                depth_scale: model.depth_scale,
                depth_min: model.depth_min,
                depth_max: model.depth_max,
                fps,
                sensor_from_world: Extrinsics::look_at(eye, target, [0.0, 0.0, 1.0])?,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantisation_steps_grow_with_depth_squared() {
        let m = DepthModel::kinect_v1();
        for z in [0.8, 1.5, 3.0, 4.2] {
            let q = m.quantise(z);
            assert!((q - z).abs() <= 0.5 * m.step(z), "{z} -> {q}");
            // the next representable depth is within a step
            let next = m.quantise(q + m.step(z));
            assert!(next > q && next - q <= m.step(z), "{z}: {q} then {next}");
        }
        assert!(m.step(4.0) > 10.0 * m.step(1.0));
        assert!(m.sigma(4.0) > 10.0 * m.sigma(1.0));
    }
}
