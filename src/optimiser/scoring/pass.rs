//! Tracking chromosomes over one sequence: the CPU population pass
//! ([`track_population`]) and a chromosome alone on any engine ([`track_independent`]).
//!
//! The population pass tracks all chromosomes of a batch in one pass over the
//! sequence: frames are decoded once (held in memory), and per frame each chromosome's
//! own [`Tracker`] talks to a [`SharedEngine`] that reuses the frame's shared feature
//! images (see [`crate::engine::shared`]); the trackers run in parallel (rayon), with
//! no barrier between frames. Every track is bit-identical to a standalone run
//! (tested). With a GPU engine the population pass is [`super::super::gpu_pass`].

use super::load::LoadedSeq;
use crate::engine::{CountingEngine, CovEngine, FrameShared, SharedEngine};
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use crate::geometry::BBox;
use crate::tracker::{Tracker, TrackerConfig};
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

/// One chromosome's track over one sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    pub set: FeatureSet,
    /// one box per frame; `None` after the tracker failed
    pub boxes: Vec<Option<BBox>>,
    /// counted work per tracked frame
    pub work: f64,
    pub error: Option<String>,
}

pub fn tracker_cfg(base: &TrackerConfig, set: FeatureSet) -> TrackerConfig {
    TrackerConfig { features: set, ..base.clone() }
}

/// Tracks every set of `sets` over `seq` in one population-parallel pass (see the
/// module header).
pub fn track_population(seq: &LoadedSeq, base: &TrackerConfig, sets: &[FeatureSet]) -> Result<Vec<Track>> {
    let union = sets.iter().fold(FeatureSet::EMPTY, |u, s| u.union(*s));
    let n = seq.frames.len();
    let first = Arc::new(FrameShared::with_prep(union, sets.len(), seq.prep.frame(0)));
    struct State {
        tracker: Option<Tracker>,
        engine: SharedEngine,
        track: Track,
    }
    let states: Vec<State> = sets
        .par_iter()
        .map(|&s| {
            let mut engine = SharedEngine::new(first.clone());
            let tracker = Tracker::new(tracker_cfg(base, s), &mut engine, &seq.frames[0], seq.init)
                .map_err(|e| Error::input(format!("{}: frame 1, features {s}: {e}", seq.path.display())))?;
            let mut boxes = Vec::with_capacity(n);
            boxes.push(Some(tracker.bbox));
            Ok(State { tracker: Some(tracker), engine, track: Track { set: s, boxes, work: 0.0, error: None } })
        })
        .collect::<Result<_>>()?;
    // No barrier between frames: each worker takes the tracker furthest behind (the
    // lowest next frame), steps it one frame and puts it back, so a frame's slowest
    // tracker does not leave the other cores idle. Trackers
    // stay within about a frame of each other, so only a few frames' shared images are
    // alive at once: a frame's go when every tracker has stepped past it (an engine
    // keeps its last frame's until its next step). Each tracker still sees its frames
    // in order, and what it computes does not depend on the others, so the tracks are
    // the same whatever the interleaving.
    let slots: Vec<Mutex<Option<Arc<FrameShared>>>> = (0..n).map(|_| Mutex::new(None)).collect();
    let pending: Vec<AtomicUsize> = (0..n).map(|_| AtomicUsize::new(states.len())).collect();
    let shared_of = |k: usize| -> Arc<FrameShared> {
        let mut g = slots[k].lock().unwrap_or_else(|e| e.into_inner());
        g.get_or_insert_with(|| Arc::new(FrameShared::with_prep(union, sets.len(), seq.prep.frame(k)))).clone()
    };
    let passed = |k: usize| {
        if pending[k].fetch_sub(1, Ordering::AcqRel) == 1 {
            slots[k].lock().unwrap_or_else(|e| e.into_inner()).take();
        }
    };
    // frame 0's images: the engines hold them until their first step
    drop(first);
    let queue: Mutex<std::collections::BinaryHeap<std::cmp::Reverse<(usize, usize)>>> =
        Mutex::new((0..states.len()).filter(|_| n > 1).map(|i| std::cmp::Reverse((1, i))).collect());
    let cells: Vec<Mutex<State>> = states.into_iter().map(Mutex::new).collect();
    let workers = rayon::current_num_threads().min(cells.len());
    rayon::scope(|sc| {
        for _ in 0..workers {
            sc.spawn(|_| loop {
                // none queued: the rest are being stepped by other workers (this thread
                // goes back to the pool and helps inside their steps)
                let Some(std::cmp::Reverse((k, i))) = queue.lock().unwrap_or_else(|e| e.into_inner()).pop() else {
                    return;
                };
                let st = &mut *cells[i].lock().unwrap_or_else(|e| e.into_inner());
                let t = st.tracker.as_mut().expect("a lost tracker is not queued");
                st.engine.shared = shared_of(k);
                match t.step(&mut st.engine, &seq.frames[k]) {
                    Ok(r) => {
                        st.track.boxes.push(Some(r.bbox));
                        passed(k);
                        if k + 1 < n {
                            queue.lock().unwrap_or_else(|e| e.into_inner()).push(std::cmp::Reverse((k + 1, i)));
                        }
                    }
                    Err(e) => {
                        // a lost tracker passes the rest of the frames at once
                        st.track.error = Some(format!("frame {}: {e}", k + 1));
                        st.tracker = None;
                        for k in k..n {
                            st.track.boxes.push(None);
                            passed(k);
                        }
                    }
                }
            });
        }
    });
    let states: Vec<State> = cells.into_iter().map(|c| c.into_inner().unwrap_or_else(|e| e.into_inner())).collect();
    Ok(states
        .into_iter()
        .map(|mut st| {
            st.track.work = st.engine.work / (n - 1) as f64;
            st.track
        })
        .collect())
}

/// Tracks `set` over `seq` alone on `engine`.
pub fn track_independent(
    seq: &LoadedSeq,
    base: &TrackerConfig,
    set: FeatureSet,
    engine: &mut dyn CovEngine,
) -> Result<Track> {
    let mut ce = CountingEngine { inner: engine, work: 0.0 };
    let mut tracker = Tracker::new(tracker_cfg(base, set), &mut ce, &seq.frames[0], seq.init)
        .map_err(|e| Error::input(format!("{}: frame 1, features {set}: {e}", seq.path.display())))?;
    let mut boxes = vec![Some(tracker.bbox)];
    let mut error = None;
    for (k, f) in seq.frames.iter().enumerate().skip(1) {
        if error.is_some() {
            boxes.push(None);
            continue;
        }
        match tracker.step(&mut ce, f) {
            Ok(r) => boxes.push(Some(r.bbox)),
            Err(e) => {
                error = Some(format!("frame {}: {e}", k + 1));
                boxes.push(None);
            }
        }
    }
    let n = seq.frames.len();
    Ok(Track { set, boxes, work: ce.work / (n - 1) as f64, error })
}
