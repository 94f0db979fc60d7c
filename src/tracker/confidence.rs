//! Per-frame confidence and loss assessment ([`Confidence`]): from the best match
//! distance against the recent accepted ones, whether a frame is tracked, lost or
//! recovered ([`TrackState`]) and whether it may update the model. Both modes report
//! it; only the improved mode acts on it.

use super::improved::config::ImprovedConfig;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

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
}
