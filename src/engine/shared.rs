//! One tracker's engine in a population pass ([`SharedEngine`]) and the frame state
//! the pass's trackers share ([`FrameShared`]).
//!
//! A population pass tracks many descriptors (feature sets) over one sequence at once;
//! per frame, feature images are computed once per distinct search region and reused by
//! every tracker whose features they contain. Each tracker's [`SharedEngine`] selects its
//! features' columns from the shared images, builds its own integral tensors and scores
//! its windows with the same banded scoring function as [`CpuEngine`]. Feature values
//! are per-pixel functions of the frame (X/Y relative to the region, and a region is
//! shared only when identical), and integral sums are built from the tracker's own
//! columns in the same order as [`CpuEngine`] does, so every distance, hence every
//! track, is bit-identical to a standalone run.
//!
//! [`CpuEngine`]: super::CpuEngine

use super::columns::{ColumnCopy, Images, PlanarStack, Read};
use super::counting::work_units;
use super::cpu::{batch_moments, lattice_of, score_banded, BandTensors};
use super::prep::FramePrep;
use super::{CovEngine, PackedCovs, WindowBatch};
use crate::distance::Model;
use crate::error::Result;
use crate::features::{compute_features_from, Feature, FeatureSet, FeatureStack};
use crate::geometry::IRect;
use crate::image::Frame;
use crate::image::GreyMap;
use crate::integral::{IntegralTensor, SplitTensor};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// Per-frame shared state of a population pass: feature images per distinct region.
/// A tracker asking for features `S` over a region reuses any stack already built
/// there for a superset of `S`; otherwise it builds one for `S` (never more work than
/// a standalone run) and leaves it for the others. Whole-frame images of the union's
/// features (less X, Y) are used instead where the sequence keeps them from an earlier
/// pass or keeps them now (its [`FramePrep`]), or where the pass's trackers together
/// would compute at least a whole frame's pixels: each tracker reads its region's
/// columns out of them, writing X, Y itself. Values are per-pixel functions of the frame
/// (X, Y of the region), so which stack is used never changes a result. The template
/// term's grey maps are views of one whole-frame map in the same way ([`Self::grey_map`]).
pub struct FrameShared {
    pub union: FeatureSet,
    /// trackers in the pass
    trackers: usize,
    /// this frame's entry in the sequence's store (`None`: nothing is kept)
    prep: Option<Arc<FramePrep>>,
    /// the union less X, Y over the whole frame, per frame size, for this pass only
    /// (`None`: being computed)
    #[allow(clippy::type_complexity)]
    whole: Mutex<HashMap<(u32, u32), Option<Arc<PlanarStack>>>>,
    /// keyed by region and the size of the frame it is in (trackers may work on the
    /// frame downscaled by different factors)
    /// (and the row Y counts from)
    #[allow(clippy::type_complexity)]
    map: Mutex<HashMap<(IRect, i32, u32, u32), Vec<Arc<FeatureStack>>>>,
    /// the frame resampled down by each factor asked for (keyed by the factor's bits),
    /// when the sequence keeps none
    scaled: Mutex<HashMap<u64, Arc<Frame>>>,
    /// the whole frame's grey map per frame size, when the sequence keeps none
    grey: Mutex<HashMap<(u32, u32), GreyMap>>,
}

impl FrameShared {
    pub fn new(union: FeatureSet, trackers: usize) -> FrameShared {
        FrameShared::with_prep(union, trackers, None)
    }

    /// A pass's state for a frame whose sequence keeps `prep` between passes.
    pub fn with_prep(union: FeatureSet, trackers: usize, prep: Option<Arc<FramePrep>>) -> FrameShared {
        FrameShared {
            union,
            trackers,
            prep,
            whole: Mutex::new(HashMap::new()),
            map: Mutex::new(HashMap::new()),
            scaled: Mutex::new(HashMap::new()),
            grey: Mutex::new(HashMap::new()),
        }
    }

    /// The whole-frame images (see the type's header), if kept or worth computing for
    /// trackers with regions like `region`.
    fn whole_stack(&self, frame: &Frame, region: IRect) -> Option<Arc<PlanarStack>> {
        let set = FeatureSet(self.union.0 & !FeatureSet::from_features(&[Feature::X, Feature::Y]).0);
        if set.is_empty() {
            return None;
        }
        let key = (frame.width, frame.height);
        let frame_px = frame.width as usize * frame.height as usize;
        let compute = |set: FeatureSet| {
            let mut st = FeatureStack { set, region: frame.bounds(), d: 0, data: Vec::new() };
            compute_features_from(frame, frame.bounds(), 0, set, &mut st);
            Arc::new(PlanarStack::from_stack(&st))
        };
        if let Some(p) = &self.prep {
            let mut m = p.whole.lock().unwrap_or_else(|e| e.into_inner());
            let old = match m.get(&key) {
                Some(Some(st)) if set.is_subset_of(st.set) => return Some(st.clone()),
                // another tracker is computing them: use region images meanwhile (never
                // wait: the computation runs on rayon, whose waiting threads may run
                // this very call)
                Some(None) => return None,
                Some(Some(st)) => Some(st.clone()),
                None => None,
            };
            // absent, or kept for fewer features: keep them for the union of both
            let set = old.as_ref().map_or(set, |o| o.set.union(set));
            let bytes = frame_px * set.len() * std::mem::size_of::<f64>();
            if p.reserve(bytes) {
                m.insert(key, None);
                drop(m);
                let st = compute(set);
                p.whole.lock().unwrap_or_else(|e| e.into_inner()).insert(key, Some(st.clone()));
                if let Some(o) = old {
                    p.release(o.planes.len() * std::mem::size_of::<f64>());
                }
                return Some(st);
            }
        }
        if (self.trackers as i64) * region.area() < frame_px as i64 {
            return None;
        }
        {
            let mut m = self.whole.lock().unwrap_or_else(|e| e.into_inner());
            match m.get(&key) {
                Some(Some(st)) => return Some(st.clone()),
                Some(None) => return None,
                None => {
                    m.insert(key, None);
                }
            }
        }
        let st = compute(set);
        self.whole.lock().unwrap_or_else(|e| e.into_inner()).insert(key, Some(st.clone()));
        Some(st)
    }

    fn stack(&self, frame: &Frame, region: IRect, y0: i32, set: FeatureSet) -> Arc<FeatureStack> {
        let key = (region, y0, frame.width, frame.height);
        {
            let m = self.map.lock().unwrap_or_else(|e| e.into_inner());
            if let Some(v) = m.get(&key) {
                if let Some(st) = v.iter().find(|st| set.is_subset_of(st.set)) {
                    return st.clone();
                }
            }
        }
        let mut st = FeatureStack { set, region, d: 0, data: Vec::new() };
        compute_features_from(frame, region, y0, set, &mut st);
        let st = Arc::new(st);
        let mut m = self.map.lock().unwrap_or_else(|e| e.into_inner());
        m.entry(key).or_default().push(st.clone());
        st
    }

    /// The frame resampled down by `k`, computed once per frame for all trackers (and
    /// once per study where the sequence keeps it).
    pub fn downscaled(&self, frame: &Frame, k: f64) -> Arc<Frame> {
        let key = k.to_bits();
        if let Some(p) = &self.prep {
            if let Some(f) = p.scaled.lock().unwrap_or_else(|e| e.into_inner()).get(&key) {
                return f.clone();
            }
        }
        if let Some(f) = self.scaled.lock().unwrap_or_else(|e| e.into_inner()).get(&key) {
            return f.clone();
        }
        let f = Arc::new(crate::image::resample_with(frame, k, false));
        if let Some(p) = &self.prep {
            if p.reserve(f.rgb.len()) {
                let mut m = p.scaled.lock().unwrap_or_else(|e| e.into_inner());
                if let Some(g) = m.get(&key) {
                    // another tracker's came first
                    p.release(f.rgb.len());
                    return g.clone();
                }
                m.insert(key, f.clone());
                return f;
            }
        }
        self.scaled.lock().unwrap_or_else(|e| e.into_inner()).entry(key).or_insert(f).clone()
    }

    /// The shared handle of a frame [`Self::downscaled`] handed out (the same
    /// allocation), if `frame` is one.
    pub fn downscaled_handle(&self, frame: &Frame) -> Option<Arc<Frame>> {
        let find = |m: &Mutex<HashMap<u64, Arc<Frame>>>| {
            m.lock().unwrap_or_else(|e| e.into_inner()).values().find(|f| std::ptr::eq(Arc::as_ptr(f), frame)).cloned()
        };
        self.prep.as_ref().and_then(|p| find(&p.scaled)).or_else(|| find(&self.scaled))
    }

    /// The grey map of `region` ([`CovEngine::grey_map`]): a view of the whole frame's,
    /// kept by the sequence or shared by this pass's trackers where they together would
    /// sum at least a frame's pixels, else a map of `region` alone. Its sums are exact,
    /// so every choice gives the same cell means.
    pub fn grey_map(&self, frame: &Frame, region: &IRect) -> GreyMap {
        let key = (frame.width, frame.height);
        let lock = |m: &Mutex<HashMap<(u32, u32), GreyMap>>| {
            m.lock().unwrap_or_else(|e| e.into_inner()).get(&key).map(|g| g.view(region))
        };
        if let Some(g) = self.prep.as_ref().and_then(|p| lock(&p.grey)).or_else(|| lock(&self.grey)) {
            return g;
        }
        let bytes = (frame.width as usize + 1) * (frame.height as usize + 1) * std::mem::size_of::<f64>();
        if let Some(p) = self.prep.as_ref().filter(|p| p.reserve(bytes)) {
            let g = GreyMap::new(frame, &frame.bounds());
            let mut m = p.grey.lock().unwrap_or_else(|e| e.into_inner());
            if let Some(o) = m.get(&key) {
                // another tracker's came first
                p.release(bytes);
                return o.view(region);
            }
            m.insert(key, g.clone());
            return g.view(region);
        }
        if (self.trackers as i64) * region.area() < frame.width as i64 * frame.height as i64 {
            return GreyMap::new(frame, region);
        }
        let g = GreyMap::new(frame, &frame.bounds());
        self.grey.lock().unwrap_or_else(|e| e.into_inner()).entry(key).or_insert(g).view(region)
    }

    /// Distinct regions whose features were built this frame.
    pub fn regions(&self) -> usize {
        self.map.lock().map(|m| m.len()).unwrap_or(0)
    }
}

/// One chromosome's view of a population pass (see the module header): the pass's
/// [`FrameShared`] of the frame it is on, and its own integral tensors.
pub struct SharedEngine {
    pub shared: Arc<FrameShared>,
    integral: IntegralTensor,
    /// the bottom band's tensor (see [`super::cpu::bands`])
    band2: IntegralTensor,
    /// inside a [`CovEngine::same_frame`] run, and what `integral` holds in it
    keep: bool,
    built: Option<(IRect, FeatureSet)>,
    /// counted work of the `score` and `covariances` calls so far
    pub work: f64,
}

impl SharedEngine {
    pub fn new(shared: Arc<FrameShared>) -> SharedEngine {
        SharedEngine {
            shared,
            integral: IntegralTensor::default(),
            band2: IntegralTensor::default(),
            keep: false,
            built: None,
            work: 0.0,
        }
    }

    /// Builds this chromosome's integral tensors of `set` over `region` from the
    /// shared union images.
    fn prepare(&mut self, frame: &Frame, region: IRect, set: FeatureSet) {
        self.prepare_from(frame, region, region.y, set)
    }

    /// [`Self::prepare`] with Y counted from frame row `y0` (a region's lower band).
    fn prepare_from(&mut self, frame: &Frame, region: IRect, y0: i32, set: FeatureSet) {
        self.prepare_with(frame, region, y0, set, None)
    }

    /// [`Self::prepare_from`], built only at the local corner columns and rows of
    /// `lattice` when given ([`IntegralTensor::rebuild_lattice`]; never kept).
    fn prepare_with(
        &mut self,
        frame: &Frame,
        region: IRect,
        y0: i32,
        set: FeatureSet,
        lattice: Option<(&[usize], &[usize])>,
    ) {
        if lattice.is_none() && self.built == Some((region, set)) && y0 == region.y {
            return;
        }
        self.built = (lattice.is_none() && self.keep && y0 == region.y).then_some((region, set));
        let build = |it: &mut IntegralTensor, st: &FeatureStack| match lattice {
            Some((c, r)) => it.rebuild_lattice(st, c, r),
            None => it.rebuild(st),
        };
        // the tensors are built from the shared images' rows, each tracker's columns
        // selected into one row at a time (no copy of its region's features)
        let from = |it: &mut IntegralTensor, src: Images| {
            let cc = ColumnCopy::new(src, region, y0, set);
            match &cc.read {
                // planes are read in place by the tensor's kernels
                Read::Planes(pr) => it.rebuild_planes(region, set, pr, lattice),
                Read::Pixels(_) => it.rebuild_rows(region, set, &mut |y, row| cc.row(y, row), lattice),
            }
        };
        if let Some(wh) = self.shared.whole_stack(frame, region) {
            from(&mut self.integral, Images::Planes(&wh));
            return;
        }
        let full = self.shared.stack(frame, region, y0, set);
        if full.set == set {
            build(&mut self.integral, &full);
            return;
        }
        from(&mut self.integral, Images::Pixels(&full));
    }
}

impl CovEngine for SharedEngine {
    fn backend(&self) -> &'static str {
        "cpu"
    }

    fn device(&self) -> String {
        "CPU, population-parallel, f64".into()
    }

    fn split_windows(&self) -> bool {
        false
    }

    fn same_frame(&mut self, on: bool) {
        self.keep = on;
        self.built = None;
    }

    fn downscaled(&mut self, frame: &Frame, k: f64) -> Arc<Frame> {
        self.shared.downscaled(frame, k)
    }

    fn downscaled_region(&mut self, _: &Frame, _: f64, _: &IRect) -> Option<Arc<Frame>> {
        // one whole working frame for all of the pass's trackers
        None
    }

    fn grey_map(&mut self, frame: &Frame, region: &IRect) -> GreyMap {
        self.shared.grey_map(frame, region)
    }

    fn covariances(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<PackedCovs>> {
        let mut out = Vec::with_capacity(batches.len());
        for b in batches {
            self.work += work_units(b.windows.len(), b.region.area(), b.sub.len());
            match lattice_of(b) {
                Some((cols, rows)) if self.built != Some((b.region, set)) => {
                    self.prepare_with(frame, b.region, b.region.y, set, Some((&cols, &rows)))
                }
                _ => self.prepare(frame, b.region, set),
            }
            out.push(batch_moments(&self.integral, set, b, false));
        }
        Ok(out)
    }

    fn score(&mut self, frame: &Frame, set: FeatureSet, batch: &WindowBatch, model: &Model) -> Result<Vec<f64>> {
        self.work += work_units(batch.windows.len(), batch.region.area(), batch.sub.len());
        Ok(score_banded(&mut SharedBands { eng: self, frame, set }, set, batch, model, &|_| false))
    }
}

/// [`SharedEngine`]'s tensors for [`score_banded`] (one thread: the pass's trackers
/// keep the cores busy).
struct SharedBands<'a> {
    eng: &'a mut SharedEngine,
    frame: &'a Frame,
    set: FeatureSet,
}

impl BandTensors for SharedBands<'_> {
    fn whole(&mut self, region: IRect) -> &IntegralTensor {
        self.eng.prepare(self.frame, region, self.set);
        &self.eng.integral
    }

    fn split(
        &mut self,
        ra: IRect,
        rb: IRect,
        _reach: i32,
        a: &mut (dyn FnMut(SplitTensor) + Send),
        b: &mut (dyn FnMut(&IntegralTensor) + Send),
    ) {
        let (frame, set, e) = (self.frame, self.set, &mut *self.eng);
        // the bottom band into the second tensor (Y from the top band's first row), then
        // the top band into the first
        e.built = None;
        e.prepare_from(frame, rb, ra.y, set);
        std::mem::swap(&mut e.integral, &mut e.band2);
        e.built = None;
        e.prepare(frame, ra, set);
        e.built = None;
        a(SplitTensor { top: &e.integral, bottom: &e.band2 });
        b(&e.band2);
    }
}
