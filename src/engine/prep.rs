//! What a sequence keeps of each frame between population passes ([`FramePrep`],
//! [`PrepStore`]: working frames, whole-frame feature images, grey maps) within one
//! process-wide memory budget ([`set_prep_budget`]), and [`KeptFrames`], an engine
//! that takes its working frames from there. Kept values are the ones a pass would
//! compute, so the budget changes speed only.

use super::columns::PlanarStack;
use super::wrap::EngineWrapper;
use super::CovEngine;
use crate::geometry::IRect;
use crate::image::Frame;
use crate::image::GreyMap;
use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

/// Bytes of frame preparations ([`FramePrep`]) all loaded sequences may keep between
/// population passes (see [`set_prep_budget`]).
static PREP_BUDGET: AtomicUsize = AtomicUsize::new(DEFAULT_PREP_BUDGET);
/// Bytes they keep now.
static PREP_BYTES: AtomicUsize = AtomicUsize::new(0);

/// 2 GiB: Tiger1's first 300 frames at its working resolution (262 x 196) keep 1.1 GB of
/// whole-frame feature images for the 9 features other than X, Y.
pub const DEFAULT_PREP_BUDGET: usize = 2 << 30;

/// Sets how many bytes of whole-frame feature images and working frames the study's
/// sequences may keep between population passes (0: none; each pass then computes them
/// per frame, as it must once anyway). Changes speed only: values are the same either way.
pub fn set_prep_budget(bytes: usize) {
    PREP_BUDGET.store(bytes, Ordering::Relaxed);
}

/// What a study keeps of one frame between population passes: the frame resampled to
/// each working factor asked for, and the whole (working) frame's images of the features
/// other than X, Y and its grey map (per frame size). Every generation of a GA tracks
/// the same frames, so computing these once per study instead of once per pass removes
/// work that, per frame, one core does while the others wait. Kept only within the budget ([`set_prep_budget`]); beyond it a pass
/// computes them for itself.
#[derive(Default)]
pub struct FramePrep {
    /// keyed by frame size (`None`: being computed)
    #[allow(clippy::type_complexity)]
    pub(super) whole: Mutex<HashMap<(u32, u32), Option<Arc<PlanarStack>>>>,
    /// keyed by the factor's bits
    pub(super) scaled: Mutex<HashMap<u64, Arc<Frame>>>,
    /// the whole (working) frame's grey map, keyed by frame size
    pub(super) grey: Mutex<HashMap<(u32, u32), GreyMap>>,
    /// bytes held, taken from the budget
    pub(super) bytes: AtomicUsize,
}

impl FramePrep {
    /// Takes `bytes` from the budget, if they fit.
    pub(super) fn reserve(&self, bytes: usize) -> bool {
        let budget = PREP_BUDGET.load(Ordering::Relaxed);
        let ok = PREP_BYTES
            .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |b| (b + bytes <= budget).then_some(b + bytes))
            .is_ok();
        if ok {
            self.bytes.fetch_add(bytes, Ordering::Relaxed);
        }
        ok
    }

    /// Gives `bytes` back.
    pub(super) fn release(&self, bytes: usize) {
        self.bytes.fetch_sub(bytes, Ordering::Relaxed);
        PREP_BYTES.fetch_sub(bytes, Ordering::Relaxed);
    }
}

impl Drop for FramePrep {
    fn drop(&mut self) {
        PREP_BYTES.fetch_sub(*self.bytes.get_mut(), Ordering::Relaxed);
    }
}

/// A sequence's [`FramePrep`]s, one per frame.
#[derive(Default)]
pub struct PrepStore(Vec<Arc<FramePrep>>);

impl PrepStore {
    pub fn new(frames: usize) -> PrepStore {
        PrepStore((0..frames).map(|_| Arc::new(FramePrep::default())).collect())
    }

    /// Bytes kept.
    pub fn bytes(&self) -> usize {
        self.0.iter().map(|p| p.bytes.load(Ordering::Relaxed)).sum()
    }

    /// Frame `k`'s.
    pub fn frame(&self, k: usize) -> Option<Arc<FramePrep>> {
        self.0.get(k).cloned()
    }
}

/// `inner`, but the working frame comes from the sequence's kept one where there is
/// one (the same pixels): the untimed set-up of the optimiser's MCT measurement's fresh
/// trackers.
pub struct KeptFrames<'a> {
    pub inner: &'a mut dyn CovEngine,
    pub prep: Option<Arc<FramePrep>>,
}

impl EngineWrapper for KeptFrames<'_> {
    fn inner(&self) -> &dyn CovEngine {
        &*self.inner
    }
    fn inner_mut(&mut self) -> &mut dyn CovEngine {
        &mut *self.inner
    }
    fn downscaled(&mut self, frame: &Frame, k: f64) -> Arc<Frame> {
        let kept = self
            .prep
            .as_ref()
            .and_then(|p| p.scaled.lock().unwrap_or_else(|e| e.into_inner()).get(&k.to_bits()).cloned());
        kept.unwrap_or_else(|| self.inner.downscaled(frame, k))
    }
    fn downscaled_region(&mut self, frame: &Frame, k: f64, region: &IRect) -> Option<Arc<Frame>> {
        // a study's kept frames are whole
        match self.prep {
            Some(_) => None,
            None => self.inner.downscaled_region(frame, k, region),
        }
    }
}
