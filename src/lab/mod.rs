//! The simulated lab school: a seeded 3D room with furniture and walking children
//! (`world`), a deterministic ray caster that renders it from any pinhole camera with a
//! per-pixel object id for ground truth (`render`), a Kinect v1-like depth sensor model
//! (`sensor`), the PTZ camera's mount and calibration markers (`ptz`), and the writer of the recording layout `covtrack lab-sim` produces
//! (`record`). It exists because no public RGB-D tracking data with ground truth is small
//! and free enough to ship; the same layout from real sensors is read the same way.
//!
//! Units are metres; world axes `x`, `y` on the floor, `z` up, the origin at a room corner.
//! Sensor calibration (`calib.json`) is [`crate::rgbd::SensorCalib`], not redefined here.

pub mod ptz;
pub mod record;
pub mod render;
pub mod sensor;
pub mod world;

pub use ptz::{markers, PtzMount};
pub use record::{record, RecordOptions, RgbFormat};
pub use render::{Render, Renderer};
pub use sensor::{default_sensors, DepthModel};
pub use world::{Body, World, WorldSettings};

pub(crate) type V3 = [f64; 3];

pub(crate) use crate::rgbd::{add, dot, mul, norm, sub};

/// A 64-bit mix (splitmix64's finaliser): the per-pixel noise of the renderer and the
/// sensor is a pure function of (seed, sensor, frame, pixel), so it does not depend on
/// which thread draws it or in which order.
#[inline]
pub(crate) fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The key of one (seed, sensor, frame) noise stream; mix it with the pixel index.
#[inline]
pub(crate) fn stream_key(seed: u64, sensor: u64, frame: u64) -> u64 {
    mix64(mix64(mix64(seed) ^ sensor.wrapping_mul(0xA24B_AED4_963E_E407)) ^ frame.wrapping_mul(0x9FB2_1C65_1E98_DF25))
}
