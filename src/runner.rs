//! Runs a tracker over a whole sequence: frames decoded ahead on another thread (or in
//! blocks between stretches of tracking, for benchmarks), per-frame tracking time
//! (decode excluded and reported separately), metrics against ground truth, and the
//! JSON report. A bad frame stops the run with an error naming it,
//! and the report keeps every frame tracked before it (`complete: false`).

use crate::engine::CovEngine;
use crate::error::{Error, Result};
use crate::geometry::BBox;
use crate::metrics::{evaluate, Metrics};
use crate::sequence::Sequence;
use crate::tracker::{TrackState, Tracker, TrackerConfig};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FrameRecord {
    pub frame: usize,
    pub bbox: BBox,
    /// tracking seconds (0 for the initial frame, where only the model is built)
    pub seconds: f64,
    pub decode_seconds: f64,
    pub distance: f64,
    pub candidates: usize,
    /// match quality in (0, 1] (1 on the initial frame), see `tracker::Confidence`
    #[serde(default = "one")]
    pub confidence: f64,
    /// tracking / lost / recovered
    #[serde(default)]
    pub state: TrackState,
    /// whether this frame's descriptor was taken into the model
    #[serde(default)]
    pub model_updated: bool,
}

fn one() -> f64 {
    1.0
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrackReport {
    pub sequence: String,
    pub features: String,
    pub config: TrackerConfig,
    pub backend: String,
    pub device: String,
    /// frames in the output (the initial frame included)
    pub frames: usize,
    /// tracking throughput: tracked frames / total tracking time (decode excluded)
    pub fps: f64,
    /// mean computation time per tracked frame, s (decode excluded)
    pub mct_seconds: f64,
    /// total decode time, s
    pub decode_seconds: f64,
    pub model_seconds: f64,
    pub metrics: Option<Metrics>,
    pub complete: bool,
    pub error: Option<String>,
    /// peak resident memory of the process at the end of the run, MB (Linux)
    pub peak_rss_mb: Option<f64>,
    /// frames marked lost
    #[serde(default)]
    pub lost_frames: usize,
    /// lost -> recovered transitions
    #[serde(default)]
    pub recoveries: usize,
    /// mean per-frame confidence over the tracked frames
    #[serde(default)]
    pub mean_confidence: f64,
    pub per_frame: Vec<FrameRecord>,
}

impl TrackReport {
    pub fn boxes(&self) -> Vec<Option<BBox>> {
        self.per_frame.iter().map(|r| Some(r.bbox)).collect()
    }
}

/// Options of a run beyond the tracker's configuration.
#[derive(Default)]
pub struct RunOptions<'a> {
    /// initial box (else the first ground-truth box)
    pub init: Option<BBox>,
    /// called after each frame with (index, frame, result box)
    #[allow(clippy::type_complexity)]
    pub on_frame: Option<&'a mut dyn FnMut(usize, &crate::image::Frame, &BBox) -> Result<()>>,
    pub progress: bool,
    /// decode [`PRELOAD_BLOCK`] frames at a time, between stretches of tracking,
    /// instead of on a thread alongside it (benchmarks: no decoder competes for the
    /// cores while tracking is timed); memory holds one block
    pub preload: bool,
    /// frames decoded beforehand (benchmarks repeating a run: decoded once); used
    /// instead of reading `seq`
    pub decoded: Option<&'a [crate::sequence::DecodedFrame]>,
}

/// Frames decoded at a time with [`RunOptions::preload`].
pub const PRELOAD_BLOCK: usize = 32;

/// Tracks `seq` from its first frame. Errors in the set-up (no initial box, bad box)
/// are returned as `Err`; a frame that fails mid-run ends the run with a partial report.
pub fn run_sequence(
    seq: &Sequence,
    cfg: &TrackerConfig,
    engine: &mut dyn CovEngine,
    mut opts: RunOptions,
) -> Result<TrackReport> {
    cfg.features.check_input(seq.has_depth(), &seq.path.display().to_string())?;
    let init = opts.init.or_else(|| seq.initial_box()).ok_or_else(|| {
        Error::input(format!(
            "{}: no initial box: give --init x,y,w,h (the sequence has no labelled first frame)",
            seq.path.display()
        ))
    })?;
    use std::borrow::Cow;
    let mut reader: Box<dyn Iterator<Item = Result<Cow<'_, crate::sequence::DecodedFrame>>>> =
        if let Some(d) = opts.decoded.take() {
            Box::new(d.iter().map(|f| Ok(Cow::Borrowed(f))))
        } else if opts.preload {
            Box::new(seq.block_reader(PRELOAD_BLOCK)?.map(|r| r.map(Cow::Owned)))
        } else {
            Box::new(seq.reader()?.map(|r| r.map(Cow::Owned)))
        };
    let first = reader.next().ok_or_else(|| Error::file(&seq.path, None, "sequence has no frames"))??;
    let t = std::time::Instant::now();
    let mut tracker = Tracker::new(cfg.clone(), engine, &first.frame, init)
        .map_err(|e| Error::input(format!("{}: frame 1: {e}", seq.path.display())))?;
    let model_seconds = t.elapsed().as_secs_f64();
    let mut per_frame = vec![FrameRecord {
        frame: 1,
        bbox: tracker.bbox,
        seconds: 0.0,
        decode_seconds: first.decode_seconds,
        distance: 0.0,
        candidates: 1,
        confidence: 1.0,
        state: TrackState::Tracking,
        model_updated: false,
    }];
    if let Some(cb) = opts.on_frame.as_mut() {
        cb(0, &first.frame, &tracker.bbox)?;
    }
    let bar = if opts.progress {
        crate::progress_bar(seq.len().map(|n| n as u64), "tracking")
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.inc(1);
    let mut error = None;
    for item in reader {
        let df = match item {
            Ok(f) => f,
            Err(e) => {
                error = Some(e.to_string());
                break;
            }
        };
        match tracker.step(engine, &df.frame) {
            Ok(r) => {
                per_frame.push(FrameRecord {
                    frame: df.index + 1,
                    bbox: r.bbox,
                    seconds: r.seconds,
                    decode_seconds: df.decode_seconds,
                    distance: r.distance,
                    candidates: r.candidates,
                    confidence: r.confidence,
                    state: r.state,
                    model_updated: r.model_updated,
                });
                if let Some(cb) = opts.on_frame.as_mut() {
                    if let Err(e) = cb(df.index, &df.frame, &r.bbox) {
                        error = Some(e.to_string());
                        break;
                    }
                }
            }
            Err(e) => {
                error = Some(format!("frame {}: {e}", df.index + 1));
                break;
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let tracked: Vec<&FrameRecord> = per_frame.iter().skip(1).collect();
    let total: f64 = tracked.iter().map(|r| r.seconds).sum();
    let mct = if tracked.is_empty() { 0.0 } else { total / tracked.len() as f64 };
    let metrics = seq.ground_truth.as_ref().map(|gt| {
        let boxes: Vec<Option<BBox>> = per_frame.iter().map(|r| Some(r.bbox)).collect();
        evaluate(&boxes, &gt[..boxes.len().min(gt.len())])
    });
    let complete = error.is_none() && seq.len().is_none_or(|n| n == per_frame.len());
    Ok(TrackReport {
        sequence: seq.name.clone(),
        features: cfg.features.to_string(),
        config: cfg.clone(),
        backend: engine.backend().to_string(),
        device: engine.device(),
        frames: per_frame.len(),
        fps: if total > 0.0 { tracked.len() as f64 / total } else { 0.0 },
        mct_seconds: mct,
        decode_seconds: per_frame.iter().map(|r| r.decode_seconds).sum(),
        model_seconds,
        metrics,
        complete,
        error,
        peak_rss_mb: peak_rss_mb(),
        lost_frames: tracked.iter().filter(|r| r.state == TrackState::Lost).count(),
        recoveries: tracked.iter().filter(|r| r.state == TrackState::Recovered).count(),
        mean_confidence: if tracked.is_empty() {
            1.0
        } else {
            tracked.iter().map(|r| r.confidence).sum::<f64>() / tracked.len() as f64
        },
        per_frame,
    })
}

/// Peak resident set size of this process (VmHWM), MB; `None` off Linux.
pub fn peak_rss_mb() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}
