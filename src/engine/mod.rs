//! Engines: who computes the covariance of every candidate window of a frame.
//! [`CovEngine`] is the one interface the tracker and the optimiser use.
//!
//! A frame's work is a list of [`WindowBatch`]es: each a region of interest (integral
//! tensors are built over it for the union feature set) and windows inside it, with
//! the sub-descriptor whose covariance is wanted (a principal sub-matrix of the union's).
//!
//! Files: [`cpu`] (the f64 reference engine and the one banded scoring function every
//! CPU engine uses), [`shared`] (one tracker's engine in a population pass, sharing a
//! frame's images with the others), [`prep`] (what a sequence keeps of each frame
//! between passes, within a memory budget), [`columns`] (whole-frame images by plane,
//! copied into a tracker's columns), [`counting`] (counted work), [`wrap`] (the one
//! forwarding mechanism of wrapper engines). The GPU engine lives in `gpu`.

pub mod columns;
pub mod counting;
pub mod cpu;
pub mod prep;
pub mod shared;
pub mod wrap;

pub use counting::{work_units, CountingEngine};
pub use cpu::{bands, batch_moments, lattice_of, score_banded, score_windows, BandTensors, CpuEngine, Sums, BAND_WORK};
pub use shared::{FrameShared, SharedEngine};
pub use wrap::EngineWrapper;

use crate::covariance::SymMat;
use crate::distance::Model;
use crate::error::Result;
use crate::features::FeatureSet;
use crate::geometry::IRect;
use crate::image::Frame;
use rayon::prelude::*;

/// Distance of every covariance of `covs` to `model`, in parallel, by the packed hot
/// path the CPU engine's scoring uses too ([`Model::distance_packed`]: for JBLD a
/// fixed-size LDL^T, no allocation).
pub fn score_packed(covs: &PackedCovs, model: &Model) -> Vec<f64> {
    let t = covs.d * (covs.d + 1) / 2;
    covs.data.par_chunks(t.max(1)).map(|c| model.distance_packed(c)).collect()
}

/// Windows of one region, all evaluated for the sub-descriptor `sub`.
#[derive(Clone, Debug)]
pub struct WindowBatch {
    /// Region over which integral tensors are built (frame coordinates, inside the
    /// frame); X, Y count from its corner. (An engine may build them over a region
    /// containing it instead where that gives the same values, as the GPU's does.)
    pub region: IRect,
    /// Candidate windows (frame coordinates, inside `region`).
    pub windows: Vec<IRect>,
    /// Features whose covariance is wanted (subset of the frame's feature set).
    pub sub: FeatureSet,
}

/// Packed upper triangles (`d(d+1)/2` values per window) of one batch's covariances,
/// and each window's feature means (`d` values per window, in feature units).
#[derive(Clone, Debug, Default)]
pub struct PackedCovs {
    pub d: usize,
    pub data: Vec<f64>,
    pub means: Vec<f64>,
}

impl PackedCovs {
    pub fn len(&self) -> usize {
        self.data.len().checked_div(self.d * (self.d + 1) / 2).unwrap_or(0)
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn get(&self, i: usize) -> SymMat {
        let t = self.d * (self.d + 1) / 2;
        SymMat::from_upper(self.d, &self.data[i * t..(i + 1) * t])
    }
    /// Feature means of window `i`.
    pub fn mean(&self, i: usize) -> &[f64] {
        &self.means[i * self.d..(i + 1) * self.d]
    }
}

/// One batch's covariances as an engine's call left them: unpacked, or still the
/// device's f32 results (shared by every batch of the call: window `i`'s `d(d+1)/2`
/// covariance values then its `d` means, at `base + i * (d(d+1)/2 + d)`), unpacked by
/// [`RawCovs::unpack`] on whichever thread needs them. The GPU population pass hands
/// them out so that each tracker unpacks its own on its own thread, in parallel,
/// instead of the coordinator unpacking every tracker's while all of them wait.
pub enum RawCovs {
    Packed(PackedCovs),
    F32 { words: std::sync::Arc<Vec<u32>>, d: usize, base: usize, n: usize },
}

impl RawCovs {
    /// The covariances and means in f64 (the f32 values widened: exact).
    pub fn unpack(self) -> PackedCovs {
        match self {
            RawCovs::Packed(p) => p,
            RawCovs::F32 { words, d, base, n } => {
                let t = d * (d + 1) / 2;
                let vals: &[f32] = bytemuck::cast_slice(&words[base..base + (t + d) * n]);
                let mut data = Vec::with_capacity(t * n);
                let mut means = Vec::with_capacity(d * n);
                for w in vals.chunks_exact((t + d).max(1)) {
                    data.extend(w[..t].iter().map(|&v| v as f64));
                    means.extend(w[t..].iter().map(|&v| v as f64));
                }
                PackedCovs { d, data, means }
            }
        }
    }
}

/// A backend that computes window covariances (and, optionally, scores them). Wrapper
/// engines (adding a count, a fallback, kept frames) implement [`EngineWrapper`]
/// instead, which forwards every method here to the wrapped engine: a method added
/// here must be added to [`wrap`] too (its test fails otherwise).
pub trait CovEngine: Send {
    /// Backend name for reports (`cpu`, `gpu`).
    fn backend(&self) -> &'static str;
    /// Human-readable device description (adapter name, backend, device type).
    fn device(&self) -> String;
    /// Regularised covariances of every window of every batch; features are those of
    /// `set` (each batch's `sub` must be a subset).
    fn covariances(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<PackedCovs>>;

    /// [`Self::covariances`], each batch's possibly left for the caller to unpack
    /// ([`RawCovs`]; the default unpacks them all here).
    fn covariances_raw(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<RawCovs>> {
        Ok(self.covariances(frame, set, batches)?.into_iter().map(RawCovs::Packed).collect())
    }

    /// `frame` area-resampled down by `k` >= 1 (the improved tracker's working frame,
    /// [`crate::image::resample_with`]). Engines that see many trackers on
    /// one frame (the optimiser's population pass) share it.
    fn downscaled(&mut self, frame: &Frame, k: f64) -> std::sync::Arc<Frame> {
        std::sync::Arc::new(crate::image::resample_with(frame, k, false))
    }

    /// The part `region` (in working coordinates) of `frame` area-resampled down by
    /// `k` >= 1 ([`crate::image::resample_region`]: the same bytes as cropping
    /// [`Self::downscaled`]), so a tracker resamples only what it searches. `None` where
    /// the engine shares one whole working frame among many trackers (the optimiser's
    /// passes): the tracker then takes [`Self::downscaled`].
    fn downscaled_region(&mut self, frame: &Frame, k: f64, region: &IRect) -> Option<std::sync::Arc<Frame>> {
        Some(std::sync::Arc::new(crate::image::resample_region(frame, k, region)))
    }

    /// The grey map ([`crate::image::GreyMap`]) of `region` of `frame`.
    /// Its sums are exact integers, so a view of a map over a larger area gives the same
    /// cell means: engines that see many trackers on one frame share one map of the
    /// whole frame. Default: a map of `region`.
    fn grey_map(&mut self, frame: &Frame, region: &IRect) -> crate::image::GreyMap {
        crate::image::GreyMap::new(frame, region)
    }

    /// Starts (`true`) or ends (`false`) a run of calls that all pass the same frame
    /// (the same pixels): within one, an engine may keep a region's feature images and
    /// integral tensors from one call for the next with the same region and set. The
    /// improved tracker brackets each frame's calls with it. Default: nothing kept.
    fn same_frame(&mut self, on: bool) {
        let _ = on;
    }

    /// Whether a tracker on this engine may split its per-window CPU work across the
    /// machine's cores itself (`duo::fill`); `false` where the engine already runs many
    /// trackers at once (the optimiser's population pass), which keep the cores busy.
    fn split_windows(&self) -> bool {
        true
    }

    /// Distance of every window of `batch` to `model`. The default computes the
    /// covariances, then the distances on the CPU in parallel ([`score_packed`]).
    fn score(&mut self, frame: &Frame, set: FeatureSet, batch: &WindowBatch, model: &Model) -> Result<Vec<f64>> {
        let covs = self.covariances(frame, set, std::slice::from_ref(batch))?.pop().unwrap();
        Ok(score_packed(&covs, model))
    }
}
