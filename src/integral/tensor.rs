//! The integral tensor of one region: storage, builds (dispatching to the row sources and
//! build strategies of the sibling files), and window sums, moments and covariances read
//! from four corners. A region cut in two at a row ([`SplitTensor`]) reads as one.

use super::full::{build_fixed, build_fused, PAR_VALUES, SPLIT_VALUES};
use super::lattice::{build_lattice, build_lattice_one};
use super::rows::{Filled, Flat, PlaneRows, PlaneSource};
use super::split::build_fused_split;
use crate::covariance::packed_cov_from_sums;
use crate::covariance::SymMat;
use crate::features::{FeatureSet, FeatureStack, MAX_FEATURES, MIN_VALID};
use crate::geometry::IRect;

#[derive(Clone, Debug, Default)]
pub struct IntegralTensor {
    pub w: usize,
    pub h: usize,
    pub d: usize,
    pub stride: usize,
    pub set: FeatureSet,
    pub region: IRect,
    /// corner blocks, row-major; only the first `(w+1)(h+1)stride` values are this
    /// region's (the buffer is reused across regions and never shrinks)
    pub data: Vec<f64>,
    /// a lattice build ([`Self::rebuild_lattice`]): the slot of each local corner
    /// column and row (`u32::MAX`: not built); empty after a full build
    pub(super) cslot: Vec<u32>,
    pub(super) rslot: Vec<u32>,
    /// corner columns a lattice row holds
    pub(super) ncols: usize,
    /// the lattice build's running column sums
    pub(super) vacc: Vec<f64>,
    /// one row of features ([`Self::rebuild_rows`])
    pub(super) rowbuf: Vec<f64>,
}

/// Which entries of a (super-)descriptor's sums form a sub-descriptor's covariance:
/// precomputed offsets into a corner block for a principal sub-matrix.
#[derive(Clone, Debug)]
pub struct SubIndex {
    pub d: usize,
    /// offsets of the `d` first-order sums
    pub p: Vec<usize>,
    /// offsets of the `d(d+1)/2` second-order sums, upper triangle row by row
    pub q: Vec<usize>,
    /// where the sums hold the validity channel ([`crate::features::Feature::Valid`]:
    /// a descriptor with depth features), the offset of its first-order sum, the
    /// window's count of valid pixels, which is then its `n`
    pub n: Option<usize>,
}

impl SubIndex {
    /// Offsets for the sub-descriptor `sub` inside sums built for `sup` (both as the
    /// user names them: `sup`'s stored images hold the validity channel when it has
    /// depth features, [`FeatureSet::stored`]).
    pub fn new(sub: FeatureSet, sup: FeatureSet) -> SubIndex {
        let sup = sup.stored();
        let sub = sub.visible();
        let idx = sub.indices_in(sup);
        let mut si = Self::from_indices(&idx, sup.len());
        si.n = sup.has_valid().then(|| sup.len() - 1);
        si
    }

    pub fn from_indices(idx: &[usize], dsup: usize) -> SubIndex {
        let mut q = Vec::new();
        for a in 0..idx.len() {
            for b in a..idx.len() {
                q.push(dsup + upper_index(idx[a], idx[b], dsup));
            }
        }
        SubIndex { d: idx.len(), p: idx.to_vec(), q, n: None }
    }

    /// The sub-index a read of sums built for `sup` (as stored) needs: `None` (all of
    /// them) for a colour descriptor read whole, else the user's features of `sup` and
    /// the valid count.
    pub fn whole(sup: FeatureSet) -> Option<SubIndex> {
        sup.has_valid().then(|| SubIndex::new(sup.visible(), sup))
    }
}

/// Index of `(i, j)` (`i <= j`) in a row-major upper triangle of a `d x d` matrix.
#[inline]
pub fn upper_index(i: usize, j: usize, d: usize) -> usize {
    debug_assert!(i <= j);
    i * (2 * d - i + 1) / 2 + (j - i)
}

impl IntegralTensor {
    /// Builds `P` and `Q` over the whole stack's region.
    pub fn build(st: &FeatureStack) -> IntegralTensor {
        let mut it = IntegralTensor::default();
        it.rebuild(st);
        it
    }

    /// Same as [`build`](Self::build), reusing this tensor's allocation.
    pub fn rebuild(&mut self, st: &FeatureStack) {
        self.rebuild_with(st, false)
    }

    /// [`Self::rebuild`]; with `two_threads`, a region of at least [`SPLIT_VALUES`]
    /// values is built on two threads ([`build_fused_split`]: the same values).
    pub fn rebuild_with(&mut self, st: &FeatureStack, two_threads: bool) {
        let (w, h, d) = (st.region.w as usize, st.region.h as usize, st.d);
        let len = self.begin_full(st.region, st.set, d);
        let s = self.stride;
        if w * h * s >= PAR_VALUES {
            crate::dispatch_d!(d, build_fixed(&st.data, w, h, &mut self.data[..len]));
        } else if two_threads && w * h * s >= SPLIT_VALUES && w >= 2 {
            dispatch_ds!(d, build_fused_split(&st.data, w, h, &mut self.data[..len]));
        } else {
            dispatch_ds!(d, build_fused(&mut Flat { feat: &st.data, n: w * d }, w, h, &mut self.data[..len]));
        }
    }

    /// Sets the shape for a full build of `d` features `set` over `region` and zeroes
    /// the border; returns the values it uses.
    pub(super) fn begin_full(&mut self, region: IRect, set: FeatureSet, d: usize) -> usize {
        let (w, h) = (region.w as usize, region.h as usize);
        let s = d + d * (d + 1) / 2;
        self.w = w;
        self.h = h;
        self.d = d;
        self.stride = s;
        self.set = set;
        self.region = region;
        self.cslot.clear();
        self.rslot.clear();
        let len = (w + 1) * (h + 1) * s;
        // every entry is written below except the zero border (row 0, column 0); the
        // buffer never shrinks (trackers alternate between region sizes within a frame,
        // and growing a Vec back zero-fills it), only its first `len` values are used
        if self.data.len() < len {
            self.data.resize(len, 0.0);
        }
        self.data[..(w + 1) * s].iter_mut().for_each(|v| *v = 0.0);
        for y in 1..=h {
            let o = y * (w + 1) * s;
            self.data[o..o + s].iter_mut().for_each(|v| *v = 0.0);
        }
        len
    }

    /// [`Self::rebuild`] (with `lattice`, [`Self::rebuild_lattice`]) of `set` over
    /// `region` from rows of features that `fill(y, row)` writes (`w x d` values each,
    /// as a stack's row `y`) instead of from a stack: the same values, without a copy
    /// of the whole region's features (the optimiser's trackers select their columns
    /// from shared images). One thread.
    pub fn rebuild_rows(
        &mut self,
        region: IRect,
        set: FeatureSet,
        fill: &mut dyn FnMut(usize, &mut [f64]),
        lattice: Option<(&[usize], &[usize])>,
    ) {
        let (w, h, d) = (region.w as usize, region.h as usize, set.len());
        let s = d + d * (d + 1) / 2;
        let mut row = std::mem::take(&mut self.rowbuf);
        row.resize(w * d, 0.0);
        match lattice {
            Some((cols, rows)) => {
                let len = self.begin_lattice(region, set, d, cols, rows);
                dispatch_ds!(
                    d,
                    build_lattice_one(
                        &mut Filled { fill, buf: &mut row },
                        cols,
                        rows,
                        &mut self.vacc,
                        &mut self.data[..len]
                    )
                );
            }
            None if w * h * s < PAR_VALUES => {
                let len = self.begin_full(region, set, d);
                dispatch_ds!(d, build_fused(&mut Filled { fill, buf: &mut row }, w, h, &mut self.data[..len]));
            }
            None => {
                // a region this large is built in parallel from a whole stack
                let mut st = FeatureStack { set, region, d, data: vec![0.0; w * h * d] };
                for (y, r) in st.data.chunks_mut(w * d).enumerate() {
                    fill(y, r);
                }
                self.rebuild(&st);
            }
        }
        self.rowbuf = row;
    }

    /// [`Self::rebuild_rows`] from features read in place from whole-image planes
    /// ([`PlaneRows`]): the same values, without writing each row's pixels out
    /// interleaved first (the kernels read each pixel's features from the planes).
    pub fn rebuild_planes(
        &mut self,
        region: IRect,
        set: FeatureSet,
        src: &PlaneRows,
        lattice: Option<(&[usize], &[usize])>,
    ) {
        let (w, h, d) = (region.w as usize, region.h as usize, set.len());
        assert_eq!(src.cols.len(), d, "one plane per feature");
        let s = d + d * (d + 1) / 2;
        match lattice {
            Some((cols, rows)) => {
                let len = self.begin_lattice(region, set, d, cols, rows);
                dispatch_ds!(
                    d,
                    build_lattice_one(&mut PlaneSource::new(src, w), cols, rows, &mut self.vacc, &mut self.data[..len])
                );
            }
            None if w * h * s < PAR_VALUES => {
                let len = self.begin_full(region, set, d);
                dispatch_ds!(d, build_fused(&mut PlaneSource::new(src, w), w, h, &mut self.data[..len]));
            }
            None => self.rebuild_rows(region, set, &mut |y, row| src.row(y, row), None),
        }
    }

    /// Window sums of `r` (region-local): all `P` then `Q` entries (`sub = None`), or
    /// those of a sub-descriptor, written to the front of `out`.
    #[inline]
    pub fn window_sums(&self, r: &IRect, sub: Option<&SubIndex>, out: &mut [f64]) {
        self.window_sums_op::<false>(r, sub, out)
    }

    /// [`Self::window_sums`] added to `out` instead of written (`ADD`).
    #[inline]
    pub(super) fn window_sums_op<const ADD: bool>(&self, r: &IRect, sub: Option<&SubIndex>, out: &mut [f64]) {
        match sub {
            None => self.sums_at::<ADD>(r, 0..self.stride, &mut out[..self.stride]),
            Some(si) => {
                let k = si.d + si.q.len();
                self.sums_at::<ADD>(r, si.p.iter().copied().chain(si.q.iter().copied()), &mut out[..k])
            }
        }
    }

    /// The `n` of window `r` (region-local) for a read through `sub`: its count of
    /// valid pixels when the sums hold the validity channel, else its area.
    #[inline]
    pub fn window_count(&self, r: &IRect, sub: Option<&SubIndex>) -> f64 {
        match sub.and_then(|si| si.n) {
            Some(o) => {
                let mut n = [0.0];
                self.sums_at::<false>(r, std::iter::once(o), &mut n);
                n[0]
            }
            None => r.area() as f64,
        }
    }

    /// Regularised covariance of window `r` (region-local) as a packed upper triangle,
    /// for all features (`sub = None`) or a sub-descriptor.
    #[inline]
    pub fn window_packed(&self, r: &IRect, sub: Option<&SubIndex>, out: &mut [f64]) {
        self.window_moments(r, sub, out, None)
    }

    /// [`Self::window_packed`], and with `mean` the window's feature means (`d` values).
    #[inline]
    pub fn window_moments(&self, r: &IRect, sub: Option<&SubIndex>, out: &mut [f64], mean: Option<&mut [f64]>) {
        if sub.is_none() && self.set.has_valid() {
            // a depth descriptor read whole: its visible features over the valid pixels
            let si = SubIndex::whole(self.set);
            return self.window_moments(r, si.as_ref(), out, mean);
        }
        let d = sub.map_or(self.d, |si| si.d);
        dispatch_ds!(d, moments_fixed(self, r, sub, out, mean))
    }

    #[inline]
    pub(super) fn corner(&self, x: usize, y: usize) -> &[f64] {
        let o = if self.cslot.is_empty() {
            (y * (self.w + 1) + x) * self.stride
        } else {
            // a corner off the lattice indexes past the buffer (u32::MAX): a panic
            (self.rslot[y] as usize * self.ncols + self.cslot[x] as usize) * self.stride
        };
        &self.data[o..o + self.stride]
    }

    /// [`Self::rebuild_with`] at the local corner columns `cols` and rows `rows` only
    /// (each sorted, without repeats, within `0..=w` and `0..=h`): every corner there
    /// gets the value a full build gives it, bit for bit (the same chain of additions:
    /// the row's running sums over every pixel to its left, added to the corner above),
    /// but only those corners are stored and only their columns summed down. Many
    /// windows on a grid (the coarse stage) touch few distinct columns and rows, so the
    /// build is the per-pixel products alone, without the full tensor's memory traffic.
    /// Windows with a corner off the lattice must not be read (they panic).
    pub fn rebuild_lattice(&mut self, st: &FeatureStack, cols: &[usize], rows: &[usize]) {
        self.rebuild_lattice_with(st, cols, rows, false)
    }

    /// [`Self::rebuild_lattice`]; with `two_threads`, a region of at least
    /// [`SPLIT_VALUES`] values is built on two threads (the same values).
    pub fn rebuild_lattice_with(&mut self, st: &FeatureStack, cols: &[usize], rows: &[usize], two_threads: bool) {
        let (w, h, d) = (st.region.w as usize, st.region.h as usize, st.d);
        let len = self.begin_lattice(st.region, st.set, d, cols, rows);
        let two = two_threads && w * h * self.stride >= SPLIT_VALUES && w >= 2;
        dispatch_ds!(d, build_lattice(&st.data, w, cols, rows, &mut self.vacc, &mut self.data[..len], two));
    }

    /// Sets the shape for a lattice build (see [`Self::rebuild_lattice`]); returns the
    /// values it uses.
    pub(super) fn begin_lattice(
        &mut self,
        region: IRect,
        set: FeatureSet,
        d: usize,
        cols: &[usize],
        rows: &[usize],
    ) -> usize {
        let (w, h) = (region.w as usize, region.h as usize);
        let s = d + d * (d + 1) / 2;
        debug_assert!(cols.windows(2).all(|p| p[0] < p[1]) && cols.last().is_none_or(|&c| c <= w));
        debug_assert!(rows.windows(2).all(|p| p[0] < p[1]) && rows.last().is_none_or(|&r| r <= h));
        self.w = w;
        self.h = h;
        self.d = d;
        self.stride = s;
        self.set = set;
        self.region = region;
        self.ncols = cols.len();
        self.cslot.clear();
        self.cslot.resize(w + 1, u32::MAX);
        for (i, &c) in cols.iter().enumerate() {
            self.cslot[c] = i as u32;
        }
        self.rslot.clear();
        self.rslot.resize(h + 1, u32::MAX);
        for (i, &r) in rows.iter().enumerate() {
            self.rslot[r] = i as u32;
        }
        let len = cols.len() * rows.len() * s;
        if self.data.len() < len {
            self.data.resize(len, 0.0);
        }
        self.vacc.clear();
        self.vacc.resize(cols.len() * s, 0.0);
        len
    }

    /// Sums over window `r` (region-local coordinates) for the entries in `offsets`,
    /// written to `out` (or added to it: `ADD`).
    #[inline]
    pub(super) fn sums_at<const ADD: bool>(&self, r: &IRect, offsets: impl Iterator<Item = usize>, out: &mut [f64]) {
        debug_assert!(r.x >= 0 && r.y >= 0 && (r.x + r.w) as usize <= self.w && (r.y + r.h) as usize <= self.h);
        let (x0, y0) = (r.x as usize, r.y as usize);
        let (x1, y1) = (x0 + r.w as usize, y0 + r.h as usize);
        let a = self.corner(x0, y0);
        let b = self.corner(x1, y0);
        let c = self.corner(x0, y1);
        let e = self.corner(x1, y1);
        for (o, k) in out.iter_mut().zip(offsets) {
            let v = e[k] - b[k] - c[k] + a[k];
            if ADD {
                *o += v;
            } else {
                *o = v;
            }
        }
    }

    /// Regularised covariance of window `r` (region-local) over all `d` features.
    #[inline]
    pub fn covariance(&self, r: &IRect, out: &mut SymMat) {
        let mut u = [0.0f64; MAX_FEATURES * (MAX_FEATURES + 1) / 2];
        self.window_packed(r, None, &mut u);
        *out = SymMat::from_upper(self.set.visible().len(), &u);
    }

    /// Regularised covariance of window `r` for a sub-descriptor (principal sub-matrix),
    /// reading only the sums it needs.
    #[inline]
    pub fn covariance_sub(&self, r: &IRect, sub: &SubIndex, out: &mut SymMat) {
        let mut u = [0.0f64; MAX_FEATURES * (MAX_FEATURES + 1) / 2];
        self.window_packed(r, Some(sub), &mut u);
        *out = SymMat::from_upper(sub.d, &u);
    }
}

/// The integral tensors of a region cut in two at a row: `top` over the rows above the
/// cut, `bottom` over the rows from it down (each with its own origin, so two threads
/// can build them at once and no row is summed twice). A window's sums are those of
/// its part above the cut plus those of its part below.
#[derive(Clone, Copy)]
pub struct SplitTensor<'a> {
    pub top: &'a IntegralTensor,
    pub bottom: &'a IntegralTensor,
}

impl SplitTensor<'_> {
    /// Window sums of `r` (frame coordinates, inside the union of the two regions), as
    /// [`IntegralTensor::window_sums`].
    #[inline]
    pub fn window_sums(&self, r: &IRect, sub: Option<&SubIndex>, out: &mut [f64]) {
        let cut = self.bottom.region.y;
        if r.y >= cut {
            return self.bottom.window_sums(&r.relative_to(&self.bottom.region), sub, out);
        }
        if r.y + r.h <= cut {
            return self.top.window_sums(&r.relative_to(&self.top.region), sub, out);
        }
        let above = IRect::new(r.x, r.y, r.w, cut - r.y);
        let below = IRect::new(r.x, cut, r.w, r.y + r.h - cut);
        self.top.window_sums(&above.relative_to(&self.top.region), sub, out);
        self.bottom.window_sums_op::<true>(&below.relative_to(&self.bottom.region), sub, out);
    }

    /// [`IntegralTensor::window_count`] of `r` (frame coordinates).
    #[inline]
    pub fn window_count(&self, r: &IRect, sub: Option<&SubIndex>) -> f64 {
        let Some(o) = sub.and_then(|si| si.n) else { return r.area() as f64 };
        let cut = self.bottom.region.y;
        let mut n = [0.0];
        let mut part = |it: &IntegralTensor, q: IRect| {
            let mut v = [0.0];
            it.sums_at::<false>(&q.relative_to(&it.region), std::iter::once(o), &mut v);
            n[0] += v[0];
        };
        if r.y >= cut {
            part(self.bottom, *r);
        } else if r.y + r.h <= cut {
            part(self.top, *r);
        } else {
            part(self.top, IRect::new(r.x, r.y, r.w, cut - r.y));
            part(self.bottom, IRect::new(r.x, cut, r.w, r.y + r.h - cut));
        }
        n[0]
    }
}

/// A window with fewer than [`MIN_VALID`] valid depth pixels: its sums cleared and `n`
/// set so that the covariance is the regularisation alone (`C = 1e-6 I`, means 0).
/// Returns the `n` to use.
#[inline(always)]
pub fn guard_count(n: f64, sums: &mut [f64]) -> f64 {
    if n < MIN_VALID {
        sums.iter_mut().for_each(|v| *v = 0.0);
        MIN_VALID
    } else {
        n
    }
}

/// [`IntegralTensor::window_moments`] for `D` features (`S` sums: a buffer of the size
/// needed, not of the largest descriptor, to zero per window).
#[inline(always)]
pub(super) fn moments_fixed<const D: usize, const S: usize>(
    it: &IntegralTensor,
    r: &IRect,
    sub: Option<&SubIndex>,
    out: &mut [f64],
    mean: Option<&mut [f64]>,
) {
    let mut sums = [0.0f64; S];
    let mut n = r.area() as f64;
    match sub {
        None => it.sums_at::<false>(r, 0..S, &mut sums),
        Some(si) => {
            it.sums_at::<false>(r, si.p.iter().copied().chain(si.q.iter().copied()), &mut sums);
            if si.n.is_some() {
                n = guard_count(it.window_count(r, sub), &mut sums);
            }
        }
    }
    let (p, q) = sums.split_at(D);
    packed_cov_from_sums::<D>(p, q, n, out);
    if let Some(m) = mean {
        for (m, p) in m.iter_mut().zip(p) {
            *m = p / n;
        }
    }
}
