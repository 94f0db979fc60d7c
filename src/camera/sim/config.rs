//! The simulator's settings: the world it looks at (a still image, a sequence, or the
//! lab school's 3D room of a `lab-sim` recording), its clock, the injected faults and the
//! camera model.

use crate::camera::geometry::{magnification, Intrinsics};
use crate::camera::ptz::{PtzLimits, PtzPosition};
use crate::error::{Error, Result};
use crate::geometry::BBox;
use crate::image::Frame;
use crate::lab::PtzMount;
use crate::sequence::{load_image, Sequence};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;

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
    Still {
        frame: Arc<Frame>,
        target: Option<BBox>,
    },
    Sequence {
        frames: Vec<PathBuf>,
        gt: Option<Vec<Option<BBox>>>,
        width: u32,
        height: u32,
    },
    /// The lab school in 3D, rendered from the head's pose (`camera-sim --world lab:DIR`).
    Lab(Arc<LabScene>),
}

/// A lab-school recording's room, re-built from its `world.json` settings (the world is
/// a pure function of them), the PTZ mount of its `ptz.json` (the truth the renderer
/// uses; the follow loop calibrates its own), and the child whose box is the truth.
pub struct LabScene {
    pub world: crate::lab::World,
    pub mount: PtzMount,
    pub target: u16,
}

impl LabScene {
    /// Opens recording `dir` (`world.json`, `ptz.json`; a recording without `ptz.json`
    /// gets the default mount). `target`: a child id, default `world.json`'s target.
    pub fn open(dir: &Path, target: Option<u16>) -> Result<LabScene> {
        let wj = dir.join("world.json");
        let text = std::fs::read_to_string(&wj).map_err(|e| Error::io(&wj, e))?;
        #[derive(Deserialize)]
        struct Head {
            settings: crate::lab::WorldSettings,
            #[serde(default)]
            target: Option<u16>,
        }
        let head: Head = serde_json::from_str(&text)
            .map_err(|e| Error::file(&wj, Some(e.line()), format!("not a lab-sim world.json: {e}")))?;
        head.settings.check().map_err(|e| Error::file(&wj, None, e.to_string()))?;
        let world = crate::lab::World::new(&head.settings)?;
        let pj = dir.join("ptz.json");
        let mount = if pj.exists() {
            PtzMount::load(&pj)?
        } else {
            let (w, h) = crate::lab::record::PTZ_SIZE;
            PtzMount::default_for(head.settings.room, w, h, crate::lab::record::PTZ_HFOV)?
        };
        let target = target.or(head.target).unwrap_or(1);
        if world.child(target).is_none() {
            return Err(Error::file(
                &wj,
                None,
                format!("target child {target} is not in this world (ids 1..={})", world.children.len()),
            ));
        }
        Ok(LabScene { world, mount, target })
    }
}

impl World {
    /// A still image, an image-folder sequence (OTB folder or folder of frames), or
    /// `lab:DIR`, a `lab-sim` recording's room.
    pub fn open(p: &Path) -> Result<World> {
        if let Some(dir) = p.to_str().and_then(|s| s.strip_prefix("lab:")) {
            return Ok(World::Lab(Arc::new(LabScene::open(Path::new(dir), None)?)));
        }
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
            World::Lab(s) => (s.mount.width, s.mount.height),
        }
    }
    pub fn len(&self) -> usize {
        match self {
            World::Still { .. } => 1,
            World::Sequence { frames, .. } => frames.len(),
            World::Lab(s) => s.world.settings.frames,
        }
    }
    pub fn is_empty(&self) -> bool {
        false
    }
    pub(super) fn target(&self, i: usize) -> Option<BBox> {
        match self {
            World::Still { target, .. } => *target,
            World::Sequence { gt, .. } => gt.as_ref().and_then(|g| g.get(i).copied().flatten()),
            // a lab world's truth is projected from the child's body at render time
            World::Lab(_) => None,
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
    /// magnification at zoom 9999 (linear zoom law, see `geometry::magnification`)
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
    /// a Digest nonce is good for this many requests, then answered `stale=true`
    pub nonce_uses: u64,
    /// ... or for this many seconds
    pub nonce_lifetime_s: f64,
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
            nonce_uses: 1000,
            nonce_lifetime_s: 300.0,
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
    pub(super) fn world_k(&self) -> Intrinsics {
        let (w, h) = self.world.size();
        Intrinsics::from_hfov(self.world_hfov, w, h)
    }
}
