//! Backends: who computes the covariance of every candidate window of a frame.
//! [`CovEngine`] is the one interface the tracker and the optimiser use; [`CpuEngine`]
//! is the f64 reference (rayon over windows), the GPU engine lives in `gpu`.
//!
//! A frame's work is a list of [`WindowBatch`]es: each a region of interest (integral
//! tensors are built over it for the union feature set) and windows inside it, with
//! the sub-descriptor whose covariance is wanted (a principal sub-matrix of the union's).

use crate::covariance::{Scratch, SymMat};
use crate::distance::Model;
use crate::error::Result;
use crate::features::{compute_features_into, FeatureSet, FeatureStack, Frame};
use crate::geometry::IRect;
use crate::integral::{IntegralTensor, SubIndex};
use rayon::prelude::*;

/// Windows of one region, all evaluated for the sub-descriptor `sub`.
#[derive(Clone, Debug)]
pub struct WindowBatch {
    /// Region over which integral tensors are built (frame coordinates, inside the frame).
    pub region: IRect,
    /// Candidate windows (frame coordinates, inside `region`).
    pub windows: Vec<IRect>,
    /// Features whose covariance is wanted (subset of the frame's feature set).
    pub sub: FeatureSet,
}

/// Packed upper triangles (`d(d+1)/2` values per window) of one batch's covariances.
#[derive(Clone, Debug, Default)]
pub struct PackedCovs {
    pub d: usize,
    pub data: Vec<f64>,
}

impl PackedCovs {
    pub fn len(&self) -> usize {
        let t = self.d * (self.d + 1) / 2;
        if t == 0 {
            0
        } else {
            self.data.len() / t
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn get(&self, i: usize) -> SymMat {
        let t = self.d * (self.d + 1) / 2;
        SymMat::from_upper(self.d, &self.data[i * t..(i + 1) * t])
    }
}

pub trait CovEngine: Send {
    /// Backend name for reports (`cpu`, `gpu`).
    fn backend(&self) -> &'static str;
    /// Human-readable device description (adapter name, backend, device type).
    fn device(&self) -> String;
    /// Regularised covariances of every window of every batch; features are those of
    /// `set` (each batch's `sub` must be a subset).
    fn covariances(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<PackedCovs>>;

    /// Distance of every window of `batch` to `model`. The default computes the
    /// covariances, then the distances on the CPU in parallel.
    fn score(&mut self, frame: &Frame, set: FeatureSet, batch: &WindowBatch, model: &Model) -> Result<Vec<f64>> {
        let covs = self.covariances(frame, set, std::slice::from_ref(batch))?.pop().unwrap();
        Ok((0..covs.len()).into_par_iter().map(|i| model.distance(&covs.get(i))).collect())
    }
}

/// The f64 CPU reference backend.
#[derive(Default)]
pub struct CpuEngine {
    stack: FeatureStack,
    integral: IntegralTensor,
    /// Run single-threaded (for determinism checks and as a baseline).
    pub single_thread: bool,
}

impl Default for FeatureStack {
    fn default() -> Self {
        FeatureStack { set: FeatureSet::EMPTY, region: IRect::new(0, 0, 0, 0), d: 0, data: Vec::new() }
    }
}

impl CpuEngine {
    pub fn new() -> CpuEngine {
        CpuEngine::default()
    }

    /// Builds features and integral tensors of `set` over `region`.
    pub fn prepare(&mut self, frame: &Frame, region: IRect, set: FeatureSet) -> &IntegralTensor {
        compute_features_into(frame, region, set, &mut self.stack);
        self.integral.rebuild(&self.stack);
        &self.integral
    }

    pub fn integral(&self) -> &IntegralTensor {
        &self.integral
    }
}

const PAR_MIN: usize = 64;

/// Below this much distance work (windows x d^2) a frame is scored on one thread: waking
/// the pool costs more than it saves. `COVTRACK_PAR_WORK` overrides it (benchmarks).
fn par_window_work() -> usize {
    static V: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *V.get_or_init(|| std::env::var("COVTRACK_PAR_WORK").ok().and_then(|v| v.parse().ok()).unwrap_or(PAR_WINDOW_WORK))
}
const PAR_WINDOW_WORK: usize = 30_000;

thread_local! {
    /// Per-thread scratch of the distance hot path (allocated once per thread).
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

impl CovEngine for CpuEngine {
    fn backend(&self) -> &'static str {
        "cpu"
    }

    fn device(&self) -> String {
        format!("CPU, {} threads, f64", if self.single_thread { 1 } else { rayon::current_num_threads() })
    }

    fn covariances(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<PackedCovs>> {
        let mut out = Vec::with_capacity(batches.len());
        for b in batches {
            self.prepare(frame, b.region, set);
            let it = &self.integral;
            let si = SubIndex::new(b.sub, set);
            let d = si.d;
            let t = d * (d + 1) / 2;
            let mut data = vec![0.0; b.windows.len() * t];
            let sub = (b.sub != set).then_some(&si);
            let work = |(chunk, w): (&mut [f64], &IRect)| {
                it.window_packed(&w.relative_to(&b.region), sub, chunk);
            };
            if self.single_thread || b.windows.len() < PAR_MIN {
                data.chunks_mut(t).zip(b.windows.iter()).for_each(work);
            } else {
                data.par_chunks_mut(t).zip(b.windows.par_iter()).for_each(work);
            }
            out.push(PackedCovs { d, data });
        }
        Ok(out)
    }

    fn score(&mut self, frame: &Frame, set: FeatureSet, batch: &WindowBatch, model: &Model) -> Result<Vec<f64>> {
        self.prepare(frame, batch.region, set);
        let it = &self.integral;
        let si = (batch.sub != set).then(|| SubIndex::new(batch.sub, set));
        let n = batch.windows.len();
        let mut out = vec![0.0; n];
        let work = |(ds, ws): (&mut [f64], &[IRect])| {
            SCRATCH.with(|sc| {
                let sc = &mut *sc.borrow_mut();
                for (d, w) in ds.iter_mut().zip(ws) {
                    *d = model.distance_window(it, &w.relative_to(&batch.region), si.as_ref(), sc);
                }
            })
        };
        let d = batch.sub.len();
        if self.single_thread || n < PAR_MIN || n * d * d < par_window_work() {
            work((&mut out[..], &batch.windows[..]));
        } else {
            // a few large chunks per thread: enough for balance, little scheduling
            let chunk = n.div_ceil(4 * rayon::current_num_threads()).max(16);
            out.par_chunks_mut(chunk).zip(batch.windows.par_chunks(chunk)).for_each(work);
        }
        Ok(out)
    }
}
