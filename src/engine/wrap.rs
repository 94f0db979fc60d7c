//! The one forwarding mechanism of wrapper engines: a type that wraps another engine
//! (to count its work, to fall back from the GPU to the CPU, to hand out kept frames)
//! implements [`EngineWrapper`], whose methods forward to the wrapped engine unless
//! the wrapper overrides them, and gets [`CovEngine`] from the blanket impl here. So a
//! wrapper cannot forget to forward a method (hand-written wrappers did: one left
//! `covariances_raw` to the trait's default, which unpacks every result where the
//! wrapped engine would have left that to the caller). Every [`CovEngine`] method has
//! its forwarding hook here; the test below checks each one reaches the inner engine.

use super::{CovEngine, PackedCovs, RawCovs, WindowBatch};
use crate::distance::Model;
use crate::error::Result;
use crate::features::FeatureSet;
use crate::geometry::IRect;
use crate::image::Frame;
use crate::image::GreyMap;
use std::sync::Arc;

/// An engine that wraps another: [`Self::inner`] is the engine calls go to, and every
/// other method is a hook that forwards to it by default (override to add behaviour).
pub trait EngineWrapper: Send {
    /// The engine calls are forwarded to (may change over the wrapper's life, as the
    /// GPU fallback's does).
    fn inner(&self) -> &dyn CovEngine;
    /// [`Self::inner`], mutably.
    fn inner_mut(&mut self) -> &mut dyn CovEngine;

    fn backend(&self) -> &'static str {
        self.inner().backend()
    }
    fn device(&self) -> String {
        self.inner().device()
    }
    fn covariances(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<PackedCovs>> {
        self.inner_mut().covariances(frame, set, batches)
    }
    fn covariances_raw(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<RawCovs>> {
        self.inner_mut().covariances_raw(frame, set, batches)
    }
    fn downscaled(&mut self, frame: &Frame, k: f64) -> Arc<Frame> {
        self.inner_mut().downscaled(frame, k)
    }
    fn downscaled_region(&mut self, frame: &Frame, k: f64, region: &IRect) -> Option<Arc<Frame>> {
        self.inner_mut().downscaled_region(frame, k, region)
    }
    fn grey_map(&mut self, frame: &Frame, region: &IRect) -> GreyMap {
        self.inner_mut().grey_map(frame, region)
    }
    fn same_frame(&mut self, on: bool) {
        self.inner_mut().same_frame(on)
    }
    fn split_windows(&self) -> bool {
        self.inner().split_windows()
    }
    fn score(&mut self, frame: &Frame, set: FeatureSet, batch: &WindowBatch, model: &Model) -> Result<Vec<f64>> {
        self.inner_mut().score(frame, set, batch, model)
    }
}

impl<T: EngineWrapper> CovEngine for T {
    fn backend(&self) -> &'static str {
        EngineWrapper::backend(self)
    }
    fn device(&self) -> String {
        EngineWrapper::device(self)
    }
    fn covariances(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<PackedCovs>> {
        EngineWrapper::covariances(self, frame, set, batches)
    }
    fn covariances_raw(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<RawCovs>> {
        EngineWrapper::covariances_raw(self, frame, set, batches)
    }
    fn downscaled(&mut self, frame: &Frame, k: f64) -> Arc<Frame> {
        EngineWrapper::downscaled(self, frame, k)
    }
    fn downscaled_region(&mut self, frame: &Frame, k: f64, region: &IRect) -> Option<Arc<Frame>> {
        EngineWrapper::downscaled_region(self, frame, k, region)
    }
    fn grey_map(&mut self, frame: &Frame, region: &IRect) -> GreyMap {
        EngineWrapper::grey_map(self, frame, region)
    }
    fn same_frame(&mut self, on: bool) {
        EngineWrapper::same_frame(self, on)
    }
    fn split_windows(&self) -> bool {
        EngineWrapper::split_windows(self)
    }
    fn score(&mut self, frame: &Frame, set: FeatureSet, batch: &WindowBatch, model: &Model) -> Result<Vec<f64>> {
        EngineWrapper::score(self, frame, set, batch, model)
    }
}

/// Test engines shared by the wrappers' tests (here and in `backend`).
#[cfg(test)]
pub(crate) mod testing {
    use super::*;
    use std::sync::Mutex;

    /// Every [`CovEngine`] method, by name.
    pub const METHODS: [&str; 10] = [
        "backend",
        "device",
        "covariances",
        "covariances_raw",
        "downscaled",
        "downscaled_region",
        "grey_map",
        "same_frame",
        "split_windows",
        "score",
    ];

    /// An engine that notes which of its methods were called (shared with the test
    /// through an `Arc`, as a wrapper may own it).
    #[derive(Default, Clone)]
    pub struct Recording(pub Arc<Mutex<Vec<&'static str>>>);

    impl Recording {
        fn note(&self, m: &'static str) {
            self.0.lock().unwrap().push(m);
        }
        pub fn calls(&self) -> Vec<&'static str> {
            self.0.lock().unwrap().clone()
        }
    }

    impl CovEngine for Recording {
        fn backend(&self) -> &'static str {
            self.note("backend");
            "recording"
        }
        fn device(&self) -> String {
            self.note("device");
            "recording".into()
        }
        fn covariances(&mut self, _: &Frame, _: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<PackedCovs>> {
            self.note("covariances");
            Ok(batches.iter().map(|_| PackedCovs::default()).collect())
        }
        fn covariances_raw(&mut self, _: &Frame, _: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<RawCovs>> {
            self.note("covariances_raw");
            Ok(batches.iter().map(|_| RawCovs::Packed(PackedCovs::default())).collect())
        }
        fn downscaled(&mut self, frame: &Frame, _: f64) -> Arc<Frame> {
            self.note("downscaled");
            Arc::new(frame.clone())
        }
        fn downscaled_region(&mut self, _: &Frame, _: f64, _: &IRect) -> Option<Arc<Frame>> {
            self.note("downscaled_region");
            None
        }
        fn grey_map(&mut self, frame: &Frame, region: &IRect) -> GreyMap {
            self.note("grey_map");
            GreyMap::new(frame, region)
        }
        fn same_frame(&mut self, _: bool) {
            self.note("same_frame");
        }
        fn split_windows(&self) -> bool {
            self.note("split_windows");
            false
        }
        fn score(&mut self, _: &Frame, _: FeatureSet, batch: &WindowBatch, _: &Model) -> Result<Vec<f64>> {
            self.note("score");
            Ok(vec![0.0; batch.windows.len()])
        }
    }

    /// Calls every [`CovEngine`] method of `e` once, in the order of [`METHODS`].
    pub fn call_every_method(e: &mut dyn CovEngine) {
        let frame = Frame::new(8, 8, vec![7; 8 * 8 * 3]);
        let set = FeatureSet::parse("R,G,B").unwrap();
        let region = IRect::new(0, 0, 8, 8);
        let batch = WindowBatch { region, windows: vec![IRect::new(1, 1, 4, 4)], sub: set };
        let model = Model::new(crate::distance::Metric::Jbld, crate::covariance::SymMat::identity(3));
        e.backend();
        e.device();
        e.covariances(&frame, set, std::slice::from_ref(&batch)).unwrap();
        e.covariances_raw(&frame, set, std::slice::from_ref(&batch)).unwrap();
        e.downscaled(&frame, 2.0);
        e.downscaled_region(&frame, 2.0, &region);
        e.grey_map(&frame, &region);
        e.same_frame(true);
        e.split_windows();
        e.score(&frame, set, &batch, &model).unwrap();
    }
}

#[cfg(test)]
mod tests {
    use super::testing::{call_every_method, Recording, METHODS};
    use super::*;
    use crate::engine::prep::KeptFrames;
    use crate::engine::CountingEngine;

    /// A wrapper that overrides nothing.
    struct Plain(Recording);

    impl EngineWrapper for Plain {
        fn inner(&self) -> &dyn CovEngine {
            &self.0
        }
        fn inner_mut(&mut self) -> &mut dyn CovEngine {
            &mut self.0
        }
    }

    #[test]
    fn a_wrapper_forwards_every_method() {
        let rec = Recording::default();
        call_every_method(&mut Plain(rec.clone()));
        assert_eq!(rec.calls(), METHODS);
    }

    #[test]
    fn the_counting_and_kept_frames_wrappers_forward_every_method() {
        let mut rec = Recording::default();
        let mut c = CountingEngine { inner: &mut rec, work: 0.0 };
        call_every_method(&mut c);
        // covariances, covariances_raw and score are counted
        assert!(c.work > 0.0);
        assert_eq!(rec.calls(), METHODS);
        let mut rec = Recording::default();
        // nothing kept: the inner engine downscales
        call_every_method(&mut KeptFrames { inner: &mut rec, prep: None });
        assert_eq!(rec.calls(), METHODS);
    }
}
