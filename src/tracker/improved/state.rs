//! Per-track state of the improved tracker ([`ImprovedState`]): the part models and
//! their history, size, centre and motion, the colour and template models, and the
//! per-frame step in named phases (prediction, coarse search, fine search and local
//! descent, scales, then confidence and model update). Windows are scored here: each
//! window's part descriptors against the part models, combined by
//! [`combine_parts`].

use super::appearance::{ColourModel, LikelihoodMap, TemplateModel};
use super::config::{ImprovedConfig, MAX_GRID};
use super::parts::{
    combine_parts, part_rects, part_rects_fixed, parts_fit, scale_xy, working_factor, xy_indices, MAX_PARTS, PACKED_MAX,
};
use super::search::{grid, rect_centre, union_all, window_at, Search, REFINE_MOVES};
use crate::covariance::SymMat;
use crate::distance::{log_euclidean_mean_of_logs, spd_log, Model};
use crate::engine::{CovEngine, PackedCovs, WindowBatch};
use crate::error::{Error, Result};
use crate::features::{FeatureSet, MAX_FEATURES};
use crate::geometry::{BBox, IRect};
use crate::image::{enlarge_region, Frame, GreyMap};
use crate::metrics::median;
use crate::tracker::confidence::{Assessment, Confidence, TrackState};
use crate::tracker::config::TrackerConfig;
use crate::tracker::original::{min_window_ok, validate_box};
use nalgebra::DMatrix;
use rayon::prelude::*;
use std::collections::VecDeque;

/// Per-thread scratch of the window scoring loop (reused without re-zeroing: every
/// entry read is written first).
struct PartScratch {
    /// four parts' descriptors
    q: [[f64; PACKED_MAX]; 4],
    /// their factorisations' lanes
    l8: crate::covariance::Lanes8,
}

impl Default for PartScratch {
    fn default() -> Self {
        PartScratch { q: [[0.0; PACKED_MAX]; 4], l8: Default::default() }
    }
}

thread_local! {
    static PART_SCRATCH: std::cell::RefCell<Box<PartScratch>> = std::cell::RefCell::new(Box::default());
}

/// Bounds of the working frame of `full` at factor `k` (area-resampled down for `k` > 1,
/// as [`crate::image::resample_with`] sizes it; enlarged for `k` < 1).
fn work_bounds(full: &Frame, k: f64) -> IRect {
    let (w, h) = ((full.width as f64 / k).floor().max(1.0), (full.height as f64 / k).floor().max(1.0));
    IRect::new(0, 0, w as i32, h as i32)
}

/// Fraction of the median coarse distance below which the confidence reference never
/// falls.
const REF_FLOOR_FRAC: f64 = 0.02;

/// One frame's outcome of the improved tracker.
pub(crate) struct ImprovedStep {
    pub(crate) bbox: BBox,
    pub(crate) distance: f64,
    pub(crate) candidates: usize,
    pub(crate) assessment: Assessment,
    pub(crate) model_updated: bool,
}

/// The state of one improved track: its models, box and motion (see the module header
/// of [`super`]).
#[derive(Clone)]
pub(crate) struct ImprovedState {
    set: FeatureSet,
    d: usize,
    xy: (Option<usize>, Option<usize>),
    /// positions of X and Y (they get no mean in the embedding)
    xy_pos: (Option<usize>, Option<usize>),
    use_parts: bool,
    grid: usize,
    /// parts per window
    np: usize,
    /// mean weight of the embedding (0: plain covariances)
    beta: f64,
    /// relative ridge on the diagonal of the part covariances
    ridge: f64,
    /// per part: the first frame's feature means (origin of the embedding's means)
    mu0: Vec<Vec<f64>>,
    /// per part: log of the first frame's (normalised) descriptor
    anchor_logs: Vec<DMatrix<f64>>,
    /// per accepted frame, per part: logs of the descriptors
    recent: VecDeque<Vec<DMatrix<f64>>>,
    /// per part: current model (normalised coordinates)
    models: Vec<Model>,
    size: (f64, f64),
    min_size: (f64, f64),
    /// continuous 0-based centre of the last box
    centre: (f64, f64),
    /// last accepted centre (search anchor while lost)
    anchor_centre: (f64, f64),
    velocity: (f64, f64),
    /// working-resolution factor >= 1 (frames are area-resampled down by it)
    k: f64,
    /// colour histograms of the target and its surround (with `colour_weight` > 0)
    colour: Option<ColourModel>,
    /// grid of cell intensities of the target (with `template_weight` > 0)
    template: Option<TemplateModel>,
    pub(crate) bbox: BBox,
}

/// Scored candidate: window and combined distance, plus where its part covariances are
/// (materialised only for the winner: copying every candidate's would cost more than
/// scoring it).
struct Scored {
    win: IRect,
    dist: f64,
    /// distance with the spatial prior (what is minimised)
    cost: f64,
    /// the batch's covariances and this window's first part in them
    src: std::sync::Arc<PackedCovs>,
    first: usize,
}

/// What every window's distance is multiplied by: the spatial prior around the
/// prediction (`motion_weight`), the colour term (`colour_weight`) and the template
/// term (`template_weight`), each with its map of the frame's search region.
struct Prior<'a> {
    pred: (f64, f64),
    motion_weight: f64,
    /// the box size offsets from the prediction are relative to
    size: (f64, f64),
    colour: Option<LikelihoodMap>,
    colour_weight: f64,
    template: Option<&'a TemplateModel>,
    grey: Option<GreyMap>,
    template_weight: f64,
}

impl Prior<'_> {
    /// The factor of window `r`: `(1 + motion) (1 + colour) (1 + template)`, the terms
    /// without a model left out.
    #[inline]
    fn factor(&self, r: &IRect) -> f64 {
        let (pred, (pw, ph), mw) = (self.pred, self.size, self.motion_weight);
        let c = rect_centre(r);
        let mut p = 1.0 + mw * (((c.0 - pred.0) / pw).powi(2) + ((c.1 - pred.1) / ph).powi(2));
        if let Some(m) = &self.colour {
            p *= 1.0 + self.colour_weight * (1.0 - m.mean(r));
        }
        if let (Some(t), Some(g)) = (self.template, &self.grey) {
            p *= 1.0 + self.template_weight * (1.0 - t.ncc(g, r)) / 2.0;
        }
        p
    }
}

/// [`ImprovedState::descriptor_packed`] for `D = st.d` known at compile time (its loops
/// unrolled; the same operations, so the same values).
#[inline(always)]
fn descriptor_fixed<const D: usize>(
    st: &ImprovedState,
    covs: &PackedCovs,
    i: usize,
    pr: &IRect,
    part: usize,
    out: &mut [f64; PACKED_MAX],
) -> usize {
    let d = D;
    let t = d * (d + 1) / 2;
    let c = &covs.data[i * t..(i + 1) * t];
    let ridge = 1.0 + st.ridge;
    let mut s = [1.0f64; MAX_FEATURES];
    if let Some(k) = st.xy.0 {
        s[k] = 1.0 / pr.w as f64;
    }
    if let Some(k) = st.xy.1 {
        s[k] = 1.0 / pr.h as f64;
    }
    let embed = st.beta != 0.0;
    let mut delta = [0.0f64; MAX_FEATURES];
    if embed {
        for (k, (m, m0)) in covs.mean(i).iter().zip(&st.mu0[part]).enumerate() {
            if Some(k) != st.xy_pos.0 && Some(k) != st.xy_pos.1 {
                delta[k] = st.beta * (m - m0);
            }
        }
    }
    let scaled = |k: usize, a: usize, b: usize| c[k] * (s[a] * s[b]) * if a == b { ridge } else { 1.0 };
    let mut k = 0;
    if !embed {
        for a in 0..d {
            for b in a..d {
                out[k] = scaled(k, a, b);
                k += 1;
            }
        }
        return d;
    }
    let mut o = 0;
    for a in 0..d {
        for b in a..d {
            out[o] = scaled(k, a, b) + delta[a] * delta[b];
            k += 1;
            o += 1;
        }
        out[o] = delta[a];
        o += 1;
    }
    out[o] = 1.0;
    d + 1
}

impl ImprovedState {
    pub(crate) fn new(
        cfg: &TrackerConfig,
        engine: &mut dyn CovEngine,
        full: &Frame,
        init: BBox,
    ) -> Result<ImprovedState> {
        let set = cfg.features;
        let d = set.len();
        let ic = &cfg.improved;
        let r0 = validate_box(&init, full, d)?;
        if ic.mean_weight > 0.0 && d + 1 > MAX_FEATURES {
            return Err(Error::input(format!(
                "mean_weight > 0 embeds {d} features in {} dimensions, more than {}; set mean_weight=0",
                d + 1,
                MAX_FEATURES
            )));
        }
        let mut k = working_factor(r0.w as f64, r0.h as f64, ic);
        // never so small that the parts (or the window) stop being valid
        while k > 1.0 && ic.parts && !parts_fit((r0.w as f64 / k) as i32, (r0.h as f64 / k) as i32, d, ic.grid) {
            k = (k - ic.work_step).max(1.0);
        }
        let kf = k;
        // an enlarged frame is made over the box and one box around it (the colour ring)
        let (scaled, origin) = if k < 1.0 {
            let (x, y) = ((r0.x as f64 / kf).floor() as i32, (r0.y as f64 / kf).floor() as i32);
            let (w, h) = ((r0.w as f64 / kf).ceil() as i32, (r0.h as f64 / kf).ceil() as i32);
            let crop = IRect::new(x - w, y - h, 3 * w, 3 * h).intersect(&work_bounds(full, k));
            (std::sync::Arc::new(enlarge_region(full, k, &crop)), (crop.x as f64, crop.y as f64))
        } else {
            (engine.downscaled(full, k), (0.0, 0.0))
        };
        let frame: &Frame = &scaled;
        let winit = BBox::new(
            (r0.x as f64) / kf + 1.0 - origin.0,
            (r0.y as f64) / kf + 1.0 - origin.1,
            r0.w as f64 / kf,
            r0.h as f64 / kf,
        );
        let r = validate_box(&winit, frame, d)?;
        let centre = rect_centre(&r);
        let centre = (centre.0 + origin.0, centre.1 + origin.1);
        let use_parts = ic.parts && parts_fit(r.w, r.h, d, ic.grid);
        let xy = if ic.normalise_xy { xy_indices(set) } else { (None, None) };
        let np = part_rects(&r, use_parts, ic.grid).len();
        let mut st = ImprovedState {
            set,
            d,
            xy,
            xy_pos: xy_indices(set),
            use_parts,
            grid: ic.grid,
            np,
            beta: ic.mean_weight,
            ridge: ic.ridge,
            mu0: Vec::new(),
            anchor_logs: Vec::new(),
            recent: VecDeque::new(),
            models: Vec::new(),
            size: (r.w as f64, r.h as f64),
            min_size: (0.0, 0.0),
            centre,
            anchor_centre: centre,
            velocity: (0.0, 0.0),
            k,
            colour: (ic.colour_weight > 0.0).then(|| ColourModel::new(frame, &r)),
            template: if ic.template_weight > 0.0 { TemplateModel::new(frame, &r) } else { None },
            bbox: BBox::from_irect(&r0),
        };
        // smallest size: parts (if used) stay valid windows, and at most 4x shrinkage
        let side = |k: f64| ((d + 2) as f64).sqrt().ceil() * k;
        let k = if !use_parts {
            1.0
        } else if ic.grid >= 2 {
            ic.grid.min(MAX_GRID) as f64
        } else {
            2.0
        };
        st.min_size = ((r.w as f64 / 4.0).max(side(k)).max(2.0 * k), (r.h as f64 / 4.0).max(side(k)).max(2.0 * k));
        let covs = st.part_covs(engine, frame, &[r], None)?;
        st.mu0 = (0..np).map(|k| covs.mean(k).to_vec()).collect();
        for (k, pr) in part_rects(&r, use_parts, ic.grid).iter().enumerate() {
            let c = st.descriptor(&covs, k, pr, k);
            st.anchor_logs.push(spd_log(&c));
            st.models.push(Model::new(cfg.metric, c));
        }
        Ok(st)
    }

    /// Moves the track to `init` (full-frame coordinates of `full`), keeping the models,
    /// their history and the scale limits; the motion estimate restarts.
    pub(crate) fn reseat(&mut self, full: &Frame, init: BBox) -> Result<()> {
        let r0 = validate_box(&init, full, self.d)?;
        let kf = self.k;
        let c = rect_centre(&r0);
        let (fw, fh) = ((full.width as f64 / kf).floor().max(1.0), (full.height as f64 / kf).floor().max(1.0));
        self.centre = ((c.0 / kf).clamp(0.0, fw), (c.1 / kf).clamp(0.0, fh));
        self.anchor_centre = self.centre;
        self.velocity = (0.0, 0.0);
        self.size = ((r0.w as f64 / kf).clamp(self.min_size.0, fw), (r0.h as f64 / kf).clamp(self.min_size.1, fh));
        self.bbox = BBox::from_irect(&r0);
        Ok(())
    }

    pub(crate) fn set_whole_model(&mut self, m: Model) {
        self.models[0] = m;
    }

    pub(crate) fn whole_model(&self) -> &Model {
        &self.models[0]
    }

    /// Descriptor of window `i` of `covs` (rectangle `pr`) as part `part` of a window:
    /// its covariance, size-normalised, and with `beta` > 0 embedded with its mean.
    fn descriptor(&self, covs: &PackedCovs, i: usize, pr: &IRect, part: usize) -> SymMat {
        let mut u = [0.0f64; PACKED_MAX];
        let e = self.descriptor_packed(covs, i, pr, part, &mut u);
        SymMat::from_upper(e, &u)
    }

    /// [`Self::descriptor`] as a packed upper triangle (the scoring loop: no matrix
    /// copies); returns its dimension (`d`, or `d + 1` embedded). The same values as
    /// `SymMat::gaussian_embedding` of the normalised covariance.
    #[inline(always)]
    fn descriptor_packed(
        &self,
        covs: &PackedCovs,
        i: usize,
        pr: &IRect,
        part: usize,
        out: &mut [f64; PACKED_MAX],
    ) -> usize {
        crate::dispatch_d!(self.d, descriptor_fixed(self, covs, i, pr, part, out))
    }

    /// Distance of part `part`'s model to window `i` of `covs` (`u`: scratch, reused by
    /// the caller across parts, so no distance zeroes a fresh one).
    #[inline(always)]
    fn part_distance(&self, covs: &PackedCovs, i: usize, pr: &IRect, part: usize, u: &mut [f64; PACKED_MAX]) -> f64 {
        let e = self.descriptor_packed(covs, i, pr, part, u);
        self.models[part].distance_packed(&u[..e * (e + 1) / 2])
    }

    /// One batch's covariances and means from the engine, checked to cover its windows.
    fn batch_covs(&self, engine: &mut dyn CovEngine, frame: &Frame, batch: &WindowBatch) -> Result<PackedCovs> {
        let covs = engine
            .covariances(frame, self.set, std::slice::from_ref(batch))?
            .pop()
            .ok_or_else(|| Error::Tracking("backend returned no covariances".into()))?;
        if covs.len() != batch.windows.len() || covs.means.len() != covs.len() * covs.d {
            return Err(Error::Tracking(format!(
                "backend returned {} covariances for {} windows",
                covs.len(),
                batch.windows.len()
            )));
        }
        Ok(covs)
    }

    /// Covariances of every part of every window, one engine call, over `region` (the
    /// frame's search region, so the engine can reuse its tensors) or the windows' union.
    fn part_covs(
        &self,
        engine: &mut dyn CovEngine,
        frame: &Frame,
        wins: &[IRect],
        region: Option<IRect>,
    ) -> Result<PackedCovs> {
        let mut windows = Vec::with_capacity(wins.len() * self.np);
        for w in wins {
            windows.extend_from_slice(&part_rects_fixed(w, self.use_parts, self.grid));
        }
        let u = union_all(&windows);
        let region = region.map_or(u, |r| if r.contains_rect(&u) { r } else { r.union(&u) });
        self.batch_covs(engine, frame, &WindowBatch { region, windows, sub: self.set })
    }

    /// The combined part distance of window `win`, the `i`-th of `covs`' batch (the
    /// scoring loop's body; `sc`: the thread's scratch).
    #[inline(always)]
    fn window_distance(&self, covs: &PackedCovs, win: &IRect, i: usize, sc: &mut PartScratch) -> f64 {
        let np = self.np;
        let parts = part_rects_fixed(win, self.use_parts, self.grid);
        let mut ds = [0.0f64; MAX_PARTS];
        let t = |e: usize| e * (e + 1) / 2;
        // four parts at a time, then two (their factorisations interleave)
        let mut k = 0;
        while k + 3 < parts.len() {
            let four = std::array::from_fn(|j| (i * np + k + j, parts[k + j], k + j));
            [ds[k], ds[k + 1], ds[k + 2], ds[k + 3]] = self.four_distances(covs, four, sc);
            k += 4;
        }
        let [u, v, ..] = &mut sc.q;
        while k + 1 < parts.len() {
            let e = self.descriptor_packed(covs, i * np + k, &parts[k], k, u);
            let f = self.descriptor_packed(covs, i * np + k + 1, &parts[k + 1], k + 1, v);
            let ms = &self.models[k..k + 2];
            [ds[k], ds[k + 1]] = Model::distance_packed2(&ms[0], &ms[1], &u[..t(e)], &v[..t(f)]);
            k += 2;
        }
        if k < parts.len() {
            ds[k] = self.part_distance(covs, i * np + k, &parts[k], k, u);
        }
        combine_parts(&ds[..np])
    }

    /// Distances of four windows of `covs`' batch, each `(index, rectangle, part)`, to
    /// their parts' models (the four factorisations interleave; the same values as one
    /// at a time): the four-at-once step of [`Self::window_distance`] and
    /// [`Self::whole_distances`].
    #[inline(always)]
    fn four_distances(&self, covs: &PackedCovs, four: [(usize, IRect, usize); 4], sc: &mut PartScratch) -> [f64; 4] {
        let t = |e: usize| e * (e + 1) / 2;
        let PartScratch { q, l8 } = sc;
        let mut e = [0usize; 4];
        for (j, (i, r, part)) in four.iter().enumerate() {
            e[j] = self.descriptor_packed(covs, *i, r, *part, &mut q[j]);
        }
        let ms = four.map(|(_, _, part)| &self.models[part]);
        Model::distance_packed4(ms, [&q[0][..t(e[0])], &q[1][..t(e[1])], &q[2][..t(e[2])], &q[3][..t(e[3])]], l8)
    }

    /// [`Self::window_distance`] compiled for AVX2 (the same operations, so the same
    /// bits: lanes of the factorisations in wider registers).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn window_distance_avx2(&self, covs: &PackedCovs, win: &IRect, i: usize, sc: &mut PartScratch) -> f64 {
        self.window_distance(covs, win, i, sc)
    }

    /// Whole-box distances (part 0's model) of windows `wins`, the `first`-th onwards of
    /// `covs`' batch, into `out`: four at a time (their factorisations interleave; the
    /// same values as one at a time).
    #[inline(always)]
    fn whole_distances(&self, covs: &PackedCovs, wins: &[IRect], first: usize, out: &mut [f64], sc: &mut PartScratch) {
        let mut k = 0;
        while k + 3 < wins.len() {
            let four = std::array::from_fn(|j| (first + k + j, wins[k + j], 0));
            let v = self.four_distances(covs, four, sc);
            out[k..k + 4].copy_from_slice(&v);
            k += 4;
        }
        for k in k..wins.len() {
            out[k] = self.part_distance(covs, first + k, &wins[k], 0, &mut sc.q[0]);
        }
    }

    /// [`Self::whole_distances`] compiled for AVX2 (the same operations, so the same bits).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn whole_distances_avx2(
        &self,
        covs: &PackedCovs,
        wins: &[IRect],
        first: usize,
        out: &mut [f64],
        sc: &mut PartScratch,
    ) {
        self.whole_distances(covs, wins, first, out, sc)
    }

    /// The coarse grid's raw distances: each whole-box window of `batch` (all of size
    /// `size`) to the whole-box model (part 0), the same descriptor the fine stage
    /// scores (X, Y normalised by the window size, ridge, means).
    fn coarse_distances(
        &self,
        engine: &mut dyn CovEngine,
        frame: &Frame,
        batch: &WindowBatch,
        size: (i32, i32),
    ) -> Result<Vec<f64>> {
        if self.beta == 0.0 && self.ridge == 0.0 {
            // the fused path: the model brought to this window size instead of every
            // candidate normalised (a congruence, under which JBLD is invariant; the
            // candidates' relative ridge has no such counterpart, so it takes the other
            // path)
            let mut cm = self.models[0].cov;
            if self.xy != (None, None) {
                scale_xy(&mut cm, self.xy, size.0 as f64, size.1 as f64);
            }
            return engine.score(frame, self.set, batch, &Model::new(self.models[0].metric, cm));
        }
        // whole-box descriptors as the fine stage scores them (normalised, ridge, means)
        let covs = self.batch_covs(engine, frame, batch)?;
        let mut raw = vec![0.0; batch.windows.len()];
        #[cfg(target_arch = "x86_64")]
        let avx2 = std::is_x86_feature_detected!("avx2");
        raw.par_chunks_mut(64).zip(batch.windows.par_chunks(64)).enumerate().for_each(|(c, (out, wins))| {
            PART_SCRATCH.with(|sc| {
                let sc = &mut *sc.borrow_mut();
                #[cfg(target_arch = "x86_64")]
                if avx2 {
                    // SAFETY: the CPU has AVX2 (checked above)
                    return unsafe { self.whole_distances_avx2(&covs, wins, c * 64, out, sc) };
                }
                self.whole_distances(&covs, wins, c * 64, out, sc)
            })
        });
        Ok(raw)
    }

    /// Scores windows with the part models; returns them in input order.
    fn score_parts(
        &self,
        engine: &mut dyn CovEngine,
        frame: &Frame,
        wins: &[IRect],
        region: IRect,
        prior: &Prior,
    ) -> Result<Vec<Scored>> {
        let covs = std::sync::Arc::new(self.part_covs(engine, frame, wins, Some(region))?);
        let split = engine.split_windows() && crate::duo::prefer();
        let np = self.np;
        #[cfg(target_arch = "x86_64")]
        let avx2 = std::is_x86_feature_detected!("avx2");
        let score = |i: usize| {
            PART_SCRATCH.with(|sc| {
                let sc = &mut *sc.borrow_mut();
                #[cfg(target_arch = "x86_64")]
                if avx2 {
                    // SAFETY: the CPU has AVX2 (checked above)
                    return unsafe { self.window_distance_avx2(&covs, &wins[i], i, sc) };
                }
                self.window_distance(&covs, &wins[i], i, sc)
            })
        };
        let dists: Vec<f64> = if split {
            let mut d = vec![0.0; wins.len()];
            crate::duo::fill(&mut d, score);
            d
        } else {
            (0..wins.len()).into_par_iter().map(score).collect()
        };
        Ok(wins
            .iter()
            .zip(dists)
            .enumerate()
            .map(|(i, (w, dist))| Scored {
                win: *w,
                dist,
                cost: dist * prior.factor(w),
                src: covs.clone(),
                first: i * np,
            })
            .collect())
    }

    /// The normalised part covariances of a scored window (as they were scored).
    fn part_covariances(&self, s: &Scored) -> Vec<SymMat> {
        part_rects(&s.win, self.use_parts, self.grid)
            .iter()
            .enumerate()
            .map(|(k, pr)| self.descriptor(&s.src, s.first + k, pr, k))
            .collect()
    }

    fn best(scored: Vec<Scored>) -> Option<Scored> {
        let mut best: Option<Scored> = None;
        for s in scored {
            if s.cost.is_nan() {
                continue;
            }
            if best.as_ref().is_none_or(|b| s.cost < b.cost) {
                best = Some(s);
            }
        }
        best
    }

    pub(crate) fn step(
        &mut self,
        cfg: &TrackerConfig,
        conf: &mut Confidence,
        engine: &mut dyn CovEngine,
        full: &Frame,
    ) -> Result<ImprovedStep> {
        // all of this frame's engine calls see the same frame (and mostly one region)
        engine.same_frame(true);
        let r = self.step_frame(cfg, conf, engine, full);
        engine.same_frame(false);
        r
    }

    /// One frame, phase by phase (see the module header of [`super`]): prediction and
    /// search plan, the prior's maps, the coarse grid, the fine windows and the local
    /// descent, the scales, then the assessment, the new size and motion, and the model
    /// update; the box is returned in full-frame coordinates.
    fn step_frame(
        &mut self,
        cfg: &TrackerConfig,
        conf: &mut Confidence,
        engine: &mut dyn CovEngine,
        full: &Frame,
    ) -> Result<ImprovedStep> {
        let ic = &cfg.improved;
        // the working frame's bounds (the frame area-resampled down, or enlarged)
        let bounds = work_bounds(full, self.k);
        // fine step in working pixels (a downscaled frame is searched at 1 px)
        let fs = ((cfg.step.max(1) as f64 / self.k).round() as i32).max(1);
        let lost = conf.lost_frames;
        // 1. prediction and search region
        let pred = self.predict(lost, &bounds);
        let mut search = self.search_plan(cfg, lost, pred, bounds, fs);
        // the working frame: an enlarged one only over the search region (and the local
        // descent's reach), the search moved into its coordinates
        let (held, origin) = if self.k < 1.0 {
            let reg = search.batch.region;
            let m = REFINE_MOVES as i32 + 1;
            let crop = IRect::new(reg.x - m, reg.y - m, reg.w + 2 * m, reg.h + 2 * m).intersect(&bounds);
            search.localise(&crop);
            (Some(std::sync::Arc::new(enlarge_region(full, self.k, &crop))), (crop.x, crop.y))
        } else if self.k > 1.0 {
            // a downscaled one over the search region and all this frame reads of it (the
            // descent's reach, the 3 x 3 derivatives' border, the colour model's ring of
            // half a box around the winner), so the same pixels as the whole working frame
            let reg = search.batch.region;
            let mx = REFINE_MOVES as i32 + 3 + search.ww / 2 + 1;
            let my = REFINE_MOVES as i32 + 3 + search.wh / 2 + 1;
            let crop = IRect::new(reg.x - mx, reg.y - my, reg.w + 2 * mx, reg.h + 2 * my).intersect(&bounds);
            match engine.downscaled_region(full, self.k, &crop) {
                Some(f) => {
                    search.localise(&crop);
                    (Some(f), (crop.x, crop.y))
                }
                None => (Some(engine.downscaled(full, self.k)), (0, 0)),
            }
        } else {
            (None, (0, 0))
        };
        let frame: &Frame = held.as_deref().unwrap_or(full);
        let pred = (pred.0 - origin.0 as f64, pred.1 - origin.1 as f64);
        let prior = self.prior(ic, engine, frame, pred, &search.batch.region);
        // 2. coarse grid, whole-box model at this window size
        let tops = self.coarse_search(ic, conf, engine, frame, &search, &prior)?;
        // 3a. fine positions around the coarse maxima, with parts, then the local descent;
        // every window from here on is scored over the fine region's tensors
        let (fine, fine_region) = search.fine_windows(&tops);
        let mut score = |wins: &[IRect]| self.score_parts(engine, frame, wins, fine_region, &prior);
        let best1 =
            Self::best(score(&fine)?).ok_or_else(|| Error::Tracking("no fine window could be scored".into()))?;
        let (best1, n_near) = self.descend(&search, &fine, best1, &mut score)?;
        // 3b. scales at the best position
        let (best, best_scale, n_scaled) = self.scale_search(ic, &search, best1, &mut score)?;
        let candidates = search.batch.windows.len() + fine.len() + n_near + n_scaled;
        // 4. confidence, state, model update
        let grey_map = prior.grey;
        let a = conf.assess(best.dist);
        let win = best.win;
        self.follow(ic, &a, &IRect::new(win.x + origin.0, win.y + origin.1, win.w, win.h), best_scale, &bounds);
        let updated = self.update_models(cfg, &a, &best, frame, grey_map.as_ref());
        // the box in full-frame coordinates (the centre is now the winner's)
        let kf = self.k;
        let (w, h) = (self.size.0 * kf, self.size.1 * kf);
        let c = (self.centre.0 * kf, self.centre.1 * kf);
        self.bbox = BBox::new(c.0 - w / 2.0 + 1.0, c.1 - h / 2.0 + 1.0, w, h);
        Ok(ImprovedStep { bbox: self.bbox, distance: best.dist, candidates, assessment: a, model_updated: updated })
    }

    /// The predicted centre (smoothed constant velocity; while lost, the last accepted
    /// centre), inside the frame.
    fn predict(&self, lost: usize, bounds: &IRect) -> (f64, f64) {
        let pred = if lost > 0 {
            self.anchor_centre
        } else {
            (self.centre.0 + self.velocity.0, self.centre.1 + self.velocity.1)
        };
        (pred.0.clamp(0.0, bounds.w as f64), pred.1.clamp(0.0, bounds.h as f64))
    }

    /// The search region around `pred` (`search_factor` x `search_scale` x the box,
    /// grown while lost), the coarse grid over it (its step grown until there are at
    /// most `max_coarse` windows) and the region all of this frame's windows lie in.
    fn search_plan(&self, cfg: &TrackerConfig, lost: usize, pred: (f64, f64), bounds: IRect, fs: i32) -> Search {
        let ic = &cfg.improved;
        let base = cfg.search_factor * ic.search_scale;
        let factor = if lost > 0 {
            (base * ic.search_grow.powi(lost.min(64) as i32)).min(ic.max_search_factor.max(base))
        } else {
            base
        };
        let ww = (self.size.0.round() as i32).clamp(2, bounds.w);
        let wh = (self.size.1.round() as i32).clamp(2, bounds.h);
        let sw = (self.size.0 * factor).round().max(ww as f64);
        let sh = (self.size.1 * factor).round().max(wh as f64);
        let mut region =
            IRect::new((pred.0 - sw / 2.0).round() as i32, (pred.1 - sh / 2.0).round() as i32, sw as i32, sh as i32)
                .intersect(&bounds);
        if region.w < ww {
            region.x = (pred.0.round() as i32 - ww / 2).clamp(0, bounds.w - ww);
            region.w = ww;
        }
        if region.h < wh {
            region.y = (pred.1.round() as i32 - wh / 2).clamp(0, bounds.h - wh);
            region.h = wh;
        }
        let mut sx = ((ww as f64 * ic.coarse_frac).round() as i32).max(fs);
        let mut sy = ((wh as f64 * ic.coarse_frac).round() as i32).max(fs);
        loop {
            let n = (((region.w - ww) / sx + 1) * ((region.h - wh) / sy + 1)) as usize;
            if n <= ic.max_coarse.max(1) {
                break;
            }
            let k = (n as f64 / ic.max_coarse.max(1) as f64).sqrt();
            sx = ((sx as f64 * k).ceil() as i32).max(sx + 1);
            sy = ((sy as f64 * k).ceil() as i32).max(sy + 1);
        }
        let coarse = grid(&region, ww, wh, sx, sy);
        // the region all of this frame's windows lie in: fine positions reach half a
        // coarse step beyond the coarse grid, scales half their growth beyond that
        let smax = ic.scale_ratio.powf((ic.scale_steps.max(1) / 2) as f64 + 0.5);
        // how far the largest scale's window reaches past the current one, per side
        let gx = ((self.size.0 * smax - ww as f64) / 2.0).ceil().max(0.0) as i32;
        let gy = ((self.size.1 * smax - wh as f64) / 2.0).ceil().max(0.0) as i32;
        let mx = (sx + 1) / 2 + gx + 1;
        let my = (sy + 1) / 2 + gy + 1;
        let region = IRect::new(region.x - mx, region.y - my, region.w + 2 * mx, region.h + 2 * my).intersect(&bounds);
        Search { bounds, fs, ww, wh, sx, sy, gx, gy, batch: WindowBatch { region, windows: coarse, sub: self.set } }
    }

    /// The frame's [`Prior`] around `pred`, its colour and grey maps over `region`.
    fn prior(
        &self,
        ic: &ImprovedConfig,
        engine: &mut dyn CovEngine,
        frame: &Frame,
        pred: (f64, f64),
        region: &IRect,
    ) -> Prior<'_> {
        let colour = self.colour.as_ref().map(|cm| cm.likelihood_integral(frame, region));
        let grey = self.template.as_ref().map(|_| engine.grey_map(frame, region));
        Prior {
            pred,
            motion_weight: ic.motion_weight,
            size: (self.size.0.max(1.0), self.size.1.max(1.0)),
            colour,
            colour_weight: ic.colour_weight,
            template: self.template.as_ref(),
            grey,
            template_weight: ic.template_weight,
        }
    }

    /// The coarse stage: the grid's distances to the whole-box model (their median
    /// floors the confidence reference), times the prior; returns the `top_k` best
    /// windows, each at least a coarse step from the ones before.
    fn coarse_search(
        &self,
        ic: &ImprovedConfig,
        conf: &mut Confidence,
        engine: &mut dyn CovEngine,
        frame: &Frame,
        search: &Search,
        prior: &Prior,
    ) -> Result<Vec<IRect>> {
        let (batch, sx, sy) = (&search.batch, search.sx, search.sy);
        let raw = self.coarse_distances(engine, frame, batch, (search.ww, search.wh))?;
        // reference floor: 2% of the median coarse distance (background vs model)
        let finite: Vec<f64> = raw.iter().copied().filter(|d| d.is_finite()).collect();
        if !finite.is_empty() {
            conf.set_floor(REF_FLOOR_FRAC * median(&finite));
        }
        let ds: Vec<f64> = raw.iter().zip(&batch.windows).map(|(d, w)| d * prior.factor(w)).collect();
        let mut order: Vec<usize> = (0..ds.len()).filter(|&i| !ds[i].is_nan()).collect();
        order.sort_by(|&a, &b| ds[a].total_cmp(&ds[b]).then(a.cmp(&b)));
        let mut tops: Vec<IRect> = Vec::new();
        for &i in &order {
            let w = batch.windows[i];
            if tops.iter().all(|t| (t.x - w.x).abs() > sx || (t.y - w.y).abs() > sy) {
                tops.push(w);
                if tops.len() >= ic.top_k.max(1) {
                    break;
                }
            }
        }
        if tops.is_empty() {
            return Err(Error::Tracking("no candidate window could be scored".into()));
        }
        Ok(tops)
    }

    /// Local descent at 1 px from the best fine window `best1` (the cells' descriptors
    /// change quickly with position, and a fine step above 1 px can straddle the
    /// minimum): the 8 neighbours not yet scored, moving while one is better,
    /// `REFINE_MOVES` moves at most. Returns the best and the windows scored.
    fn descend(
        &self,
        search: &Search,
        fine: &[IRect],
        mut best1: Scored,
        score: &mut dyn FnMut(&[IRect]) -> Result<Vec<Scored>>,
    ) -> Result<(Scored, usize)> {
        let (bounds, ww, wh) = (&search.bounds, search.ww, search.wh);
        let mut candidates = 0;
        let mut seen: Vec<(i32, i32)> = fine.iter().map(|r| (r.x, r.y)).collect();
        for _ in 0..REFINE_MOVES {
            let b = best1.win;
            let mut near = Vec::new();
            for (i, j) in [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)] {
                let (x, y) = ((b.x + i).clamp(0, bounds.w - ww), (b.y + j).clamp(0, bounds.h - wh));
                if !seen.contains(&(x, y)) {
                    seen.push((x, y));
                    near.push(IRect::new(x, y, ww, wh));
                }
            }
            if near.is_empty() {
                break;
            }
            candidates += near.len();
            match Self::best(score(&near)?) {
                Some(n) if n.cost < best1.cost => best1 = n,
                _ => break,
            }
        }
        Ok((best1, candidates))
    }

    /// Scales at the best position: `scale_steps` sizes around the current one (ratio
    /// `scale_ratio`); a change of size has to earn its place (`scale_penalty`, and
    /// `grow_penalty` more for a larger one). Returns the winner, its size
    /// factor (one for both sides: the aspect ratio is kept) and the windows scored.
    fn scale_search(
        &self,
        ic: &ImprovedConfig,
        search: &Search,
        best1: Scored,
        score: &mut dyn FnMut(&[IRect]) -> Result<Vec<Scored>>,
    ) -> Result<(Scored, f64, usize)> {
        let (bounds, ww, wh) = (&search.bounds, search.ww, search.wh);
        let c1 = rect_centre(&best1.win);
        let m = (ic.scale_steps.max(1) as i32 - 1) / 2;
        // size factors other than 1
        let mut sizes: Vec<f64> = Vec::new();
        for k in 0..ic.scale_steps.max(1) as i32 {
            if k == m && ic.scale_steps % 2 == 1 {
                continue; // scale 1 is best1 itself
            }
            let s = ic.scale_ratio.powf((k - m) as f64 - if ic.scale_steps.is_multiple_of(2) { 0.5 } else { 0.0 });
            sizes.push(s);
        }
        let mut scaled: Vec<(f64, IRect)> = Vec::new();
        for s in sizes {
            let w = (self.size.0 * s).max(self.min_size.0).round() as i32;
            let h = (self.size.1 * s).max(self.min_size.1).round() as i32;
            let r = window_at(bounds, c1, w, h);
            if (r.w, r.h) != (ww, wh)
                && (!self.use_parts || parts_fit(r.w, r.h, self.d, self.grid))
                && min_window_ok(r.w, r.h, self.d)
            {
                scaled.push((s, r));
            }
        }
        let mut best = best1;
        let mut best_scale = 1.0;
        let mut candidates = 0;
        if !scaled.is_empty() {
            let size_cost = |s: f64| {
                1.0 + if s > 1.0 {
                    ic.scale_penalty + ic.grow_penalty
                } else if s < 1.0 {
                    ic.scale_penalty
                } else {
                    0.0
                }
            };
            let mut best_cost = best.cost;
            let wins: Vec<IRect> = scaled.iter().map(|s| s.1).collect();
            candidates += wins.len();
            for (sc, &(s, _)) in score(&wins)?.into_iter().zip(&scaled) {
                let c = sc.cost * size_cost(s);
                if c < best_cost {
                    best_cost = c;
                    best = sc;
                    best_scale = s;
                }
            }
        }
        Ok((best, best_scale, candidates))
    }

    /// Size, centre and motion after the frame's assessment `a`: the size follows the
    /// winning scale (rate `scale_lr`) unless lost; the velocity is smoothed
    /// (`velocity_gain`) on accepted frames, halved on others and dropped while lost.
    fn follow(&mut self, ic: &ImprovedConfig, a: &Assessment, win: &IRect, best_scale: f64, bounds: &IRect) {
        let new_centre = rect_centre(win);
        let old = self.centre;
        if a.state != TrackState::Lost {
            let s = best_scale.powf(ic.scale_lr);
            self.size = (
                (self.size.0 * s).clamp(self.min_size.0, bounds.w as f64),
                (self.size.1 * s).clamp(self.min_size.1, bounds.h as f64),
            );
        }
        self.centre = new_centre;
        if a.accept {
            let g = ic.velocity_gain;
            self.velocity = (
                g * (new_centre.0 - old.0) + (1.0 - g) * self.velocity.0,
                g * (new_centre.1 - old.1) + (1.0 - g) * self.velocity.1,
            );
            self.anchor_centre = new_centre;
        } else if a.state == TrackState::Lost {
            self.velocity = (0.0, 0.0);
        } else {
            self.velocity = (0.5 * self.velocity.0, 0.5 * self.velocity.1);
        }
    }

    /// Model update on an accepted frame: each part model becomes the weighted
    /// log-Euclidean mean of the first frame's descriptor (`anchor_weight`) and the last
    /// `model_window` accepted ones; the colour histograms and the template follow the
    /// winner (the template's cells read from the frame's grey map where it covers the
    /// box). Returns whether the part models were updated.
    fn update_models(
        &mut self,
        cfg: &TrackerConfig,
        a: &Assessment,
        best: &Scored,
        frame: &Frame,
        grey_map: Option<&GreyMap>,
    ) -> bool {
        let ic = &cfg.improved;
        let mut updated = false;
        if a.accept && ic.model_window > 0 {
            // descriptors in the model's coordinates: normalised by their window size
            self.recent.push_back(self.part_covariances(best).iter().map(spd_log).collect());
            while self.recent.len() > ic.model_window {
                self.recent.pop_front();
            }
            let n = self.recent.len() as f64;
            let mut w = vec![ic.anchor_weight];
            w.extend(std::iter::repeat_n((1.0 - ic.anchor_weight) / n, self.recent.len()));
            for k in 0..self.models.len() {
                let mut logs: Vec<&DMatrix<f64>> = vec![&self.anchor_logs[k]];
                logs.extend(self.recent.iter().map(|r| &r[k]));
                if let Some(mean) = log_euclidean_mean_of_logs(&logs, &w) {
                    self.models[k] = Model::new(cfg.metric, mean);
                }
            }
            updated = true;
        }
        if a.accept {
            if let Some(cm) = self.colour.as_mut() {
                cm.update(frame, &best.win, ic.colour_lr);
            }
            if let Some(t) = self.template.as_mut() {
                t.update_from(grey_map, frame, &best.win, ic.template_lr);
            }
        }
        updated
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packed_descriptor_is_the_gaussian_embedding() {
        // the scoring loop's packed descriptor == SymMat::gaussian_embedding of the
        // normalised covariance with the mean offset; X, Y get no mean
        let set = FeatureSet::parse("R,X,Y,Ix").unwrap();
        let mut frame_rgb = Vec::new();
        for i in 0..40 * 30 {
            frame_rgb.extend([(i * 7 % 251) as u8, (i * 13 % 241) as u8, (i * 3 % 239) as u8]);
        }
        let frame = Frame::new(40, 30, frame_rgb);
        let mut eng = crate::engine::CpuEngine::new();
        let r = IRect::new(5, 4, 24, 18);
        for (beta, nxy, ridge) in [(0.0, false, 0.0), (1.0, false, 0.01), (0.5, true, 0.1)] {
            let mut cfg = TrackerConfig { features: set, ..Default::default() };
            cfg.improved.mean_weight = beta;
            cfg.improved.ridge = ridge;
            cfg.improved.normalise_xy = nxy;
            let st = ImprovedState::new(&cfg, &mut eng, &frame, BBox::from_irect(&r)).unwrap();
            assert_eq!(st.k, 1.0);
            let w = IRect::new(8, 6, 24, 18);
            let covs = st.part_covs(&mut eng, &frame, &[w], None).unwrap();
            let parts = part_rects(&w, st.use_parts, st.grid);
            assert_eq!(covs.len(), parts.len());
            for (k, pr) in parts.iter().enumerate() {
                let got = st.descriptor(&covs, k, pr, k);
                let mut c = covs.get(k);
                if nxy {
                    scale_xy(&mut c, xy_indices(set), 1.0 / pr.w as f64, 1.0 / pr.h as f64);
                }
                for a in 0..4 {
                    c.set(a, a, c.get(a, a) * (1.0 + cfg.improved.ridge));
                }
                let want = if beta == 0.0 {
                    c
                } else {
                    let m = covs.mean(k);
                    let delta: Vec<f64> =
                        (0..4).map(|i| if i == 1 || i == 2 { 0.0 } else { beta * (m[i] - st.mu0[k][i]) }).collect();
                    assert!(delta[0] != 0.0);
                    c.gaussian_embedding(&delta)
                };
                assert_eq!(got.d, if beta == 0.0 { 4 } else { 5 });
                assert!(got.rel_frobenius(&want) < 1e-14, "beta {beta} part {k}");
                // the model of a part scores the first frame's own part at zero
                let c0 = st.part_covs(&mut eng, &frame, &[r], None).unwrap();
                assert!(
                    st.part_distance(&c0, k, &part_rects(&r, st.use_parts, st.grid)[k], k, &mut [0.0; PACKED_MAX])
                        < 1e-9
                );
            }
        }
    }

    #[test]
    fn coarse_grid_scores_the_fine_stage_descriptor() {
        // the coarse grid's distances (fused or not) are those of the whole-box
        // descriptor the fine stage builds (X, Y normalised, ridge, means), for every
        // combination of means and ridge
        let set = FeatureSet::parse("R,X,Y,Ix").unwrap();
        let rgb: Vec<u8> =
            (0..48 * 36).flat_map(|i| [(i * 7 % 251) as u8, (i * 13 % 241) as u8, (i * 3 % 239) as u8]).collect();
        let frame = Frame::new(48, 36, rgb);
        let mut eng = crate::engine::CpuEngine::new();
        let r = IRect::new(6, 5, 20, 16);
        let wins: Vec<IRect> = (0..9).map(|k| IRect::new(4 + 3 * (k % 3), 3 + 4 * (k / 3), 20, 16)).collect();
        let region = IRect::new(0, 0, 48, 36);
        for (beta, ridge) in [(0.0, 0.0), (0.0, 0.05), (1.0, 0.0), (1.0, 0.05)] {
            let mut cfg = TrackerConfig { features: set, ..Default::default() };
            cfg.improved.mean_weight = beta;
            cfg.improved.ridge = ridge;
            let st = ImprovedState::new(&cfg, &mut eng, &frame, BBox::from_irect(&r)).unwrap();
            let batch = WindowBatch { region, windows: wins.clone(), sub: set };
            let got = st.coarse_distances(&mut eng, &frame, &batch, (20, 16)).unwrap();
            let covs = st.batch_covs(&mut eng, &frame, &batch).unwrap();
            for (i, w) in wins.iter().enumerate() {
                let want = st.part_distance(&covs, i, w, 0, &mut [0.0; PACKED_MAX]);
                assert!(want > 1e-6, "window {w:?}: {want}");
                assert!(
                    (got[i] - want).abs() <= 1e-9 * want,
                    "mean_weight {beta}, ridge {ridge}, window {w:?}: coarse {} vs {want}",
                    got[i]
                );
            }
        }
    }
}
