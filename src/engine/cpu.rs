//! The f64 CPU reference engine ([`CpuEngine`], rayon over windows) and the pieces every
//! CPU engine shares so their results are bit-identical: the row-band split of a
//! frame's windows ([`bands`]), the one banded scoring function ([`score_banded`]), the
//! per-window loops ([`batch_moments`], [`score_windows`]) and the lattice test
//! ([`lattice_of`]).

use super::{CovEngine, PackedCovs, WindowBatch};
use crate::covariance::Scratch;
use crate::distance::Model;
use crate::error::Result;
use crate::features::{compute_features_from, compute_features_with, FeatureSet, FeatureStack};
use crate::geometry::IRect;
use crate::image::Frame;
use crate::integral::{IntegralTensor, SplitTensor, SubIndex};
use rayon::prelude::*;

/// The f64 CPU reference backend.
#[derive(Default)]
pub struct CpuEngine {
    stack: FeatureStack,
    integral: IntegralTensor,
    /// features and integral tensors of the second row band (see [`bands`])
    band2: (FeatureStack, IntegralTensor),
    /// the first thread's copy of the second band's rows its windows reach
    band3: (FeatureStack, IntegralTensor),
    /// inside a [`CovEngine::same_frame`] run
    keep: bool,
    /// region and set `integral` holds for the current same-frame run
    built: Option<(IRect, FeatureSet)>,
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
        if self.built != Some((region, set)) {
            compute_features_with(frame, region, region.y, set, &mut self.stack, !self.single_thread);
            self.integral.rebuild_with(&self.stack, !self.single_thread);
            self.built = self.keep.then_some((region, set));
        }
        &self.integral
    }

    pub fn integral(&self) -> &IntegralTensor {
        &self.integral
    }
}

const PAR_MIN: usize = 64;

/// Distance work (windows x d^2) from which a frame is scored in two row bands
/// ([`bands`]); a fixed constant, since the bands decide the rounding of the sums.
pub const BAND_WORK: usize = 2_000;
/// Distance work of one band from which its windows go to rayon, where rayon has more
/// than two threads (large frames on large machines).
const RAYON_WORK: usize = 400_000;

/// The two row bands a frame's windows are scored in, when its work reaches
/// [`BAND_WORK`]: windows whose top row is above the median top row `m` go to the
/// first, the rest to the second. The region is cut at row `m`: the first band's
/// region is the rows above it, the second's the rows from it down to the lowest
/// window bottom. Each band gets its own feature images and integral tensors, so two
/// threads can each build their own (sharing one tensor made every rebuild wait for the
/// other core's cached copies to be invalidated: slower than one thread); a first-band
/// window reaching below the cut adds the sums of its two parts ([`SplitTensor`]).
/// Single-threaded, no row is summed twice; with two threads the first also builds the
/// second band's rows its windows reach (the same values). The split depends only on the windows, never on the
/// threads, so every engine that follows it (this one, single-threaded or not, and the
/// optimiser's shared engine) gets the same bits.
pub fn bands(batch: &WindowBatch) -> Option<[(IRect, Vec<usize>); 2]> {
    let n = batch.windows.len();
    let d = batch.sub.len();
    if n < 2 || n * d * d < BAND_WORK {
        return None;
    }
    let r = batch.region;
    // the median top row (counting sort over the region's rows)
    let mut count = vec![0u32; r.h.max(1) as usize];
    for w in &batch.windows {
        count[(w.y - r.y).clamp(0, r.h - 1) as usize] += 1;
    }
    let (mut seen, mut m) = (0usize, r.y);
    for (row, c) in count.iter().enumerate() {
        seen += *c as usize;
        if seen > n / 2 {
            m = r.y + row as i32;
            break;
        }
    }
    if batch.windows.iter().all(|w| w.y >= m) {
        return None;
    }
    let (mut a, mut b) = (Vec::with_capacity(n / 2 + 1), Vec::with_capacity(n / 2 + 1));
    let mut bottom = m + 1;
    for (i, w) in batch.windows.iter().enumerate() {
        if w.y < m {
            a.push(i);
        } else {
            b.push(i);
        }
        bottom = bottom.max(w.y + w.h);
    }
    Some([(IRect::new(r.x, r.y, r.w, m - r.y), a), (IRect::new(r.x, m, r.w, bottom - m), b)])
}

/// Covariances and means of every window of `b` from `it` (built over `b.region` for
/// `set`); rayon over windows when `par`. The one per-window loop of every CPU engine's
/// `covariances`.
pub fn batch_moments(it: &IntegralTensor, set: FeatureSet, b: &WindowBatch, par: bool) -> PackedCovs {
    let si = SubIndex::new(b.sub, set);
    let d = si.d;
    let t = d * (d + 1) / 2;
    let sub = (b.sub != set || si.n.is_some()).then_some(&si);
    if !par {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above)
            return unsafe { crate::dispatch_d!(d, moments_appended_avx2(it, sub, b)) };
        }
        return crate::dispatch_d!(d, moments_appended(it, sub, b));
    }
    let mut data = vec![0.0; b.windows.len() * t];
    let mut means = vec![0.0; b.windows.len() * d];
    let work = |((chunk, mean), w): ((&mut [f64], &mut [f64]), &IRect)| {
        it.window_moments(&w.relative_to(&b.region), sub, chunk, Some(mean));
    };
    if par && crate::duo::prefer() {
        // two halves, the second on the duo helper (see `duo::fill`)
        let h = b.windows.len() / 2;
        let ((da, db), (ma, mb)) = (data.split_at_mut(h * t), means.split_at_mut(h * d));
        let (wa, wb) = b.windows.split_at(h);
        crate::duo::join(
            || da.chunks_mut(t).zip(ma.chunks_mut(d)).zip(wa).for_each(work),
            || db.chunks_mut(t).zip(mb.chunks_mut(d)).zip(wb).for_each(work),
        );
    } else {
        data.par_chunks_mut(t).zip(means.par_chunks_mut(d)).zip(b.windows.par_iter()).for_each(work);
    }
    PackedCovs { d, data, means }
}

/// [`batch_moments`] on one thread for `D` features: window by window into scratch,
/// appended (no zero-fill of the outputs first); the copies' sizes are known at compile
/// time, so they are moves in line, not a `memcpy` call per window.
#[inline(always)]
fn moments_appended<const D: usize>(it: &IntegralTensor, sub: Option<&SubIndex>, b: &WindowBatch) -> PackedCovs {
    const M: usize = crate::features::MAX_FEATURES;
    let t = D * (D + 1) / 2;
    let (mut data, mut means) = (Vec::with_capacity(b.windows.len() * t), Vec::with_capacity(b.windows.len() * D));
    let (mut c, mut m) = ([0.0; M * (M + 1) / 2], [0.0; D]);
    for w in &b.windows {
        it.window_moments(&w.relative_to(&b.region), sub, &mut c[..t], Some(&mut m));
        data.extend_from_slice(&c[..t]);
        means.extend_from_slice(&m);
    }
    PackedCovs { d: D, data, means }
}

/// [`moments_appended`] compiled for AVX2 (the same values; wider moves in line).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn moments_appended_avx2<const D: usize>(
    it: &IntegralTensor,
    sub: Option<&SubIndex>,
    b: &WindowBatch,
) -> PackedCovs {
    moments_appended::<D>(it, sub, b)
}

thread_local! {
    /// Per-thread scratch of the distance hot path (allocated once per thread).
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

/// Where a batch's window sums come from: one region's integral tensors, or the two
/// bands of [`bands`].
#[derive(Clone, Copy)]
pub enum Sums<'a> {
    One(&'a IntegralTensor),
    Split(SplitTensor<'a>),
}

/// Distances of the windows `idx` of `windows` (all of them when `None`; frame
/// coordinates inside the region of `src`) to `model`, written to `out` in order;
/// rayon over chunks when `par`. The one per-window loop of every CPU engine (so their
/// distances are bit-identical).
pub fn score_windows(
    src: Sums,
    windows: &[IRect],
    idx: Option<&[usize]>,
    si: Option<&SubIndex>,
    model: &Model,
    out: &mut [f64],
    par: bool,
) {
    let work = |(k0, ds): (usize, &mut [f64])| {
        SCRATCH.with(|sc| {
            let sc = &mut *sc.borrow_mut();
            let window = |k: usize| match idx {
                Some(ix) => &windows[ix[k0 + k]],
                None => &windows[k0 + k],
            };
            let sums = |w: &IRect, out: &mut [f64]| match src {
                Sums::One(it) => it.window_sums(&w.relative_to(&it.region), si, out),
                Sums::Split(st) => st.window_sums(w, si, out),
            };
            // a window's n: its area, or (depth descriptors) its count of valid pixels,
            // the sums of a window with too few cleared (`integral::guard_count`)
            let valid = si.is_some_and(|si| si.n.is_some());
            let count = |w: &IRect, sums: &mut [f64]| {
                if !valid {
                    return w.area() as f64;
                }
                let n = match src {
                    Sums::One(it) => it.window_count(&w.relative_to(&it.region), si),
                    Sums::Split(st) => st.window_count(w, si),
                };
                crate::integral::guard_count(n, sums)
            };
            // two windows at a time (their factorisations interleave; same values)
            let n = ds.len();
            let mut pairs = ds.chunks_exact_mut(2);
            for (c, pair) in pairs.by_ref().enumerate() {
                let (a, b) = (window(2 * c), window(2 * c + 1));
                sums(a, &mut sc.sums);
                sums(b, &mut sc.sums2);
                let na = count(a, &mut sc.sums);
                let nb = count(b, &mut sc.sums2);
                let v = model.distance_from_sums2([na, nb], sc);
                pair.copy_from_slice(&v);
            }
            if let [last] = pairs.into_remainder() {
                let w = window(n - 1);
                sums(w, &mut sc.sums);
                let n = count(w, &mut sc.sums);
                *last = model.distance_from_sums(n, sc);
            }
        })
    };
    if par {
        // a few large chunks per thread: enough for balance, little scheduling
        let chunk = out.len().div_ceil(4 * rayon::current_num_threads()).max(16);
        out.par_chunks_mut(chunk).enumerate().for_each(|(c, ds)| work((c * chunk, ds)));
    } else {
        work((0, out));
    }
}

/// How an engine builds the integral tensors of one [`score_banded`] call (over the
/// whole region, or the two bands of [`bands`]) and where it runs each band's scoring.
pub trait BandTensors {
    /// The tensors of `set` over `region` (Y counted from its top row).
    fn whole(&mut self, region: IRect) -> &IntegralTensor;
    /// Builds the two bands' tensors (`top` over the first band's rows, `bottom` over
    /// the second's, Y counted from the top band's first row in both) and calls `a` with
    /// the first band's split sums and `b` with the second band's tensor. `reach` is the
    /// lowest bottom row of a first-band window (an engine whose first thread builds its
    /// own copy of the second band's first rows builds those up to it).
    fn split(
        &mut self,
        top: IRect,
        bottom: IRect,
        reach: i32,
        a: &mut (dyn FnMut(SplitTensor) + Send),
        b: &mut (dyn FnMut(&IntegralTensor) + Send),
    );
}

/// Distances of every window of `batch` to `model`: in one region, or in the two row
/// bands of [`bands`] (the first band's windows from [`SplitTensor`] sums), with the
/// per-window loop of [`score_windows`] (rayon within a band where `par` says so for
/// its window count). The one banded scoring function of every CPU engine (the
/// reference engine and the population pass's), so their distances are bit-identical;
/// the engines differ only in how they build the tensors ([`BandTensors`]).
pub fn score_banded(
    src: &mut dyn BandTensors,
    set: FeatureSet,
    batch: &WindowBatch,
    model: &Model,
    par: &dyn Fn(usize) -> bool,
) -> Vec<f64> {
    let si = (batch.sub != set || set.has_depth()).then(|| SubIndex::new(batch.sub, set));
    let si = si.as_ref();
    let Some([(ra, ia), (rb, ib)]) = bands(batch) else {
        let par = par(batch.windows.len());
        let it = src.whole(batch.region);
        let mut out = vec![0.0; batch.windows.len()];
        score_windows(Sums::One(it), &batch.windows, None, si, model, &mut out, par);
        return out;
    };
    let (pa, pb) = (par(ia.len()), par(ib.len()));
    let (mut oa, mut ob) = (vec![0.0; ia.len()], vec![0.0; ib.len()]);
    let reach = ia.iter().map(|&i| batch.windows[i].y + batch.windows[i].h).max().unwrap_or(rb.y);
    let windows = &batch.windows;
    src.split(
        ra,
        rb,
        reach,
        &mut |st| score_windows(Sums::Split(st), windows, Some(&ia), si, model, &mut oa, pa),
        &mut |it| score_windows(Sums::One(it), windows, Some(&ib), si, model, &mut ob, pb),
    );
    let mut out = vec![0.0; batch.windows.len()];
    for (i, v) in ia.iter().zip(oa).chain(ib.iter().zip(ob)) {
        out[*i] = v;
    }
    out
}

/// [`CpuEngine`]'s tensors for [`score_banded`].
struct CpuBands<'a> {
    eng: &'a mut CpuEngine,
    frame: &'a Frame,
    set: FeatureSet,
}

impl BandTensors for CpuBands<'_> {
    fn whole(&mut self, region: IRect) -> &IntegralTensor {
        self.eng.prepare(self.frame, region, self.set)
    }

    fn split(
        &mut self,
        ra: IRect,
        rb: IRect,
        reach: i32,
        a: &mut (dyn FnMut(SplitTensor) + Send),
        b: &mut (dyn FnMut(&IntegralTensor) + Send),
    ) {
        let (frame, set, eng) = (self.frame, self.set, &mut *self.eng);
        // the bands overwrite the region tensor
        eng.built = None;
        // Y counts from the region's top row in both bands
        let build = |st: &mut FeatureStack, it: &mut IntegralTensor, r: IRect| {
            compute_features_from(frame, r, ra.y, set, st);
            it.rebuild(st);
        };
        let (st2, it2) = &mut eng.band2;
        let (st1, it1) = (&mut eng.stack, &mut eng.integral);
        if eng.single_thread {
            // no row built twice: the first band's windows read the second's tensor
            build(st1, it1, ra);
            build(st2, it2, rb);
            a(SplitTensor { top: it1, bottom: it2 });
            b(it2);
        } else {
            // each thread builds and reads only its own tensors (reading the other
            // core's freshly written tensor, and having it invalidated again by the next
            // frame's rebuild, made two threads slower than one): the first thread
            // also builds the second band's rows its windows reach, which are the first
            // rows of the second band's tensor (same origin, same additions, same bits)
            let rc = IRect::new(rb.x, rb.y, rb.w, (reach - rb.y).clamp(1, rb.h));
            let (st3, it3) = &mut eng.band3;
            crate::duo::join(
                || {
                    build(st1, it1, ra);
                    build(st3, it3, rc);
                    a(SplitTensor { top: it1, bottom: it3 });
                },
                || {
                    build(st2, it2, rb);
                    b(it2);
                },
            );
        }
    }
}

/// The local corner columns and rows of `b`'s windows, when they are few enough for a
/// lattice build ([`IntegralTensor::rebuild_lattice`]) to pay: at most an eighth of the
/// region's corners (a coarse grid of windows). The lattice gives a full build's values
/// at its corners, so which build an engine picks never changes a result.
pub fn lattice_of(b: &WindowBatch) -> Option<(Vec<usize>, Vec<usize>)> {
    let r = b.region;
    let (w, h) = (r.w as usize, r.h as usize);
    if b.windows.len() < 2 || w * h == 0 {
        return None;
    }
    let (mut cols, mut rows) = (vec![false; w + 1], vec![false; h + 1]);
    for win in &b.windows {
        let l = win.relative_to(&r);
        if l.x < 0 || l.y < 0 || l.x + l.w > r.w || l.y + l.h > r.h {
            return None;
        }
        cols[l.x as usize] = true;
        cols[(l.x + l.w) as usize] = true;
        rows[l.y as usize] = true;
        rows[(l.y + l.h) as usize] = true;
    }
    let pick = |v: Vec<bool>| v.iter().enumerate().filter(|p| *p.1).map(|p| p.0).collect::<Vec<usize>>();
    let (cols, rows) = (pick(cols), pick(rows));
    (cols.len() * rows.len() * 8 <= (w + 1) * (h + 1)).then_some((cols, rows))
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
            match lattice_of(b) {
                Some((cols, rows)) if self.built != Some((b.region, set)) => {
                    compute_features_with(frame, b.region, b.region.y, set, &mut self.stack, !self.single_thread);
                    self.integral.rebuild_lattice_with(&self.stack, &cols, &rows, !self.single_thread);
                    self.built = None;
                }
                _ => {
                    self.prepare(frame, b.region, set);
                }
            }
            let par = !self.single_thread && b.windows.len() >= PAR_MIN;
            out.push(batch_moments(&self.integral, set, b, par));
        }
        Ok(out)
    }

    fn same_frame(&mut self, on: bool) {
        self.keep = on;
        self.built = None;
    }

    fn downscaled(&mut self, frame: &Frame, k: f64) -> std::sync::Arc<Frame> {
        std::sync::Arc::new(crate::image::resample_with(frame, k, !self.single_thread))
    }

    fn score(&mut self, frame: &Frame, set: FeatureSet, batch: &WindowBatch, model: &Model) -> Result<Vec<f64>> {
        let d = batch.sub.len();
        let single = self.single_thread;
        let par = |n: usize| !single && n * d * d >= RAYON_WORK && rayon::current_num_threads() > 2;
        Ok(score_banded(&mut CpuBands { eng: self, frame, set }, set, batch, model, &par))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::distance::Metric;
    use crate::engine::{CovEngine, WindowBatch};
    use crate::tracker::{candidate_windows, TrackerConfig};
    use rand::{Rng, SeedableRng};

    fn frame(w: u32, h: u32, seed: u64) -> Frame {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        // smooth-ish content plus noise, so windows differ
        let rgb = (0..w * h)
            .flat_map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let base = 100.0 + 60.0 * (x / 7.0).sin() * (y / 11.0).cos();
                [base, 255.0 - base, (x + y) % 256.0].map(|v| (v + rng.gen_range(-20.0..20.0)).clamp(0.0, 255.0) as u8)
            })
            .collect();
        Frame::new(w, h, rgb)
    }

    #[test]
    fn bands_partition_the_windows_and_cover_them() {
        let f = frame(160, 120, 1);
        let cfg = TrackerConfig::default();
        let (region, windows, _) = candidate_windows(&f.bounds(), (80.0, 60.0), (20.0, 40.0), &cfg, 11);
        let batch = WindowBatch { region, windows, sub: FeatureSet::all() };
        let [(ra, ia), (rb, ib)] = bands(&batch).expect("a frame this size is split");
        let mut seen = vec![0; batch.windows.len()];
        // the bands are the region's rows cut at one row: no row in both
        assert_eq!((ra.x, ra.w, rb.x, rb.w), (region.x, region.w, region.x, region.w));
        assert_eq!((ra.y, ra.y + ra.h), (region.y, rb.y));
        assert!(ra.h > 0 && rb.h > 0 && region.contains_rect(&rb));
        let both = ra.union(&rb);
        for (r, idx) in [(ra, &ia), (rb, &ib)] {
            for &i in idx.iter() {
                seen[i] += 1;
                let w = batch.windows[i];
                // a window starts in its band and lies in the two together
                assert!(w.y >= r.y && w.y < r.y + r.h, "window {i} does not start in its band");
                assert!(both.contains_rect(&w), "window {i} outside the bands");
            }
        }
        assert!(ia.iter().any(|&i| batch.windows[i].y + batch.windows[i].h > rb.y), "no window crosses the cut");
        assert!(seen.iter().all(|&c| c == 1));
        assert!(ia.len().abs_diff(ib.len()) <= batch.windows.len() / 4, "{} vs {}", ia.len(), ib.len());
        // tiny frames are not split
        let small =
            WindowBatch { region, windows: batch.windows[..3].to_vec(), sub: FeatureSet::parse("R,G,B").unwrap() };
        assert!(bands(&small).is_none());
    }

    #[test]
    fn banded_scores_match_one_region_and_do_not_depend_on_threads() {
        let f = frame(200, 150, 2);
        let cfg = TrackerConfig::default();
        for set in [FeatureSet::all(), FeatureSet::parse("R,G,B,X,Y").unwrap(), FeatureSet::parse("G,Iy,Dir").unwrap()]
        {
            let (region, windows, _) = candidate_windows(&f.bounds(), (90.0, 70.0), (24.0, 44.0), &cfg, set.len());
            let batch = WindowBatch { region, windows, sub: set };
            assert!(bands(&batch).is_some());
            let mut e = CpuEngine::new();
            let m = e
                .covariances(&f, set, &[WindowBatch { region, windows: vec![batch.windows[7]], sub: set }])
                .unwrap()[0]
                .get(0);
            let model = Model::new(Metric::Jbld, m);
            let banded = e.score(&f, set, &batch, &model).unwrap();
            let mut single = CpuEngine { single_thread: true, ..CpuEngine::new() };
            let alone = single.score(&f, set, &batch, &model).unwrap();
            assert_eq!(
                banded.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                alone.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                "{set}"
            );
            // the same distances (to rounding) from one integral over the whole region
            let it = e.prepare(&f, region, set).clone();
            let mut sc = Scratch::default();
            for (i, w) in batch.windows.iter().enumerate() {
                let d = model.distance_window(&it, &w.relative_to(&region), None, &mut sc);
                assert!((d - banded[i]).abs() <= 1e-9 * d.abs().max(1.0), "{set} window {i}: {d} vs {}", banded[i]);
            }
            // the model's own window (summed over the two bands: rounding only)
            assert!(banded[7].abs() <= 1e-12, "{}", banded[7]);
        }
    }
}
