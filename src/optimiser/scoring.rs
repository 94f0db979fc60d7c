//! Scoring chromosomes: running the tracker with a descriptor over the study's
//! sequences and turning the tracks into a [`Record`].
//!
//! *Population-parallel* scoring (CPU backend) tracks all chromosomes of a batch in one
//! pass over each sequence: frames are decoded once (held in memory), and per frame
//! feature images are computed once per distinct search region and reused by every
//! chromosome whose features they contain (a [`FrameShared`] cache). Each chromosome's own [`Tracker`] talks to
//! a [`SharedEngine`], which selects its features' columns from the shared images,
//! builds its integral tensors and scores its windows; the trackers run in parallel
//! (rayon), with no barrier between frames (see [`track_population`]). Feature values
//! are per-pixel functions of the frame (X/Y relative to the
//! region, and a region is shared only when identical), and integral sums are built
//! from the chromosome's own columns in the same order as [`CpuEngine`] does, so every
//! distance, hence every track, is bit-identical to a standalone run (tested). Each
//! sequence keeps its working frames and whole-frame images between passes (a
//! [`PrepStore`], within `--prep-mb`): a GA tracks the same frames every generation.
//!
//! With a GPU engine (`--backend gpu`, or `auto` with a real GPU) the population pass
//! is [`super::gpu_pass`]: the trackers' engine calls of each round go to the GPU as one
//! call, with the same results as scoring each chromosome alone there (tested).
//! *Independent* scoring (`--independent`) runs each chromosome alone on the engine of
//! `--backend` (`crate::backend::make_engine`).
//!
//! MCT (cost mode `measured`) is the standalone per-frame tracking time on the chosen
//! backend: at `mct_samples` frames spread over each sequence a fresh tracker is set
//! on the chromosome's own box of the previous frame and one step of a copy of it is
//! timed per repeat; the MCT is the median over `mct_repeats` repeats of the mean over
//! samples, measured one chromosome at a time (never concurrently with other work of
//! the optimiser), and cached per genotype. Cost mode `calibrated` measures it only for
//! the genotypes a [`Calibration`] picks and predicts the rest (see
//! [`super::calibrate`]). Cost mode `counted` uses counted work instead (deterministic).

use super::calibrate::{Calibration, CalibrationParams};
use super::chromosome::{MctSource, Record};
use crate::backend::{make_engine, Backend};
use crate::distance::Model;
use crate::engine::{batch_moments, score_windows, CovEngine, PackedCovs, Sums, WindowBatch};
use crate::error::{Error, Result};
use crate::features::{compute_features_from, Feature, FeatureSet, FeatureStack, Frame};
use crate::geometry::{BBox, IRect};
use crate::integral::{IntegralTensor, PlaneCol, PlaneRows, SplitTensor, SubIndex};
use crate::metrics::evaluate;
use crate::sequence::Sequence;
use crate::tracker::improved::GreyMap;
use crate::tracker::{Tracker, TrackerConfig};
use rayon::prelude::*;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

/// A sequence decoded into memory with its ground truth and initial box.
pub struct LoadedSeq {
    pub name: String,
    pub path: PathBuf,
    pub frames: Vec<Frame>,
    pub gt: Vec<Option<BBox>>,
    pub init: BBox,
    /// what population passes keep of each frame between passes (see [`FramePrep`])
    pub prep: PrepStore,
}

/// Opens and decodes a sequence (first `frames` frames when given); it must have
/// ground truth with a labelled first frame.
pub fn load_sequence(path: &Path, frames: Option<usize>) -> Result<LoadedSeq> {
    let mut seq = Sequence::open(path)?;
    if frames.is_some() {
        seq.truncate(0, frames);
    }
    let gt = seq.ground_truth.clone().ok_or_else(|| {
        Error::file(path, None, "the optimiser needs ground truth (groundtruth_rect.txt) to score descriptors")
    })?;
    let init = seq.initial_box().ok_or_else(|| Error::file(path, None, "the first frame has no ground-truth box"))?;
    let mut out = Vec::new();
    // decoded on every core, a block at a time (the study holds them all anyway)
    for f in seq.block_reader(64)? {
        out.push(f?.frame);
    }
    if out.len() < 2 {
        return Err(Error::file(path, None, format!("{} frame(s): need at least 2 to track", out.len())));
    }
    let n = out.len().min(gt.len());
    out.truncate(n);
    Ok(LoadedSeq {
        name: seq.name.clone(),
        path: path.to_path_buf(),
        prep: PrepStore::new(out.len()),
        frames: out,
        gt: gt[..n].to_vec(),
        init,
    })
}

/// Counted work of scoring `windows` windows of `d` features over a region of
/// `region_px` pixels.
#[inline]
pub fn work_units(windows: usize, region_px: i64, d: usize) -> f64 {
    (windows * d * d) as f64 + (region_px as f64) * (d * (d + 1) / 2) as f64
}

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
/// work that, per frame, one core does while the others wait (measured: a quarter of
/// the lab run). Kept only within the budget ([`set_prep_budget`]); beyond it a pass
/// computes them for itself.
#[derive(Default)]
pub struct FramePrep {
    /// keyed by frame size (`None`: being computed)
    whole: Mutex<HashMap<(u32, u32), Option<Arc<PlanarStack>>>>,
    /// keyed by the factor's bits
    scaled: Mutex<HashMap<u64, Arc<Frame>>>,
    /// the whole (working) frame's grey map, keyed by frame size
    grey: Mutex<HashMap<(u32, u32), GreyMap>>,
    /// bytes held, taken from the budget
    bytes: AtomicUsize,
}

impl FramePrep {
    /// Takes `bytes` from the budget, if they fit.
    fn reserve(&self, bytes: usize) -> bool {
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
    fn release(&self, bytes: usize) {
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
    whole: Mutex<HashMap<(u32, u32), Option<Arc<PlanarStack>>>>,
    /// keyed by region and the size of the frame it is in (trackers may work on the
    /// frame downscaled by different factors)
    /// (and the row Y counts from)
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
    pub(super) fn downscaled(&self, frame: &Frame, k: f64) -> Arc<Frame> {
        let key = k.to_bits();
        if let Some(p) = &self.prep {
            if let Some(f) = p.scaled.lock().unwrap_or_else(|e| e.into_inner()).get(&key) {
                return f.clone();
            }
        }
        if let Some(f) = self.scaled.lock().unwrap_or_else(|e| e.into_inner()).get(&key) {
            return f.clone();
        }
        let f = Arc::new(crate::tracker::improved::resample_with(frame, k, false));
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

    /// The grey map of `region` ([`CovEngine::grey_map`]): a view of the whole frame's,
    /// kept by the sequence or shared by this pass's trackers where they together would
    /// sum at least a frame's pixels, else a map of `region` alone. Its sums are exact,
    /// so every choice gives the same cell means.
    pub(super) fn grey_map(&self, frame: &Frame, region: &IRect) -> GreyMap {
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

/// Whole-frame feature images stored plane by plane (`d` planes of `w x h` values, in
/// the set's catalogue order), so a tracker's row reads its own features' values only
/// (pixel-interleaved images make every row read all of the union's values).
pub(crate) struct PlanarStack {
    set: FeatureSet,
    region: IRect,
    planes: Vec<f64>,
}

impl PlanarStack {
    /// The planes of `st`'s images (the same values).
    fn from_stack(st: &FeatureStack) -> PlanarStack {
        let (n, d) = (st.region.area() as usize, st.d);
        let mut planes = vec![0.0; n * d];
        for (k, plane) in planes.chunks_exact_mut(n.max(1)).enumerate() {
            for (o, px) in plane.iter_mut().zip(st.data.chunks_exact(d)) {
                *o = px[k];
            }
        }
        PlanarStack { set: st.set, region: st.region, planes }
    }

    /// Feature `k`'s plane.
    #[inline]
    fn plane(&self, k: usize) -> &[f64] {
        let n = self.region.area() as usize;
        &self.planes[k * n..(k + 1) * n]
    }
}

/// Where [`ColumnCopy`] reads: pixel-interleaved images, or planes.
#[derive(Clone, Copy)]
enum Images<'a> {
    Pixels(&'a FeatureStack),
    Planes(&'a PlanarStack),
}

impl Images<'_> {
    fn set(&self) -> FeatureSet {
        match self {
            Images::Pixels(s) => s.set,
            Images::Planes(s) => s.set,
        }
    }

    fn region(&self) -> IRect {
        match self {
            Images::Pixels(s) => s.region,
            Images::Planes(s) => s.region,
        }
    }
}

/// Copies the features `set` over `region` out of `src` (images over `region` or over
/// a larger one, for a superset of `set`, or of it less X and Y) one row at a time: a
/// feature `src` has is copied, X and Y it lacks are written as
/// `compute_features_from(.., region, y0, ..)` writes them.
struct ColumnCopy<'a> {
    read: Read<'a>,
    region: IRect,
    y0: i32,
    srcs: Vec<Src>,
    /// the source column of each copied feature (0 for X and Y)
    idx: Vec<usize>,
}

/// How [`ColumnCopy`] reads: rows of pixel images, or the region's features in planes,
/// read in place.
enum Read<'a> {
    Pixels(&'a FeatureStack),
    Planes(PlaneRows<'a>),
}

enum Src {
    Col(usize),
    X,
    Y,
}

impl<'a> ColumnCopy<'a> {
    fn new(src: Images<'a>, region: IRect, y0: i32, set: FeatureSet) -> ColumnCopy<'a> {
        let cols = src.set().features();
        let srcs: Vec<Src> = set
            .features()
            .into_iter()
            .map(|f| match cols.iter().position(|c| *c == f) {
                Some(i) => Src::Col(i),
                None if f == Feature::X => Src::X,
                None if f == Feature::Y => Src::Y,
                None => panic!("feature {f:?} is not in the shared images"),
            })
            .collect();
        debug_assert!(src.region().contains_rect(&region));
        let idx = srcs.iter().map(|s| if let Src::Col(i) = *s { i } else { 0 }).collect();
        let read = match src {
            Images::Planes(st) => {
                let sw = st.region.w as usize;
                let (ox, oy) = ((region.x - st.region.x) as usize, (region.y - st.region.y) as usize);
                let cols = srcs
                    .iter()
                    .map(|s| match *s {
                        Src::Col(i) => PlaneCol::Plane(st.plane(i)),
                        Src::X => PlaneCol::X,
                        Src::Y => PlaneCol::Y,
                    })
                    .collect();
                Read::Planes(PlaneRows { cols, start: oy * sw + ox, stride: sw, y_base: region.y - y0 })
            }
            Images::Pixels(st) => Read::Pixels(st),
        };
        ColumnCopy { read, region, y0, srcs, idx }
    }

    /// Row `y` of the region (`w x d` values) into `o`.
    #[inline]
    fn row(&self, y: usize, o: &mut [f64]) {
        let (w, d) = (self.region.w as usize, self.srcs.len());
        let o = &mut o[..w * d];
        let st = match &self.read {
            Read::Pixels(st) => st,
            Read::Planes(pr) => return pr.row(y, o),
        };
        let sr = st.region;
        let sw = sr.w as usize;
        let (ox, oy) = ((self.region.x - sr.x) as usize, (self.region.y - sr.y) as usize);
        let yv = (y as i32 + self.region.y - self.y0) as f64;
        // the copied columns pixel by pixel (X and Y first take column 0, then are
        // written over)
        let dw = st.d;
        let row = &st.data[((oy + y) * sw + ox) * dw..][..w * dw];
        crate::dispatch_d!(d, gather_pixels(&self.idx, row, dw, o));
        for (k, s) in self.srcs.iter().enumerate() {
            let col = o[k..].iter_mut().step_by(d);
            match *s {
                Src::Col(_) => {}
                Src::X => col.enumerate().for_each(|(x, o)| *o = x as f64),
                Src::Y => col.for_each(|o| *o = yv),
            }
        }
    }
}

/// `o`'s pixels (`D` values each) from `row`'s (`dw` each): value `k` is the row's
/// value `idx[k]`.
#[inline(always)]
fn gather_pixels<const D: usize>(idx: &[usize], row: &[f64], dw: usize, o: &mut [f64]) {
    let idx: [usize; D] = std::array::from_fn(|k| idx[k].min(dw - 1));
    for (o, s) in o.chunks_exact_mut(D).zip(row.chunks_exact(dw)) {
        let o: &mut [f64; D] = o.try_into().unwrap();
        for k in 0..D {
            // SAFETY: idx[k] < dw = s.len() (clamped above)
            o[k] = unsafe { *s.get_unchecked(idx[k]) };
        }
    }
}

/// One chromosome's view of a population pass (see the module header).
pub struct SharedEngine {
    pub shared: Arc<FrameShared>,
    integral: IntegralTensor,
    /// the bottom band's tensor (see [`crate::engine::bands`])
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

    fn grey_map(&mut self, frame: &Frame, region: &IRect) -> GreyMap {
        self.shared.grey_map(frame, region)
    }

    fn covariances(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<PackedCovs>> {
        let mut out = Vec::with_capacity(batches.len());
        for b in batches {
            self.work += work_units(b.windows.len(), b.region.area(), b.sub.len());
            match crate::engine::lattice_of(b) {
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
        // the same bands and per-window path as `CpuEngine::score`, so distances are
        // bit-identical
        let si = (batch.sub != set).then(|| SubIndex::new(batch.sub, set));
        self.work += work_units(batch.windows.len(), batch.region.area(), batch.sub.len());
        let mut out = vec![0.0; batch.windows.len()];
        let Some([(ra, ia), (rb, ib)]) = crate::engine::bands(batch) else {
            self.prepare(frame, batch.region, set);
            score_windows(Sums::One(&self.integral), &batch.windows, None, si.as_ref(), model, &mut out, false);
            return Ok(out);
        };
        // the bottom band into the second tensor, then the top band into the first
        self.built = None;
        self.prepare_from(frame, rb, ra.y, set);
        std::mem::swap(&mut self.integral, &mut self.band2);
        self.built = None;
        self.prepare(frame, ra, set);
        self.built = None;
        // the same sums as `CpuEngine::score`'s (so bit-identical distances)
        let split = Sums::Split(SplitTensor { top: &self.integral, bottom: &self.band2 });
        for (idx, src) in [(&ia, split), (&ib, Sums::One(&self.band2))] {
            let mut o = vec![0.0; idx.len()];
            score_windows(src, &batch.windows, Some(idx), si.as_ref(), model, &mut o, false);
            for (&i, v) in idx.iter().zip(o) {
                out[i] = v;
            }
        }
        Ok(out)
    }
}

/// Wraps any engine and counts the work of its `score` and `covariances` calls (same formula as the
/// population pass, so counted costs do not depend on the scoring path).
/// `inner`, but the working frame comes from the sequence's kept one where there is
/// one (the same pixels): the untimed set-up of the MCT's fresh trackers.
struct KeptFrames<'a> {
    inner: &'a mut dyn CovEngine,
    prep: Option<Arc<FramePrep>>,
}

impl CovEngine for KeptFrames<'_> {
    fn backend(&self) -> &'static str {
        self.inner.backend()
    }
    fn device(&self) -> String {
        self.inner.device()
    }
    fn downscaled(&mut self, frame: &Frame, k: f64) -> Arc<Frame> {
        let kept = self
            .prep
            .as_ref()
            .and_then(|p| p.scaled.lock().unwrap_or_else(|e| e.into_inner()).get(&k.to_bits()).cloned());
        kept.unwrap_or_else(|| self.inner.downscaled(frame, k))
    }
    fn covariances(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<PackedCovs>> {
        self.inner.covariances(frame, set, batches)
    }
    fn same_frame(&mut self, on: bool) {
        self.inner.same_frame(on)
    }
    fn split_windows(&self) -> bool {
        self.inner.split_windows()
    }
    fn score(&mut self, frame: &Frame, set: FeatureSet, batch: &WindowBatch, model: &Model) -> Result<Vec<f64>> {
        self.inner.score(frame, set, batch, model)
    }
}

pub struct CountingEngine<'a> {
    pub inner: &'a mut dyn CovEngine,
    pub work: f64,
}

impl CovEngine for CountingEngine<'_> {
    fn backend(&self) -> &'static str {
        self.inner.backend()
    }
    fn downscaled(&mut self, frame: &Frame, k: f64) -> Arc<Frame> {
        self.inner.downscaled(frame, k)
    }
    fn grey_map(&mut self, frame: &Frame, region: &IRect) -> GreyMap {
        self.inner.grey_map(frame, region)
    }
    fn device(&self) -> String {
        self.inner.device()
    }
    fn covariances(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<PackedCovs>> {
        for b in batches {
            self.work += work_units(b.windows.len(), b.region.area(), b.sub.len());
        }
        self.inner.covariances(frame, set, batches)
    }
    fn same_frame(&mut self, on: bool) {
        self.inner.same_frame(on)
    }
    fn score(&mut self, frame: &Frame, set: FeatureSet, batch: &WindowBatch, model: &Model) -> Result<Vec<f64>> {
        self.work += work_units(batch.windows.len(), batch.region.area(), batch.sub.len());
        self.inner.score(frame, set, batch, model)
    }
}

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

fn tracker_cfg(base: &TrackerConfig, set: FeatureSet) -> TrackerConfig {
    TrackerConfig { features: set, ..base.clone() }
}

/// Tracks every set of `sets` over `seq` in one population-parallel pass.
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
    // tracker does not leave the other cores idle (a lab run's passes of 2-15 trackers
    // used 1.70-1.91 of 2 cores with a barrier per frame, 1.86-1.99 without). Trackers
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

/// Standalone per-frame tracking time of `track.set` in ms (see the module header).
pub fn measure_mct(
    seq: &LoadedSeq,
    base: &TrackerConfig,
    track: &Track,
    engine: &mut dyn CovEngine,
    samples: usize,
    repeats: usize,
) -> Result<f64> {
    let n = seq.frames.len();
    let samples = samples.clamp(1, n - 1);
    let ks: Vec<usize> = (0..samples).map(|i| 1 + i * (n - 1) / samples).collect();
    let cfg = tracker_cfg(base, track.set);
    // the fresh trackers, set once: every repeat steps a copy of each
    let fresh = ks
        .iter()
        .map(|&k| {
            // the chromosome's own box of the previous frame (the initial box after a failure)
            let b = track.boxes[k - 1].unwrap_or(seq.init);
            let mut e = KeptFrames { inner: &mut *engine, prep: seq.prep.frame(k - 1) };
            match Tracker::new(cfg.clone(), &mut e, &seq.frames[k - 1], b) {
                Ok(t) => Ok(t),
                Err(_) => Tracker::new(
                    cfg.clone(),
                    &mut KeptFrames { inner: &mut *engine, prep: seq.prep.frame(0) },
                    &seq.frames[0],
                    seq.init,
                ),
            }
        })
        .collect::<Result<Vec<Tracker>>>()?;
    let mut per_repeat = Vec::new();
    for _ in 0..repeats.max(1) {
        let mut total = 0.0;
        let mut count = 0usize;
        for (&k, t) in ks.iter().zip(&fresh) {
            if let Ok(r) = t.clone().step(engine, &seq.frames[k]) {
                total += r.seconds;
                count += 1;
            }
        }
        if count > 0 {
            per_repeat.push(total / count as f64 * 1e3);
        }
    }
    if per_repeat.is_empty() {
        return Ok(f64::NAN);
    }
    per_repeat.sort_by(f64::total_cmp);
    Ok(per_repeat[per_repeat.len() / 2])
}

/// Accuracy measurements of one track.
pub struct TrackScore {
    pub cle: f64,
    pub p20: f64,
    pub auc: f64,
    pub final_area_ratio: f64,
}

pub fn score_track(seq: &LoadedSeq, t: &Track) -> TrackScore {
    let m = evaluate(&t.boxes, &seq.gt);
    let last = t.boxes.iter().rev().flatten().next().copied().unwrap_or(seq.init);
    TrackScore {
        cle: m.mean_centre_error,
        p20: m.precision_at_20,
        auc: m.success_auc,
        final_area_ratio: last.area() / seq.init.area().max(1e-9),
    }
}

/// Whatever turns chromosomes into records (the tracker, or a precomputed table).
pub trait Scorer {
    /// Scores `sets` (all distinct); `progress` is called with finished work units.
    fn score(&mut self, sets: &[FeatureSet], progress: &mut dyn FnMut(u64)) -> Result<Vec<Record>>;
    /// Work units [`score`](Self::score) reports for `n` chromosomes.
    fn units(&self, n: usize) -> u64 {
        n as u64
    }
    /// A resumed run's records so far, in evaluation order (the cost model's
    /// measurements are among them).
    fn restore(&mut self, _recs: &[Record]) {}
    /// Brings a cached record's modelled cost up to date with the cost model.
    fn refresh(&self, _r: &mut Record) {}
    /// Records of `sets` with measured MCTs, for those whose MCT was modelled (none
    /// without a cost model).
    fn confirm(&mut self, _sets: &[FeatureSet]) -> Result<Vec<Record>> {
        Ok(Vec::new())
    }
    /// The cost model's account for the summary, if there is one.
    fn cost_model(&self) -> Option<&Calibration> {
        None
    }
    /// Where the scorer's time went, if it tracks.
    fn timing(&self) -> Option<StudyTiming> {
        None
    }
    /// The shape of its population passes (speed only, never a result).
    fn set_pass(&mut self, _p: PassShape) {}
    /// A resumed run's timing so far (from its checkpoint), to count on from.
    fn resume_timing(&mut self, _t: StudyTiming) {}
}

/// How population passes are cut (`--pass-size`, `--pass-groups`): speed only, the
/// records are the same for any shape.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PassShape {
    /// most chromosomes per pass (an exhaustive run also checkpoints after each)
    pub size: usize,
    /// GPU passes: groups of trackers whose engine calls are made separately, so one
    /// group's GPU call overlaps the others' CPU work (see
    /// [`super::gpu_pass::track_population_coalesced`])
    pub groups: usize,
}

/// Chromosomes a population pass takes by default.
pub const DEFAULT_PASS_SIZE: usize = 128;

impl Default for PassShape {
    fn default() -> PassShape {
        PassShape { size: DEFAULT_PASS_SIZE, groups: 1 }
    }
}

/// Scoring by running the tracker over sequences.
pub struct Study {
    pub seqs: Vec<LoadedSeq>,
    pub base: TrackerConfig,
    pub backend: Backend,
    pub measure_mct: bool,
    pub mct_samples: usize,
    pub mct_repeats: usize,
    /// score chromosomes one by one on the backend's engine instead of in a population
    /// pass (the CPU's [`track_population`], or the GPU's
    /// [`super::gpu_pass::track_population_coalesced`] when the engine is a GPU)
    pub independent: bool,
    /// population passes' size and GPU groups
    pub pass: PassShape,
    /// the calibrated cost model (`--cost calibrated`): only the genotypes it picks are
    /// measured (`measure_mct` must be on), the others get its prediction
    pub calibration: Option<Calibration>,
    /// where this study's time went (tracking passes, MCT measurements)
    pub timing: StudyTiming,
    engine: Option<Box<dyn CovEngine>>,
}

/// Wall time a [`Study`] spent tracking and measuring, and how much it tracked (a
/// resumed run adds to what its checkpoint recorded, so its counts are those of an
/// uninterrupted run).
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct StudyTiming {
    /// seconds in tracking passes (population passes or independent runs)
    pub track_s: f64,
    /// chromosome-frames tracked in them (chromosomes x frames stepped)
    pub chromosome_frames: u64,
    /// seconds in MCT measurements, and how many (genotype x sequence)
    pub mct_s: f64,
    pub mct_measurements: u64,
    /// GPU population passes ([`super::gpu_pass`]): engine calls made, the trackers'
    /// requests they answered (0 on the CPU), and seconds in those calls
    pub gpu_calls: u64,
    pub gpu_requests: u64,
    pub gpu_s: f64,
}

impl StudyTiming {
    pub fn line(&self) -> String {
        let gpu = if self.gpu_calls > 0 {
            format!(
                " (GPU: {} calls answered {} tracker requests in {:.1} s)",
                self.gpu_calls, self.gpu_requests, self.gpu_s
            )
        } else {
            String::new()
        };
        format!(
            "tracking: {} chromosome-frames in {:.1} s ({:.0}/s){gpu}; MCT: {} measurements in {:.1} s",
            self.chromosome_frames,
            self.track_s,
            self.chromosome_frames as f64 / self.track_s.max(1e-9),
            self.mct_measurements,
            self.mct_s
        )
    }
}

impl Study {
    pub fn new(seqs: Vec<LoadedSeq>, base: TrackerConfig, backend: Backend, measure_mct: bool) -> Study {
        Study {
            seqs,
            base,
            backend,
            measure_mct,
            mct_samples: 8,
            mct_repeats: 3,
            independent: false,
            pass: PassShape::default(),
            calibration: None,
            timing: StudyTiming::default(),
            engine: None,
        }
    }

    /// Predicts the MCT of most genotypes from those measured (see [`super::calibrate`]).
    pub fn with_calibration(mut self, p: CalibrationParams) -> Study {
        self.calibration = Some(Calibration::new(p));
        self
    }

    fn engine(&mut self) -> Result<&mut dyn CovEngine> {
        if self.engine.is_none() {
            self.engine = Some(make_engine(self.backend)?);
        }
        Ok(self.engine.as_mut().unwrap().as_mut())
    }

    /// Tracks of `sets` on sequence `i` (population pass or independent runs).
    pub fn tracks(&mut self, i: usize, sets: &[FeatureSet]) -> Result<Vec<Track>> {
        if !self.independent && self.backend != Backend::Cpu {
            self.engine()?;
            let engine = self.engine.as_mut().unwrap().as_mut();
            // `auto` without a real GPU is the CPU engine: the CPU pass then
            if engine.backend() == "gpu" {
                let (tracks, stats) = super::gpu_pass::track_population_coalesced(
                    &self.seqs[i],
                    &self.base,
                    sets,
                    engine,
                    self.pass.groups,
                )?;
                self.timing.gpu_calls += stats.calls;
                self.timing.gpu_requests += stats.requests;
                self.timing.gpu_s += stats.engine_s;
                return Ok(tracks);
            }
        }
        if self.independent {
            self.engine()?;
            let engine = self.engine.as_mut().unwrap().as_mut();
            sets.iter().map(|&s| track_independent(&self.seqs[i], &self.base, s, engine)).collect()
        } else {
            track_population(&self.seqs[i], &self.base, sets)
        }
    }
}

impl Scorer for Study {
    fn units(&self, n: usize) -> u64 {
        (n * self.seqs.len()) as u64
    }

    fn score(&mut self, sets: &[FeatureSet], progress: &mut dyn FnMut(u64)) -> Result<Vec<Record>> {
        // which of them are measured (all, unless a cost model picks)
        let measure: Vec<bool> = match &mut self.calibration {
            Some(c) => (0..sets.len()).map(|j| self.measure_mct && c.measures(c.scored + j)).collect(),
            None => vec![self.measure_mct; sets.len()],
        };
        let mut recs = self.score_with(sets, &measure, progress)?;
        if let Some(c) = &mut self.calibration {
            c.scored += sets.len();
            for r in recs.iter().filter(|r| r.mct_src == MctSource::Measured) {
                c.add(r);
            }
            c.refit();
            for r in &mut recs {
                if self.measure_mct && r.mct_src == MctSource::None {
                    // picked, but no step could be timed: the model's value instead
                    r.mct_src = MctSource::Model;
                }
                c.refresh(r);
            }
        }
        Ok(recs)
    }

    fn restore(&mut self, recs: &[Record]) {
        if let Some(c) = &mut self.calibration {
            c.restore(recs);
        }
    }

    fn refresh(&self, r: &mut Record) {
        if let Some(c) = &self.calibration {
            c.refresh(r);
        }
    }

    fn confirm(&mut self, sets: &[FeatureSet]) -> Result<Vec<Record>> {
        if self.calibration.is_none() || !self.measure_mct || sets.is_empty() {
            return Ok(Vec::new());
        }
        self.score_with(sets, &vec![true; sets.len()], &mut |_| {})
    }

    fn cost_model(&self) -> Option<&Calibration> {
        self.calibration.as_ref()
    }

    fn timing(&self) -> Option<StudyTiming> {
        Some(self.timing)
    }

    fn set_pass(&mut self, p: PassShape) {
        self.pass = p;
    }

    fn resume_timing(&mut self, t: StudyTiming) {
        self.timing = t;
    }
}

impl Study {
    /// Tracks `sets` over every sequence and measures the MCT of those `measure` says
    /// (the others' `mct_src` is `Model` when a cost model will predict it, else `None`).
    fn score_with(
        &mut self,
        sets: &[FeatureSet],
        measure: &[bool],
        progress: &mut dyn FnMut(u64),
    ) -> Result<Vec<Record>> {
        let ns = self.seqs.len() as f64;
        let modelled = self.calibration.is_some() && self.measure_mct;
        let mut recs: Vec<Record> = sets
            .iter()
            .zip(measure)
            .map(|(&s, &m)| Record {
                set: s,
                mct_ms: if m { 0.0 } else { f64::NAN },
                mct_src: if m {
                    MctSource::Measured
                } else if modelled {
                    MctSource::Model
                } else {
                    MctSource::None
                },
                work: 0.0,
                cle: 0.0,
                p20: 0.0,
                auc: 0.0,
                collapsed: false,
                final_area_ratio: f64::INFINITY,
            })
            .collect();
        for i in 0..self.seqs.len() {
            for (ci, chunk) in sets.chunks(self.pass.size.max(1)).enumerate() {
                let t0 = std::time::Instant::now();
                let tracks = self.tracks(i, chunk)?;
                self.timing.track_s += t0.elapsed().as_secs_f64();
                self.timing.chromosome_frames += (chunk.len() * (self.seqs[i].frames.len() - 1)) as u64;
                for (j, t) in tracks.iter().enumerate() {
                    let r = &mut recs[ci * self.pass.size.max(1) + j];
                    let s = score_track(&self.seqs[i], t);
                    // a missing (infinite) CLE stays infinite in the mean
                    r.cle += s.cle / ns;
                    r.p20 += s.p20 / ns;
                    r.auc += s.auc / ns;
                    r.work += t.work / ns;
                    r.final_area_ratio = r.final_area_ratio.min(s.final_area_ratio);
                    r.collapsed |= s.final_area_ratio < 0.25;
                    if r.mct_src == MctSource::Measured {
                        self.engine()?;
                        let t0 = std::time::Instant::now();
                        let engine = self.engine.as_mut().unwrap().as_mut();
                        let m = measure_mct(&self.seqs[i], &self.base, t, engine, self.mct_samples, self.mct_repeats)?;
                        self.timing.mct_s += t0.elapsed().as_secs_f64();
                        self.timing.mct_measurements += 1;
                        r.mct_ms += m / ns;
                    }
                }
                progress(chunk.len() as u64);
            }
        }
        for r in &mut recs {
            if r.mct_src == MctSource::Measured && r.mct_ms.is_nan() {
                // no step could be timed
                r.mct_src = MctSource::None;
            }
        }
        Ok(recs)
    }
}

/// Scoring by looking chromosomes up in a table of precomputed records.
pub struct TableScorer {
    pub table: BTreeMap<FeatureSet, Record>,
    pub source: PathBuf,
}

impl Scorer for TableScorer {
    fn score(&mut self, sets: &[FeatureSet], progress: &mut dyn FnMut(u64)) -> Result<Vec<Record>> {
        let r = sets
            .iter()
            .map(|s| {
                self.table.get(s).cloned().ok_or_else(|| {
                    Error::file(
                        &self.source,
                        None,
                        format!("descriptor {s} ({}) is not in the objectives table", s.bit_string()),
                    )
                })
            })
            .collect::<Result<Vec<_>>>()?;
        progress(sets.len() as u64);
        Ok(r)
    }
}

/// Every record evaluated so far, with the order of first evaluation (the count of
/// distinct evaluations is `order.len()`).
#[derive(Clone, Debug, Default)]
pub struct Cache {
    pub map: BTreeMap<FeatureSet, Record>,
    pub order: Vec<FeatureSet>,
}

impl Cache {
    pub fn insert(&mut self, r: Record) {
        if !self.map.contains_key(&r.set) {
            self.order.push(r.set);
        }
        self.map.insert(r.set, r);
    }

    /// Records of `sets`, scoring (in one batch) those not cached yet.
    pub fn evaluate(
        &mut self,
        scorer: &mut dyn Scorer,
        sets: &[FeatureSet],
        progress: &mut dyn FnMut(u64),
    ) -> Result<Vec<Record>> {
        let mut todo: Vec<FeatureSet> = Vec::new();
        for s in sets {
            if !self.map.contains_key(s) && !todo.contains(s) {
                todo.push(*s);
            }
        }
        if !todo.is_empty() {
            for r in scorer.score(&todo, progress)? {
                self.insert(r);
            }
            // a cost model's fit moved: its earlier predictions follow
            for r in self.map.values_mut() {
                if r.mct_src == MctSource::Model {
                    scorer.refresh(r);
                }
            }
        }
        Ok(sets.iter().map(|s| self.map[s].clone()).collect())
    }

    pub fn records(&self) -> Vec<Record> {
        self.order.iter().map(|s| self.map[s].clone()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_from_planes_equal_rows_from_pixel_images() {
        // a frame with distinct values everywhere, its images of the union less X, Y
        let (w, h) = (23u32, 17u32);
        let rgb = (0..w * h * 3).map(|i| ((i * 37 + i / 5) % 251) as u8).collect();
        let frame = Frame::new(w, h, rgb);
        let union = FeatureSet::parse("R,B,Ix,Iy,Iyy,Mag,Dir").unwrap();
        let mut st = FeatureStack { set: union, region: frame.bounds(), d: 0, data: Vec::new() };
        compute_features_from(&frame, frame.bounds(), 0, union, &mut st);
        let planes = PlanarStack::from_stack(&st);
        assert_eq!(planes.planes.len(), st.data.len());
        let region = IRect::new(4, 3, 11, 9);
        for names in ["R,B,Iyy", "X,Y,Dir", "R,X,Iy,Mag,Y", "B"] {
            let set = FeatureSet::parse(names).unwrap();
            let d = set.len();
            // the reference: the region's own images (X, Y counted from row 3)
            let mut own = FeatureStack { set, region, d: 0, data: Vec::new() };
            compute_features_from(&frame, region, region.y, set, &mut own);
            let (a, b) = (
                ColumnCopy::new(Images::Pixels(&st), region, region.y, set),
                ColumnCopy::new(Images::Planes(&planes), region, region.y, set),
            );
            let (mut ra, mut rb) = (vec![f64::NAN; region.w as usize * d], vec![f64::NAN; region.w as usize * d]);
            for y in 0..region.h as usize {
                a.row(y, &mut ra);
                b.row(y, &mut rb);
                let want = &own.data[y * region.w as usize * d..][..region.w as usize * d];
                assert_eq!(ra, want, "{names}, row {y}, pixel images");
                assert_eq!(rb, want, "{names}, row {y}, planes");
            }
        }
    }
}
