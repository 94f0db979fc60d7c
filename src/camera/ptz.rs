//! The [`Camera`] interface every PTZ camera implements (absolute / relative / continuous
//! pan-tilt-zoom moves, stop, presets, position and limits queries, JPEG snapshots, MJPEG
//! streams) and the values it exchanges.
//!
//! Conventions: angles in degrees; pan positive to the right, tilt positive upwards
//! (as VAPIX); zoom in VAPIX units 1..=9999; image pixels 0-based with `y` down.
//! Continuous speeds are VAPIX speeds in -100..=100.

use crate::error::Result;
use crate::geometry::BBox;
use crate::image::Frame;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Where the camera points.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PtzPosition {
    pub pan: f64,
    pub tilt: f64,
    pub zoom: f64,
}

/// Mechanical limits, as reported by `query=limits`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PtzLimits {
    pub min_pan: f64,
    pub max_pan: f64,
    pub min_tilt: f64,
    pub max_tilt: f64,
    pub min_zoom: f64,
    pub max_zoom: f64,
}

/// What a simulator knows about a frame it served (absent for real cameras).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimTruth {
    /// world frame index shown
    pub frame: usize,
    /// the world sequence has no frame after this one
    pub last: bool,
    /// true camera position when the frame was rendered
    pub position: PtzPosition,
    /// ground-truth target box projected into this view (OTB convention); `None` when
    /// the world has no ground truth or the target is behind the camera
    pub target: Option<BBox>,
}

/// One image from the camera.
#[derive(Clone, Debug)]
pub struct Snapshot {
    pub frame: Frame,
    pub truth: Option<SimTruth>,
}

/// A stream of frames (MJPEG); ends with `None`, errors (e.g. a stalled stream) are items.
pub type FrameStream = Box<dyn Iterator<Item = Result<Snapshot>> + Send>;

/// A PTZ camera.
pub trait Camera: Send {
    fn position(&mut self) -> Result<PtzPosition>;
    fn limits(&mut self) -> Result<PtzLimits>;
    /// Absolute move; `None` leaves that axis alone.
    fn absolute(&mut self, pan: Option<f64>, tilt: Option<f64>, zoom: Option<f64>) -> Result<()>;
    /// Relative move (degrees, zoom units).
    fn relative(&mut self, rpan: f64, rtilt: f64, rzoom: f64) -> Result<()>;
    /// Continuous pan/tilt at VAPIX speeds -100..=100 (0,0 stops).
    fn continuous(&mut self, pan_speed: i32, tilt_speed: i32) -> Result<()>;
    /// Continuous zoom at VAPIX speed -100..=100 (0 stops).
    fn continuous_zoom(&mut self, speed: i32) -> Result<()>;
    /// Stops every continuous motion.
    fn stop(&mut self) -> Result<()>;
    /// `move=home|up|down|left|right|upleft|upright|downleft|downright|stop`.
    fn move_dir(&mut self, dir: &str) -> Result<()>;
    /// Centres the view on pixel `x,y` of an image of `width x height`.
    fn center(&mut self, x: f64, y: f64, width: u32, height: u32) -> Result<()>;
    /// Centres on `x,y` and zooms by `z`/100 (VAPIX `areazoom`).
    fn area_zoom(&mut self, x: f64, y: f64, z: f64, width: u32, height: u32) -> Result<()>;
    fn preset_set(&mut self, name: &str) -> Result<()>;
    fn preset_goto(&mut self, name: &str) -> Result<()>;
    fn preset_remove(&mut self, name: &str) -> Result<()>;
    /// Preset names by number.
    fn preset_list(&mut self) -> Result<BTreeMap<u32, String>>;
    fn snapshot(&mut self) -> Result<Snapshot>;
    fn stream(&mut self) -> Result<FrameStream>;
    /// PTZ commands sent so far (moves, stops, presets; not queries or images).
    fn commands_sent(&self) -> u64;
}
