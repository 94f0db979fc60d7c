//! Counted work ([`work_units`]: the deterministic cost of `--cost counted`) and
//! [`CountingEngine`], which counts it for any engine (the same formula as the
//! population pass's engines, so counted costs do not depend on the scoring path).

use super::wrap::EngineWrapper;
use super::{CovEngine, PackedCovs, RawCovs, WindowBatch};
use crate::distance::Model;
use crate::error::Result;
use crate::features::FeatureSet;
use crate::image::Frame;

/// Counted work of scoring `windows` windows of `d` features over a region of
/// `region_px` pixels.
#[inline]
pub fn work_units(windows: usize, region_px: i64, d: usize) -> f64 {
    (windows * d * d) as f64 + (region_px as f64) * (d * (d + 1) / 2) as f64
}

/// Wraps any engine and counts the work of its `score`, `covariances` and
/// `covariances_raw` calls.
pub struct CountingEngine<'a> {
    pub inner: &'a mut dyn CovEngine,
    pub work: f64,
}

impl CountingEngine<'_> {
    fn count(&mut self, batches: &[WindowBatch]) {
        for b in batches {
            self.work += work_units(b.windows.len(), b.region.area(), b.sub.len());
        }
    }
}

impl EngineWrapper for CountingEngine<'_> {
    fn inner(&self) -> &dyn CovEngine {
        &*self.inner
    }
    fn inner_mut(&mut self) -> &mut dyn CovEngine {
        &mut *self.inner
    }
    fn covariances(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<PackedCovs>> {
        self.count(batches);
        self.inner.covariances(frame, set, batches)
    }
    fn covariances_raw(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<RawCovs>> {
        self.count(batches);
        self.inner.covariances_raw(frame, set, batches)
    }
    fn score(&mut self, frame: &Frame, set: FeatureSet, batch: &WindowBatch, model: &Model) -> Result<Vec<f64>> {
        self.count(std::slice::from_ref(batch));
        self.inner.score(frame, set, batch, model)
    }
}
