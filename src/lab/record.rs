//! Writes a simulated lab-school recording in the layout real RGB-D recordings use too:
//!
//! ```text
//! DIR/world.json                 settings, seed, room, children, furniture, sensor model
//! DIR/world_tracks.csv           frame,id,x,y,z,height (frame 1-based; body centroid, metres)
//! DIR/ptz.json                   the PTZ camera's mount (truth for the simulator only)
//! DIR/ptz_markers.csv            X,Y,Z,u,v landmarks clicked in its zoom-1 view (`calibrate pose`)
//! DIR/sensorK/calib.json         rgbd::SensorCalib (intrinsics, depth scale, pose)
//! DIR/sensorK/rgb/NNNN.jpg|png   colour, 1-based, 4 digits (as OTB's img/)
//! DIR/sensorK/depth/NNNN.png     16-bit grey, depth_scale metres per unit, 0 = hole
//! DIR/sensorK/groundtruth_rect.txt  OTB x,y,w,h (1-based) of the target's visible pixels
//! DIR/sensorK/occlusion.csv      frame,visible,unoccluded,fraction of the target
//! ```
//!
//! A frame where the target shows fewer than [`MIN_VISIBLE_PX`] pixels (occluded or out of
//! view) has the ground-truth line `0,0,0,0`, which the OTB toolkits (rows with a
//! non-positive value) and this crate's reader treat as unlabelled. Frames are rendered
//! one after another, each frame's sensors in parallel; the bytes do not depend on it.

use std::io::Write;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;

use super::ptz::{markers, markers_csv, PtzMount};
use super::render::{extent, Render, Renderer};
use super::sensor::{default_sensors, kinect_intrinsics, DepthModel};
use super::world::{Block, Clothes, World, WorldSettings};
use crate::error::{Error, Result};
use crate::rgbd::SensorCalib;

/// The PTZ camera's image size and zoom-1 horizontal field of view (the simulator's
/// defaults).
pub const PTZ_SIZE: (u32, u32) = (640, 480);
pub const PTZ_HFOV: f64 = 60.0;

/// A target showing fewer pixels than this is absent in the ground truth.
pub const MIN_VISIBLE_PX: usize = 10;

/// Colour frame format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum RgbFormat {
    Jpeg,
    Png,
}

impl RgbFormat {
    pub fn extension(self) -> &'static str {
        match self {
            RgbFormat::Jpeg => "jpg",
            RgbFormat::Png => "png",
        }
    }
}

/// What `record` writes.
#[derive(Clone, Debug)]
pub struct RecordOptions {
    pub world: WorldSettings,
    pub sensors: usize,
    pub width: u32,
    pub height: u32,
    /// The ground truth's child (1-based id).
    pub target: u16,
    pub rgb: RgbFormat,
    pub jpeg_quality: u8,
    pub model: DepthModel,
}

impl Default for RecordOptions {
    fn default() -> Self {
        RecordOptions {
            world: WorldSettings::default(),
            sensors: 2,
            width: 640,
            height: 480,
            target: 1,
            rgb: RgbFormat::Jpeg,
            jpeg_quality: 90,
            model: DepthModel::kinect_v1(),
        }
    }
}

impl RecordOptions {
    /// Refuses options no recording can be made from, naming the value.
    pub fn check(&self) -> Result<()> {
        self.world.check()?;
        if !(16..=4096).contains(&self.width) || !(16..=4096).contains(&self.height) {
            return Err(Error::input(format!(
                "--width {} --height {}: frame sides must be 16 to 4096 px",
                self.width, self.height
            )));
        }
        if self.target == 0 || self.target as usize > self.world.people {
            return Err(Error::input(format!(
                "--target {}: the children are numbered 1 to {} (--people)",
                self.target, self.world.people
            )));
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return Err(Error::input(format!("--jpeg-quality {}: must be 1 to 100", self.jpeg_quality)));
        }
        if self.sensors == 0 || self.sensors > super::sensor::MAX_SENSORS {
            return Err(Error::input(format!(
                "--sensors {}: a room takes 1 to {} sensors",
                self.sensors,
                super::sensor::MAX_SENSORS
            )));
        }
        Ok(())
    }
}

/// What a recording wrote.
#[derive(Clone, Debug, Serialize)]
pub struct RecordSummary {
    pub frames: usize,
    pub sensors: usize,
    /// Frames per sensor in which the target was labelled.
    pub labelled: Vec<usize>,
    pub seconds: f64,
}

#[derive(Serialize)]
struct ChildInfo<'a> {
    id: u16,
    height: f64,
    speed: f64,
    clothes: &'a Clothes,
}

#[derive(Serialize)]
struct WorldJson<'a> {
    settings: &'a WorldSettings,
    sensors: Vec<String>,
    width: u32,
    height: u32,
    target: u16,
    /// The two children in the same clothes whose paths cross.
    same_clothes_pair: [u16; 2],
    rgb_format: &'static str,
    min_visible_px: usize,
    /// The depth model (Kinect v1: Nguyen et al. 2012 axial noise, 1/8 px disparity steps).
    depth: &'a DepthModel,
    children: Vec<ChildInfo<'a>>,
    furniture: &'a [Block],
}

struct SensorState {
    calib: SensorCalib,
    renderer: Renderer,
    dir: PathBuf,
    render: Render,
    rgb: Vec<u8>,
    depth: Vec<u16>,
    gt: String,
    occlusion: String,
    labelled: usize,
}

fn create_dir(p: &Path) -> Result<()> {
    std::fs::create_dir_all(p).map_err(|e| Error::io(p, e))
}

/// Encodes RGB8 as JPEG or PNG.
pub fn encode_rgb(rgb: &[u8], w: u32, h: u32, format: RgbFormat, quality: u8) -> Result<Vec<u8>> {
    let mut buf = Vec::new();
    match format {
        RgbFormat::Jpeg => image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, quality)
            .encode(rgb, w, h, image::ExtendedColorType::Rgb8)
            .map_err(|e| Error::Output(format!("JPEG encoding: {e}")))?,
        RgbFormat::Png => {
            use image::ImageEncoder;
            image::codecs::png::PngEncoder::new_with_quality(
                &mut buf,
                image::codecs::png::CompressionType::Fast,
                image::codecs::png::FilterType::Adaptive,
            )
            .write_image(rgb, w, h, image::ExtendedColorType::Rgb8)
            .map_err(|e| Error::Output(format!("PNG encoding: {e}")))?
        }
    }
    Ok(buf)
}

/// Encodes `u16` depth as a 16-bit grey PNG.
pub fn encode_depth(depth: &[u16], w: u32, h: u32) -> Result<Vec<u8>> {
    use image::ImageEncoder;
    let mut buf = Vec::new();
    image::codecs::png::PngEncoder::new_with_quality(
        &mut buf,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Sub,
    )
    .write_image(bytemuck::cast_slice(depth), w, h, image::ExtendedColorType::L16)
    .map_err(|e| Error::Output(format!("PNG encoding: {e}")))?;
    Ok(buf)
}

fn write(p: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(p, bytes).map_err(|e| Error::io(p, e))
}

/// The noise stream of one sensor's frame.
pub fn frame_key(seed: u64, sensor: usize, frame: usize) -> u64 {
    super::stream_key(seed, sensor as u64, frame as u64)
}

/// Renders and writes the recording `opts` describes into `out`; `progress` is called
/// with the number of frames done.
pub fn record(opts: &RecordOptions, out: &Path, progress: &(dyn Fn(u64) + Sync)) -> Result<RecordSummary> {
    opts.check()?;
    let start = std::time::Instant::now();
    let world = World::new(&opts.world)?;
    let k = kinect_intrinsics(opts.width, opts.height);
    let calibs = default_sensors(opts.world.room, opts.sensors, k, &opts.model, opts.world.fps)?;
    create_dir(out)?;
    let ext = opts.rgb.extension();

    let info = WorldJson {
        settings: &opts.world,
        sensors: calibs.iter().map(|c| c.name.clone()).collect(),
        width: opts.width,
        height: opts.height,
        target: opts.target,
        same_clothes_pair: [world.pair.0, world.pair.1],
        rgb_format: ext,
        min_visible_px: MIN_VISIBLE_PX,
        depth: &opts.model,
        children: world
            .children
            .iter()
            .map(|c| ChildInfo { id: c.id, height: c.height, speed: c.speed, clothes: &c.clothes })
            .collect(),
        furniture: &world.blocks,
    };
    write(&out.join("world.json"), (serde_json::to_string_pretty(&info)? + "\n").as_bytes())?;
    let mount = PtzMount::default_for(opts.world.room, PTZ_SIZE.0, PTZ_SIZE.1, PTZ_HFOV)?;
    write(&out.join("ptz.json"), (serde_json::to_string_pretty(&mount)? + "\n").as_bytes())?;
    write(&out.join("ptz_markers.csv"), markers_csv(&markers(&world, &mount, opts.world.seed)).as_bytes())?;

    let mut states = Vec::new();
    for calib in calibs {
        let dir = out.join(&calib.name);
        create_dir(&dir.join("rgb"))?;
        create_dir(&dir.join("depth"))?;
        calib.save(&dir.join("calib.json"))?;
        let renderer = Renderer::new(&world, calib.intrinsics, calib.sensor_from_world);
        states.push(SensorState {
            calib,
            renderer,
            dir,
            render: Render::new(0, 0),
            rgb: Vec::new(),
            depth: Vec::new(),
            gt: String::new(),
            occlusion: String::from("frame,visible,unoccluded,fraction\n"),
            labelled: 0,
        });
    }

    let tracks_path = out.join("world_tracks.csv");
    let mut tracks = String::from("frame,id,x,y,z,height\n");
    for f in 0..opts.world.frames {
        let bodies = world.bodies(f);
        for b in &bodies {
            let c = b.centroid();
            tracks.push_str(&format!("{},{},{:.4},{:.4},{:.4},{:.4}\n", f + 1, b.id, c[0], c[1], c[2], b.height));
        }
        let target = &bodies[opts.target as usize - 1];
        states.par_iter_mut().enumerate().try_for_each(|(si, s)| -> Result<()> {
            s.renderer.render(&world, &bodies, &mut s.render);
            let key = frame_key(opts.world.seed, si, f);
            opts.model.apply(&s.render, s.calib.intrinsics.fx, key, &mut s.rgb, &mut s.depth);
            let (w, h) = (opts.width, opts.height);
            let name = format!("{:04}", f + 1);
            let (a, b) = rayon::join(
                || -> Result<()> {
                    let bytes = encode_rgb(&s.rgb, w, h, opts.rgb, opts.jpeg_quality)?;
                    write(&s.dir.join("rgb").join(format!("{name}.{ext}")), &bytes)
                },
                || -> Result<()> {
                    let bytes = encode_depth(&s.depth, w, h)?;
                    write(&s.dir.join("depth").join(format!("{name}.png")), &bytes)
                },
            );
            a?;
            b?;
            let cov = s.renderer.coverage(target, &s.render);
            match extent(&s.render, target.id) {
                Some((r, n)) if n >= MIN_VISIBLE_PX => {
                    s.gt.push_str(&format!("{},{},{},{}\n", r[0] + 1, r[1] + 1, r[2] - r[0] + 1, r[3] - r[1] + 1));
                    s.labelled += 1;
                }
                _ => s.gt.push_str("0,0,0,0\n"),
            }
            s.occlusion.push_str(&format!("{},{},{},{:.4}\n", f + 1, cov.visible, cov.unoccluded, cov.fraction()));
            Ok(())
        })?;
        progress(f as u64 + 1);
    }
    for s in &states {
        write(&s.dir.join("groundtruth_rect.txt"), s.gt.as_bytes())?;
        write(&s.dir.join("occlusion.csv"), s.occlusion.as_bytes())?;
    }
    let mut file = std::fs::File::create(&tracks_path).map_err(|e| Error::io(&tracks_path, e))?;
    file.write_all(tracks.as_bytes()).map_err(|e| Error::io(&tracks_path, e))?;
    Ok(RecordSummary {
        frames: opts.world.frames,
        sensors: states.len(),
        labelled: states.iter().map(|s| s.labelled).collect(),
        seconds: start.elapsed().as_secs_f64(),
    })
}
