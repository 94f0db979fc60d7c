//! PTZ cameras: the [`Camera`] interface (absolute / relative / continuous pan-tilt-zoom
//! moves, stop, presets, position and limits queries, JPEG snapshots, MJPEG streams),
//! its VAPIX HTTP implementation ([`vapix`]), a simulated PTZ camera served over real
//! HTTP ([`sim`]), closed-loop following ([`follow`]), master input ([`master`]),
//! preset planning ([`presets`]) and the CLI glue ([`cli`]).
//!
//! Conventions: angles in degrees; pan positive to the right, tilt positive upwards
//! (as VAPIX); zoom in VAPIX units 1..=9999; image pixels 0-based with `y` down.
//! Continuous speeds are VAPIX speeds in -100..=100.

pub mod cli;
pub mod follow;
pub mod master;
pub mod presets;
pub mod sim;
pub mod vapix;

use crate::error::{Error, Result};
use crate::features::Frame;
use crate::geometry::BBox;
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

/// Parses a VAPIX `key=value` reply (one pair per line; lines without `=` are ignored,
/// `Error:` lines become errors naming the request).
pub fn parse_kv(body: &str, what: &str) -> Result<BTreeMap<String, String>> {
    let mut m = BTreeMap::new();
    for line in body.lines() {
        let l = line.trim();
        if l.is_empty() {
            continue;
        }
        if l.to_ascii_lowercase().starts_with("error") {
            return Err(Error::Camera(format!("{what}: camera replied '{}'", clip(l, 120))));
        }
        if let Some((k, v)) = l.split_once('=') {
            m.insert(k.trim().to_string(), v.trim().to_string());
        }
    }
    Ok(m)
}

/// A numeric field of a parsed reply, with an error naming the field and the reply.
pub fn kv_f64(m: &BTreeMap<String, String>, key: &str, what: &str) -> Result<f64> {
    let v = m
        .iter()
        .find(|(k, _)| k.eq_ignore_ascii_case(key))
        .map(|(_, v)| v)
        .ok_or_else(|| Error::Camera(format!("{what}: reply has no '{key}' (keys: {})", keys(m))))?;
    match v.parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(x),
        _ => Err(Error::Camera(format!("{what}: '{key}={}' is not a number", clip(v, 40)))),
    }
}

fn keys(m: &BTreeMap<String, String>) -> String {
    if m.is_empty() {
        "none".into()
    } else {
        m.keys().cloned().collect::<Vec<_>>().join(",")
    }
}

pub(crate) fn clip(s: &str, n: usize) -> String {
    let s: String = s.chars().map(|c| if c.is_control() { ' ' } else { c }).collect();
    if s.chars().count() <= n {
        s
    } else {
        format!("{}...", s.chars().take(n).collect::<String>())
    }
}

/// Parses a position reply (`pan=.. tilt=.. zoom=..`).
pub fn parse_position(body: &str) -> Result<PtzPosition> {
    let m = parse_kv(body, "query=position")?;
    Ok(PtzPosition {
        pan: kv_f64(&m, "pan", "query=position")?,
        tilt: kv_f64(&m, "tilt", "query=position")?,
        zoom: kv_f64(&m, "zoom", "query=position")?,
    })
}

/// Parses a limits reply (`MinPan=.. MaxPan=.. ...`).
pub fn parse_limits(body: &str) -> Result<PtzLimits> {
    let m = parse_kv(body, "query=limits")?;
    let w = "query=limits";
    Ok(PtzLimits {
        min_pan: kv_f64(&m, "MinPan", w)?,
        max_pan: kv_f64(&m, "MaxPan", w)?,
        min_tilt: kv_f64(&m, "MinTilt", w)?,
        max_tilt: kv_f64(&m, "MaxTilt", w)?,
        min_zoom: kv_f64(&m, "MinZoom", w)?,
        max_zoom: kv_f64(&m, "MaxZoom", w)?,
    })
}

/// Parses `presetposno<N>=<name>` lines.
pub fn parse_presets(body: &str) -> Result<BTreeMap<u32, String>> {
    let m = parse_kv(body, "query=presetposall")?;
    let mut out = BTreeMap::new();
    for (k, v) in m {
        if let Some(n) = k.to_ascii_lowercase().strip_prefix("presetposno") {
            let n: u32 = n
                .parse()
                .map_err(|_| Error::Camera(format!("query=presetposall: bad preset key '{}'", clip(&k, 40))))?;
            out.insert(n, v);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kv_replies() {
        let p = parse_position("pan=12.5\ntilt=-3\nzoom=100\niris=1000\nautofocus=on\n").unwrap();
        assert_eq!(p, PtzPosition { pan: 12.5, tilt: -3.0, zoom: 100.0 });
        let e = parse_position("pan=abc\ntilt=1\nzoom=1").unwrap_err().to_string();
        assert!(e.contains("'pan=abc' is not a number"), "{e}");
        let e = parse_position("garbage").unwrap_err().to_string();
        assert!(e.contains("no 'pan'") && e.contains("keys: none"), "{e}");
        let e = parse_position("Error: No PTZ driver").unwrap_err().to_string();
        assert!(e.contains("No PTZ driver"), "{e}");
        let l = parse_limits("MinPan=-170\nMaxPan=170\nMinTilt=-90\nMaxTilt=30\nMinZoom=1\nMaxZoom=9999\n").unwrap();
        assert_eq!(l.max_zoom, 9999.0);
        let ps = parse_presets("Preset Positions for camera 1\npresetposno1=Home\npresetposno3=Door\n").unwrap();
        assert_eq!(ps.get(&3).map(String::as_str), Some("Door"));
        assert_eq!(ps.len(), 2);
    }
}
