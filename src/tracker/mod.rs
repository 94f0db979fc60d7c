//! The region-covariance tracker: [`Tracker`] (one track over frames, either mode) and
//! [`StepResult`]; the pieces live in their own files:
//! * `config.rs`: [`TrackerConfig`], [`Mode`], [`Predict`];
//! * `confidence.rs`: [`Confidence`], the per-frame tracking/lost/recovered assessment;
//! * `original.rs` ([`Mode::Original`]): the reference algorithm of the original work,
//!   unchanged (fixed first-frame model, small search region, three scales);
//! * `improved/` ([`Mode::Improved`], the default): SPD-manifold model update,
//!   part-based distance, coarse-to-fine search over more scales, re-detection after a
//!   poor match. Settings in [`ImprovedConfig`].
//!
//! Both modes report a per-frame confidence and state; in the original mode these are
//! only reported and change no box. All covariance work goes through the [`CovEngine`],
//! so both modes run on every backend. Evaluation over many sequences is
//! `crate::evaluate`.

pub mod confidence;
pub mod config;
pub mod improved;
pub mod original;

pub use confidence::{Assessment, Confidence, TrackState};
pub use config::{Mode, Predict, TrackerConfig};
pub use improved::ImprovedConfig;
pub use original::{argmin, candidate_windows, min_window_ok, predict_centre, validate_box};

use crate::distance::Model;
use crate::engine::CovEngine;
use crate::error::Result;
use crate::geometry::BBox;
use crate::image::Frame;
use serde::{Deserialize, Serialize};
use std::time::Instant;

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

#[derive(Clone)]
#[allow(clippy::large_enum_variant)]
enum Inner {
    Original(original::OriginalState),
    Improved(Box<improved::state::ImprovedState>),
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
        cfg.features.check_input(frame.depth.is_some(), "the frame")?;
        let conf = Confidence::new(&cfg.improved);
        let (model, bbox, inner) = match cfg.mode {
            Mode::Original => {
                let s = original::OriginalState::new(&cfg, engine, frame, init)?;
                (s.model.clone(), s.bbox, Inner::Original(s))
            }
            Mode::Improved => {
                let s = improved::state::ImprovedState::new(&cfg, engine, frame, init)?;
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
