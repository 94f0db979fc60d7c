//! The region-covariance tracker: public API ([`Tracker`], [`TrackerConfig`],
//! [`StepResult`]) and the two modes behind it.
//! * [`Mode::Original`] (`original.rs`): the reference algorithm of the original work,
//!   unchanged (fixed first-frame model, small search region, three scales).
//! * [`Mode::Improved`] (`improved.rs`, the default): SPD-manifold model update,
//!   part-based distance, coarse-to-fine search over more scales, re-detection after a
//!   poor match. Settings in [`ImprovedConfig`].
//!
//! Both modes report a per-frame confidence and a tracking/lost/recovered state
//! ([`Confidence`]); in the original mode these are only reported and change no box.
//! All covariance work goes through the [`CovEngine`], so both modes run on every backend.
//! `eval.rs` holds the `eval-all` subcommand (per-sequence accuracy/speed table).

pub mod improved;
pub mod original;

pub use improved::ImprovedConfig;
pub use original::{argmin, candidate_windows, min_window_ok, predict_centre, validate_box};

use crate::distance::{Metric, Model};
use crate::engine::CovEngine;
use crate::error::{Error, Result};
use crate::features::{FeatureSet, Frame};
use crate::geometry::BBox;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::str::FromStr;
use std::time::Instant;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Predict {
    /// no motion model: search around the last centre
    None,
    /// `c_{t+1} = 2 c_t - c_{t-1}`
    #[default]
    Linear,
    /// least-squares quadratic through the last 4 centres, extrapolated one step
    Poly2,
}

impl FromStr for Predict {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "none" => Ok(Predict::None),
            "linear" => Ok(Predict::Linear),
            "poly2" => Ok(Predict::Poly2),
            _ => Err(format!("unknown predictor '{s}' (none, linear, poly2)")),
        }
    }
}

/// Which tracking algorithm runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// the original work's tracker (reference; boxes kept unchanged by regression test)
    Original,
    /// model update, parts, coarse-to-fine multi-scale search, re-detection
    #[default]
    Improved,
}

impl FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "original" => Ok(Mode::Original),
            "improved" => Ok(Mode::Improved),
            _ => Err(format!("unknown mode '{s}' (original, improved)")),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackerConfig {
    pub features: FeatureSet,
    pub metric: Metric,
    /// grid step of candidate positions, px (improved mode: the fine grid's step)
    pub step: u32,
    /// motion predictor of the original mode
    pub predict: Predict,
    /// size factors of the candidate windows relative to the last box (original mode)
    pub scales: Vec<f64>,
    /// search region = this factor x the last box, around the prediction (both modes;
    /// the improved mode grows it while the target is lost)
    pub search_factor: f64,
    #[serde(default)]
    pub mode: Mode,
    /// settings of the improved mode and of the confidence/lost state (both modes)
    #[serde(default)]
    pub improved: ImprovedConfig,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            features: FeatureSet::all(),
            metric: Metric::Jbld,
            step: 2,
            predict: Predict::Linear,
            scales: vec![0.95, 1.0, 1.05],
            search_factor: 2.0,
            mode: Mode::default(),
            improved: ImprovedConfig::default(),
        }
    }
}

impl TrackerConfig {
    /// The original work's tracker with its default settings.
    pub fn original() -> TrackerConfig {
        TrackerConfig { mode: Mode::Original, ..TrackerConfig::default() }
    }

    /// Checks every setting; errors name the offending value.
    pub fn validate(&self) -> Result<()> {
        if self.features.is_empty() {
            return Err(Error::input("empty feature set"));
        }
        if self.scales.is_empty() || self.scales.iter().any(|s| !(*s > 0.0) || !s.is_finite()) {
            return Err(Error::input(format!("invalid scales {:?}", self.scales)));
        }
        if !(self.search_factor >= 1.0) || !self.search_factor.is_finite() {
            return Err(Error::input(format!("search factor {} must be at least 1", self.search_factor)));
        }
        self.improved.validate()
    }
}

/// Tracking state of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum TrackState {
    /// the match is good enough
    #[default]
    Tracking,
    /// the best match is far worse than the recent accepted ones (occlusion, target gone)
    Lost,
    /// the first good match after one or more lost frames
    Recovered,
}

impl TrackState {
    pub fn name(self) -> &'static str {
        match self {
            TrackState::Tracking => "tracking",
            TrackState::Lost => "lost",
            TrackState::Recovered => "recovered",
        }
    }
}

/// Result of one tracked frame.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StepResult {
    pub bbox: BBox,
    /// distance of the chosen window to the model
    pub distance: f64,
    pub candidates: usize,
    /// tracking time of this frame (features, integrals, search, distances), s
    pub seconds: f64,
    /// match quality in (0, 1]: 1 when the distance is at most the recent accepted
    /// distances' median, `1 / ratio` above it (see [`Confidence`])
    pub confidence: f64,
    pub state: TrackState,
    /// whether the frame's descriptor was taken into the model (improved mode)
    pub model_updated: bool,
}

/// Per-frame confidence and lost/recovered state from the match distance: the ratio
/// `r = distance / reference`, with the reference the median of the best distances of
/// the last `ref_window` frames that were not lost (the first frames are accepted as
/// they come). `r <= accept_ratio`: accepted (may update the model); `r > lost_ratio`:
/// lost; while lost, `r <= recover_ratio` recovers. After `lost_timeout` lost frames in
/// a row the reference is rebuilt from the frames that follow (the appearance has
/// changed for good, or the target is gone). Confidence = `min(1, 1 / r)`.
#[derive(Clone, Debug)]
pub struct Confidence {
    hist: VecDeque<f64>,
    ref_window: usize,
    accept_ratio: f64,
    lost_ratio: f64,
    recover_ratio: f64,
    lost_timeout: usize,
    /// lower bound on the reference set by the tracker from the frame's distance
    /// spread (so a noise-free match does not make every later change look lost)
    floor: f64,
    /// consecutive lost frames so far
    pub lost_frames: usize,
}

/// What [`Confidence::assess`] says about one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Assessment {
    pub ratio: f64,
    pub confidence: f64,
    pub state: TrackState,
    /// good enough to update the model and the reference
    pub accept: bool,
}

const WARMUP: usize = 3;
/// smallest reference distance (a static scene must not make every change look lost)
const REF_FLOOR: f64 = 1e-6;

impl Confidence {
    pub fn new(c: &ImprovedConfig) -> Confidence {
        Confidence {
            hist: VecDeque::new(),
            ref_window: c.ref_window.max(1),
            accept_ratio: c.accept_ratio,
            lost_ratio: c.lost_ratio,
            recover_ratio: c.recover_ratio,
            lost_timeout: c.lost_timeout,
            floor: REF_FLOOR,
            lost_frames: 0,
        }
    }

    /// Median of the recent accepted distances (None before any).
    pub fn reference(&self) -> Option<f64> {
        if self.hist.is_empty() {
            return None;
        }
        let mut v: Vec<f64> = self.hist.iter().copied().collect();
        v.sort_by(|a, b| a.total_cmp(b));
        let n = v.len();
        let m = if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) };
        Some(m.max(self.floor))
    }

    /// Sets the reference's lower bound (e.g. a small fraction of the median distance
    /// of the frame's candidates: how far "background" is from the model).
    pub fn set_floor(&mut self, floor: f64) {
        if floor.is_finite() {
            self.floor = floor.max(REF_FLOOR);
        }
    }

    /// Ratio to the reference without changing any state.
    pub fn ratio(&self, distance: f64) -> f64 {
        match self.reference() {
            Some(r) if self.hist.len() >= WARMUP => distance.max(0.0) / r,
            _ => 1.0,
        }
    }

    /// Assesses one frame's best distance and updates the state.
    pub fn assess(&mut self, distance: f64) -> Assessment {
        let ratio = if distance.is_finite() { self.ratio(distance) } else { f64::INFINITY };
        let confidence = if ratio <= 1.0 { 1.0 } else { 1.0 / ratio };
        let was_lost = self.lost_frames > 0;
        let state = if was_lost {
            if ratio <= self.recover_ratio {
                TrackState::Recovered
            } else {
                TrackState::Lost
            }
        } else if ratio > self.lost_ratio {
            TrackState::Lost
        } else {
            TrackState::Tracking
        };
        if state == TrackState::Lost {
            self.lost_frames += 1;
            if self.lost_timeout > 0 && self.lost_frames >= self.lost_timeout {
                // give up on the old reference: rebuild it from the next frames
                self.hist.clear();
                self.lost_frames = 0;
            }
        } else {
            self.lost_frames = 0;
        }
        let accept = state != TrackState::Lost && ratio <= self.accept_ratio;
        if state != TrackState::Lost && distance.is_finite() {
            self.hist.push_back(distance.max(0.0));
            if self.hist.len() > self.ref_window {
                self.hist.pop_front();
            }
        }
        Assessment { ratio, confidence, state, accept }
    }
}

#[derive(Clone)]
enum Inner {
    Original(original::OriginalState),
    Improved(Box<improved::ImprovedState>),
}

/// The covariance tracker (either mode).
#[derive(Clone)]
pub struct Tracker {
    pub cfg: TrackerConfig,
    /// the current whole-box model (improved mode: normalised to a unit-size box when
    /// `normalise_xy` is on)
    pub model: Model,
    pub bbox: BBox,
    conf: Confidence,
    inner: Inner,
}

impl Tracker {
    /// Builds the model from `init` on the first frame.
    pub fn new(cfg: TrackerConfig, engine: &mut dyn CovEngine, frame: &Frame, init: BBox) -> Result<Tracker> {
        cfg.validate()?;
        let conf = Confidence::new(&cfg.improved);
        let (model, bbox, inner) = match cfg.mode {
            Mode::Original => {
                let s = original::OriginalState::new(&cfg, engine, frame, init)?;
                (s.model.clone(), s.bbox, Inner::Original(s))
            }
            Mode::Improved => {
                let s = improved::ImprovedState::new(&cfg, engine, frame, init)?;
                (s.whole_model().clone(), s.bbox, Inner::Improved(Box::new(s)))
            }
        };
        Ok(Tracker { cfg, model, bbox, conf, inner })
    }

    /// Tracks one frame.
    pub fn step(&mut self, engine: &mut dyn CovEngine, frame: &Frame) -> Result<StepResult> {
        let t0 = Instant::now();
        let (bbox, distance, candidates, a, updated) = match &mut self.inner {
            Inner::Original(s) => {
                let r = s.step(&self.cfg, engine, frame)?;
                let a = self.conf.assess(r.distance);
                (r.bbox, r.distance, r.candidates, a, false)
            }
            Inner::Improved(s) => {
                let r = s.step(&self.cfg, &mut self.conf, engine, frame)?;
                if r.model_updated {
                    self.model = s.whole_model().clone();
                }
                (r.bbox, r.distance, r.candidates, r.assessment, r.model_updated)
            }
        };
        self.bbox = bbox;
        Ok(StepResult {
            bbox,
            distance,
            candidates,
            seconds: t0.elapsed().as_secs_f64(),
            confidence: a.confidence,
            state: a.state,
            model_updated: updated,
        })
    }

    /// Replaces the whole-box model (e.g. to keep the first frame's model when a tracker
    /// is re-seated after a camera move). The `model` field is a copy for reading:
    /// assign through this method, which also updates the state that scores windows.
    /// In improved mode only the whole-box part is replaced (the part models stay).
    pub fn set_model(&mut self, m: Model) {
        match &mut self.inner {
            Inner::Original(s) => s.model = m.clone(),
            Inner::Improved(s) => s.set_whole_model(m.clone()),
        }
        self.model = m;
    }

    /// Moves the tracker to `b` in `frame` (after a camera move), keeping what it has
    /// learned: the models (every part in improved mode, with their history) and the
    /// confidence reference. A box that does not fit the frame is an error and
    /// changes nothing.
    pub fn reseat(&mut self, frame: &Frame, b: BBox) -> Result<()> {
        match &mut self.inner {
            Inner::Original(s) => s.reseat(&self.cfg, frame, b)?,
            Inner::Improved(s) => s.reseat(frame, b)?,
        }
        self.bbox = match &self.inner {
            Inner::Original(s) => s.bbox,
            Inner::Improved(s) => s.bbox,
        };
        Ok(())
    }

    /// Consecutive lost frames so far (0 while tracking).
    pub fn lost_frames(&self) -> usize {
        self.conf.lost_frames
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> ImprovedConfig {
        ImprovedConfig {
            accept_ratio: 1.5,
            lost_ratio: 3.0,
            recover_ratio: 1.5,
            ref_window: 5,
            ..ImprovedConfig::default()
        }
    }

    #[test]
    fn confidence_marks_lost_then_recovered() {
        let mut c = Confidence::new(&cfg());
        for _ in 0..5 {
            let a = c.assess(1.0);
            assert_eq!(a.state, TrackState::Tracking);
            assert!(a.accept && a.confidence == 1.0);
        }
        assert_eq!(c.reference(), Some(1.0));
        // a poor match that is not yet lost: tracked but not accepted
        let a = c.assess(2.0);
        assert_eq!((a.state, a.accept), (TrackState::Tracking, false));
        assert!((a.confidence - 0.5).abs() < 1e-12);
        let a = c.assess(4.0);
        assert_eq!(a.state, TrackState::Lost);
        assert!(!a.accept && a.confidence < 0.3);
        // still poor: lost; the reference is unchanged by lost frames
        assert_eq!(c.assess(2.0).state, TrackState::Lost);
        assert_eq!(c.lost_frames, 2);
        assert_eq!(c.reference(), Some(1.0));
        let a = c.assess(1.2);
        assert_eq!(a.state, TrackState::Recovered);
        assert!(a.accept);
        assert_eq!(c.lost_frames, 0);
        assert_eq!(c.assess(1.0).state, TrackState::Tracking);
        // NaN/inf distance is lost, never accepted
        let a = c.assess(f64::INFINITY);
        assert_eq!(a.state, TrackState::Lost);
        assert_eq!(a.confidence, 0.0);
    }

    #[test]
    fn config_validation_names_the_value() {
        let mut c = TrackerConfig::default();
        assert!(c.validate().is_ok());
        c.search_factor = 0.5;
        assert!(c.validate().unwrap_err().to_string().contains("0.5"));
        let mut c = TrackerConfig::default();
        c.improved.scale_ratio = 0.9;
        assert!(c.validate().unwrap_err().to_string().contains("0.9"));
        assert_eq!("original".parse::<Mode>(), Ok(Mode::Original));
        assert!("fast".parse::<Mode>().is_err());
    }
}
