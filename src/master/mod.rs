//! The master system (issue 28): from the RGB-D sensors of a room to world targets with
//! identities. Per sensor, a depth background model gives foreground masks
//! (`background`); foreground pixels are back-projected through each sensor's
//! calibration and merged into one voxelised world cloud (`cloud`), clustered into
//! people with a 3D box, an image box per sensor and a covariance descriptor
//! (`cluster`), and tracked on the floor plane with Kalman filters and Hungarian
//! association (`tracking`). `mot` scores track files against ground truth (CLEAR MOT,
//! IDF1), `analytics` turns them into occupancy, activity, proximity and returns, and
//! `tracks` reads and writes them. [`run_recording`] drives a recording folder (the
//! `covtrack lab-sim` layout) frame by frame, reading ahead on a second thread.
//!
//! A cluster that holds the predictions of several recently seen tracks (children
//! standing close or crossing) is split among them by k-means on the floor plane started
//! at the predictions, so the Kalman prediction carries identities through a crossing of
//! children in the same clothes.

pub mod analytics;
pub mod background;
pub mod cloud;
pub mod cluster;
pub mod mot;
pub mod tracking;
pub mod tracks;

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::rgbd::SensorCalib;
use background::{depth_grid, Background, BackgroundConfig};
use cloud::{back_project, voxel_downsample, CloudConfig, Point};
use cluster::{detection, euclidean_clusters, image_box, ClusterConfig, Detection};
use tracking::{Tracker, TrackerConfig};
use tracks::TrackRow;

/// Settings of the whole master.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct MasterConfig {
    /// Every `stride`-th pixel in each direction is used (2 at 640x480).
    pub stride: usize,
    /// The background is learnt over the first `learn_frames` frames...
    pub learn_frames: usize,
    /// ...taking every `learn_step`-th.
    pub learn_step: usize,
    /// Split clusters holding several tracks' predictions.
    pub split: bool,
    /// Tracks seen within this many frames take part in splitting.
    pub split_misses: u32,
    /// Floor extent `[x, y]` (metres).
    pub room: [f64; 2],
    pub background: BackgroundConfig,
    pub cloud: CloudConfig,
    pub cluster: ClusterConfig,
    pub tracker: TrackerConfig,
}

impl Default for MasterConfig {
    fn default() -> Self {
        MasterConfig {
            stride: 2,
            learn_frames: 300,
            learn_step: 5,
            split: true,
            split_misses: 5,
            room: [6.0, 5.0],
            background: BackgroundConfig::default(),
            cloud: CloudConfig::default(),
            cluster: ClusterConfig::default(),
            tracker: TrackerConfig::default(),
        }
    }
}

/// One sensor of a recording.
#[derive(Clone, Debug)]
pub struct SensorRecording {
    pub dir: PathBuf,
    pub calib: SensorCalib,
    pub rgb: Vec<PathBuf>,
    pub depth: Vec<PathBuf>,
}

/// A recording folder: `sensorK/` folders with `calib.json`, `rgb/` and `depth/`, and
/// optionally `world.json` (room size and fps) and `world_tracks.csv` (ground truth).
#[derive(Clone, Debug)]
pub struct Recording {
    pub dir: PathBuf,
    pub sensors: Vec<SensorRecording>,
    pub frames: usize,
    pub room: Option<[f64; 2]>,
    pub fps: f64,
}

impl Recording {
    /// Opens `dir`, checking that every sensor has a calibration and as many colour as
    /// depth frames, and that the sensors agree on the frame count.
    pub fn open(dir: &Path) -> Result<Recording> {
        let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
        let mut names: Vec<String> = rd
            .filter_map(|e| e.ok())
            .filter(|e| e.path().is_dir())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with("sensor"))
            .collect();
        names.sort_by_key(|n| (n.len(), n.clone()));
        if names.is_empty() {
            return Err(Error::sequence(dir, "no sensorK/ folders (a covtrack lab-sim recording)"));
        }
        let mut sensors = Vec::new();
        for n in names {
            let sd = dir.join(&n);
            let cp = sd.join("calib.json");
            if !cp.is_file() {
                return Err(Error::sequence(&cp, "missing calib.json (the sensor's calibration)"));
            }
            let calib = SensorCalib::load(&cp)?;
            let rgb = crate::sequence::list_frames(&sd.join("rgb"))?;
            let depth = crate::sequence::list_frames(&sd.join("depth"))?;
            if rgb.len() != depth.len() {
                return Err(Error::sequence(
                    &sd,
                    format!("{} colour frames but {} depth frames", rgb.len(), depth.len()),
                ));
            }
            sensors.push(SensorRecording { dir: sd, calib, rgb, depth });
        }
        let frames = sensors[0].depth.len();
        for s in &sensors[1..] {
            if s.depth.len() != frames {
                return Err(Error::sequence(
                    &s.dir,
                    format!("{} frames, but {} has {frames}", s.depth.len(), sensors[0].dir.display()),
                ));
            }
        }
        if sensors.len() > 8 {
            return Err(Error::sequence(dir, format!("{} sensors: at most 8", sensors.len())));
        }
        let wj = dir.join("world.json");
        let (room, fps) = if wj.is_file() {
            let (r, f) = analytics::room_of(&wj)?;
            (Some(r), f)
        } else {
            (None, sensors[0].calib.fps)
        };
        Ok(Recording { dir: dir.to_path_buf(), sensors, frames, room, fps })
    }

    /// The ground truth beside the recording, if any.
    pub fn ground_truth(&self) -> Option<PathBuf> {
        Some(self.dir.join("world_tracks.csv")).filter(|p| p.is_file())
    }
}

/// One sensor's decoded frame: raw depth (u16, 0 = hole) and RGB8 colour (may be empty).
#[derive(Clone, Debug)]
pub struct SensorFrame {
    pub width: usize,
    pub height: usize,
    pub depth: Vec<u16>,
    pub rgb: Vec<u8>,
}

/// Decodes frame `i` (0-based) of sensor `s`; with `colour` false only the depth.
pub fn load_frame(rec: &Recording, s: usize, i: usize, colour: bool) -> Result<SensorFrame> {
    let sr = &rec.sensors[s];
    let (w, h, depth) = crate::sequence::load_depth(&sr.depth[i])?;
    let k = &sr.calib.intrinsics;
    if (k.width, k.height) != (w, h) {
        return Err(Error::sequence(
            &sr.depth[i],
            format!("depth frame is {w}x{h}, calib.json says {}x{}", k.width, k.height),
        ));
    }
    let rgb = if colour {
        let f = crate::sequence::load_image(&sr.rgb[i])?;
        if (f.width, f.height) != (w, h) {
            return Err(Error::sequence(
                &sr.rgb[i],
                format!("colour frame is {}x{}, depth is {w}x{h}", f.width, f.height),
            ));
        }
        f.rgb
    } else {
        Vec::new()
    };
    Ok(SensorFrame { width: w as usize, height: h as usize, depth, rgb })
}

/// One target in one frame: what `--emit` streams (`x, y` on the floor, `z` the point
/// to aim at: the body's centroid height).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Target {
    pub frame: usize,
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub height: f64,
    pub vx: f64,
    pub vy: f64,
    /// Frames since the last cluster (0: seen in this frame).
    pub coasting: u32,
    /// The target's box in each sensor's image `[x, y, w, h]`, `None` out of view.
    pub boxes: Vec<Option<[f64; 4]>>,
}

impl Target {
    pub fn row(&self) -> TrackRow {
        TrackRow { frame: self.frame, id: self.id, x: self.x, y: self.y, z: self.z, height: self.height }
    }
}

/// What one frame gave.
#[derive(Clone, Debug)]
pub struct FrameResult {
    pub frame: usize,
    pub targets: Vec<Target>,
    pub detections: Vec<Detection>,
    /// Foreground points before and after the voxel grid.
    pub points: usize,
    pub voxels: usize,
}

/// The master: background models, the cloud and the tracker, one frame at a time.
pub struct Master {
    pub config: MasterConfig,
    pub calibs: Vec<SensorCalib>,
    pub backgrounds: Vec<Background>,
    pub tracker: Tracker,
    frame: usize,
}

impl Master {
    /// Learns each sensor's background from `learning[s]` (depth frames of sensor `s`).
    pub fn new(config: MasterConfig, calibs: Vec<SensorCalib>, learning: &[Vec<SensorFrame>]) -> Result<Master> {
        if calibs.is_empty() || learning.len() != calibs.len() || learning.iter().any(|l| l.is_empty()) {
            return Err(Error::input("master: every sensor needs a calibration and learning frames"));
        }
        if config.stride == 0 {
            return Err(Error::input("master: --stride must be at least 1"));
        }
        let backgrounds = learning
            .par_iter()
            .zip(&calibs)
            .map(|(frames, cal)| {
                let (w, h) = (frames[0].width, frames[0].height);
                let grids: Vec<Vec<f32>> =
                    frames.iter().map(|f| depth_grid(&f.depth, w, h, config.stride, cal)).collect();
                Background::learn(&grids, w.div_ceil(config.stride), h.div_ceil(config.stride), &config.background)
            })
            .collect();
        let tracker = Tracker::new(config.tracker.clone());
        Ok(Master { config, calibs, backgrounds, tracker, frame: 0 })
    }

    /// The merged, voxelised foreground cloud of one frame of every sensor.
    pub fn cloud(&mut self, frames: &[SensorFrame]) -> (usize, Vec<Point>) {
        let cfg = &self.config;
        let parts: Vec<Vec<Point>> = self
            .backgrounds
            .par_iter_mut()
            .zip(frames)
            .zip(&self.calibs)
            .enumerate()
            .map(|(s, ((bg, f), cal))| {
                let z = depth_grid(&f.depth, f.width, f.height, cfg.stride, cal);
                let mask = bg.foreground(&z);
                let mut pts = Vec::new();
                back_project(&mask, &z, bg.width, cfg.stride, &f.rgb, f.width, cal, s, cfg.room, &cfg.cloud, &mut pts);
                pts
            })
            .collect();
        let all: Vec<Point> = parts.concat();
        (all.len(), voxel_downsample(&all, cfg.cloud.voxel))
    }

    /// One frame of every sensor (in sensor order) to targets.
    pub fn step(&mut self, frames: &[SensorFrame]) -> Result<FrameResult> {
        if frames.len() != self.calibs.len() {
            return Err(Error::input(format!(
                "master: {} sensor frames for {} sensors",
                frames.len(),
                self.calibs.len()
            )));
        }
        self.frame += 1;
        let (points, cloud) = self.cloud(frames);
        let cc = &self.config.cluster;
        let mut clusters = euclidean_clusters(&cloud, cc.tolerance, cc.min_points);
        if self.config.split {
            let preds = self.tracker.predictions(self.config.split_misses);
            clusters = split_clusters(&cloud, clusters, &preds, cc.min_points);
        }
        let mut detections: Vec<Detection> =
            clusters.iter().map(|c| detection(&cloud, c, &self.calibs, cc)).filter(|d| d.top >= cc.min_top).collect();
        detections.sort_by(|a, b| (a.x, a.y).partial_cmp(&(b.x, b.y)).unwrap_or(std::cmp::Ordering::Equal));
        let states = self.tracker.step(&detections);
        let targets = states
            .iter()
            .map(|s| {
                let (min, max) = ([s.x - 0.2, s.y - 0.2, 0.0], [s.x + 0.2, s.y + 0.2, s.height.max(0.3)]);
                Target {
                    frame: self.frame,
                    id: s.id,
                    x: s.x,
                    y: s.y,
                    z: s.z,
                    height: s.height,
                    vx: s.vx,
                    vy: s.vy,
                    coasting: s.misses,
                    boxes: self.calibs.iter().map(|c| image_box(c, min, max)).collect(),
                }
            })
            .collect();
        Ok(FrameResult { frame: self.frame, targets, detections, points, voxels: cloud.len() })
    }
}

/// Splits each cluster that holds two or more of `preds` (floor positions, within the
/// cluster's footprint grown by 0.15 m, at least 0.2 m apart) among them by k-means on
/// the floor plane started at the predictions; a split leaving a part under
/// `min_points / 2` points is not made.
pub fn split_clusters(
    points: &[Point],
    clusters: Vec<Vec<usize>>,
    preds: &[[f64; 2]],
    min_points: usize,
) -> Vec<Vec<usize>> {
    let mut out = Vec::new();
    for c in clusters {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for &i in &c {
            for k in 0..2 {
                lo[k] = lo[k].min(points[i].p[k]);
                hi[k] = hi[k].max(points[i].p[k]);
            }
        }
        let mut inside: Vec<[f64; 2]> =
            preds.iter().copied().filter(|p| (0..2).all(|k| p[k] >= lo[k] - 0.15 && p[k] <= hi[k] + 0.15)).collect();
        // drop predictions too close to an earlier one
        let mut kept: Vec<[f64; 2]> = Vec::new();
        for p in inside.drain(..) {
            if kept.iter().all(|q| (p[0] - q[0]).hypot(p[1] - q[1]) >= 0.2) {
                kept.push(p);
            }
        }
        if kept.len() < 2 {
            out.push(c);
            continue;
        }
        let mut centres = kept;
        let mut label = vec![0usize; c.len()];
        for _ in 0..6 {
            for (l, &i) in label.iter_mut().zip(&c) {
                let p = points[i].p;
                *l = (0..centres.len())
                    .min_by(|&a, &b| {
                        let da = (p[0] - centres[a][0]).powi(2) + (p[1] - centres[a][1]).powi(2);
                        let db = (p[0] - centres[b][0]).powi(2) + (p[1] - centres[b][1]).powi(2);
                        da.total_cmp(&db)
                    })
                    .unwrap_or(0);
            }
            let mut sum = vec![[0.0f64; 3]; centres.len()];
            for (&l, &i) in label.iter().zip(&c) {
                sum[l][0] += points[i].p[0];
                sum[l][1] += points[i].p[1];
                sum[l][2] += 1.0;
            }
            for (cen, s) in centres.iter_mut().zip(&sum) {
                if s[2] > 0.0 {
                    *cen = [s[0] / s[2], s[1] / s[2]];
                }
            }
        }
        let mut parts = vec![Vec::new(); centres.len()];
        for (&l, &i) in label.iter().zip(&c) {
            parts[l].push(i);
        }
        if parts.iter().all(|p| p.len() >= min_points / 2) {
            out.extend(parts);
        } else {
            out.push(c);
        }
    }
    out
}

/// What [`run_recording`] did.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct RunSummary {
    pub dir: String,
    pub sensors: usize,
    pub frames: usize,
    pub width: u32,
    pub height: u32,
    pub learn_seconds: f64,
    /// Seconds for the frames (decoding included, on the read-ahead thread).
    pub seconds: f64,
    pub fps: f64,
    /// Seconds of the master's own work per frame (decoding excluded), mean.
    pub process_ms: f64,
    pub targets: usize,
    pub ids: usize,
    pub mean_points: f64,
    pub mean_voxels: f64,
    pub mean_detections: f64,
    pub config: MasterConfig,
}

/// Runs the master over `rec` (its first `limit` frames if given): learns the
/// backgrounds, then calls `on_frame` with every frame's result in order. With
/// `realtime`, frames are paced at the recording's fps.
pub fn run_recording(
    rec: &Recording,
    mut config: MasterConfig,
    limit: Option<usize>,
    realtime: bool,
    on_frame: &mut dyn FnMut(&FrameResult) -> Result<()>,
) -> Result<(RunSummary, Vec<TrackRow>)> {
    let n = limit.unwrap_or(rec.frames).min(rec.frames);
    if n == 0 {
        return Err(Error::sequence(&rec.dir, "no frames to run"));
    }
    if let Some(r) = rec.room {
        config.room = r;
    }
    config.tracker.fps = rec.fps;
    let t0 = std::time::Instant::now();
    let learn: Vec<usize> = (0..config.learn_frames.min(n).max(1)).step_by(config.learn_step.max(1)).collect();
    let learning: Vec<Vec<SensorFrame>> = (0..rec.sensors.len())
        .map(|s| learn.par_iter().map(|&i| load_frame(rec, s, i, false)).collect::<Result<Vec<_>>>())
        .collect::<Result<_>>()?;
    let calibs: Vec<SensorCalib> = rec.sensors.iter().map(|s| s.calib.clone()).collect();
    let mut master = Master::new(config.clone(), calibs, &learning)?;
    drop(learning);
    let learn_seconds = t0.elapsed().as_secs_f64();
    let t1 = std::time::Instant::now();
    let mut rows = Vec::new();
    let (mut busy, mut pts, mut vox, mut dets) = (0.0, 0usize, 0usize, 0usize);
    let (tx, rx) = crossbeam_channel::bounded::<Result<Vec<SensorFrame>>>(3);
    std::thread::scope(|scope| -> Result<()> {
        scope.spawn(move || {
            for i in 0..n {
                let f: Result<Vec<SensorFrame>> =
                    (0..rec.sensors.len()).into_par_iter().map(|s| load_frame(rec, s, i, true)).collect();
                let stop = f.is_err();
                if tx.send(f).is_err() || stop {
                    break;
                }
            }
        });
        for i in 0..n {
            let frames = rx.recv().map_err(|_| Error::input("master: the frame reader stopped"))??;
            let t = std::time::Instant::now();
            let r = master.step(&frames)?;
            busy += t.elapsed().as_secs_f64();
            pts += r.points;
            vox += r.voxels;
            dets += r.detections.len();
            rows.extend(r.targets.iter().map(Target::row));
            on_frame(&r)?;
            if realtime {
                let due = std::time::Duration::from_secs_f64((i + 1) as f64 / rec.fps);
                if let Some(wait) = due.checked_sub(t1.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
        }
        drop(rx);
        Ok(())
    })?;
    let seconds = t1.elapsed().as_secs_f64();
    let mut ids: Vec<u32> = rows.iter().map(|r| r.id).collect();
    ids.sort_unstable();
    ids.dedup();
    let k = &rec.sensors[0].calib.intrinsics;
    Ok((
        RunSummary {
            dir: rec.dir.display().to_string(),
            sensors: rec.sensors.len(),
            frames: n,
            width: k.width,
            height: k.height,
            learn_seconds,
            seconds,
            fps: n as f64 / seconds.max(1e-9),
            process_ms: busy * 1000.0 / n as f64,
            targets: rows.len(),
            ids: ids.len(),
            mean_points: pts as f64 / n as f64,
            mean_voxels: vox as f64 / n as f64,
            mean_detections: dets as f64 / n as f64,
            config: master.config.clone(),
        },
        rows,
    ))
}
