//! Integral tensors (Tuzel, Porikli, Meer 2006): first-order prefix sums `P` of every
//! feature and second-order prefix sums `Q` of every pairwise product, over one region.
//! Any axis-aligned window's covariance then costs `O(d^2)`:
//! `C = (Q_w - P_w P_w^T / n) / (n - 1)` with `P_w`, `Q_w` read from four corners.
//!
//! Storage: `(w+1) x (h+1)` corners, each a block of `d + d(d+1)/2` f64 values (P, then
//! Q's upper triangle row by row), so the four corner reads of a window are four short
//! contiguous runs. Sums are f64 of region-local values: exact enough that the window
//! covariance equals the two-pass direct covariance to ~1e-10 relative (tested).
//!
//! A *lattice* build ([`IntegralTensor::rebuild_lattice`]) stores only the corners at
//! given columns and rows, with a full build's values there bit for bit: a coarse grid
//! of windows reads few distinct columns and rows, and skipping the rest turns a
//! memory-bound pass (every corner's block written) into the per-pixel products alone
//! (measured: a 200 x 140 region, 11 features, 44 of 201 columns: 2.5 -> 0.6 ms).
//!
//! Features come from a stack (pixel-interleaved), from rows written on demand
//! ([`IntegralTensor::rebuild_rows`]), or read in place from whole-image planes
//! ([`IntegralTensor::rebuild_planes`]: the optimiser's trackers, each taking its own
//! features out of one frame's shared images); every way gives the same values.

use crate::covariance::packed_cov_from_sums;
use crate::covariance::SymMat;
use crate::features::{FeatureSet, FeatureStack, MAX_FEATURES};
use crate::geometry::IRect;

/// Calls `f::<D, S>` with `S = D + D(D+1)/2`, the values per corner block.
macro_rules! dispatch_ds {
    ($d:expr, $f:ident ( $($args:expr),* )) => {
        match $d {
            1 => $f::<1, 2>($($args),*), 2 => $f::<2, 5>($($args),*), 3 => $f::<3, 9>($($args),*),
            4 => $f::<4, 14>($($args),*), 5 => $f::<5, 20>($($args),*), 6 => $f::<6, 27>($($args),*),
            7 => $f::<7, 35>($($args),*), 8 => $f::<8, 44>($($args),*), 9 => $f::<9, 54>($($args),*),
            10 => $f::<10, 65>($($args),*), 11 => $f::<11, 77>($($args),*), 12 => $f::<12, 90>($($args),*),
            13 => $f::<13, 104>($($args),*), 14 => $f::<14, 119>($($args),*), 15 => $f::<15, 135>($($args),*),
            16 => $f::<16, 152>($($args),*),
            d => panic!("descriptor dimension {d} outside 1..=16"),
        }
    };
}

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
    cslot: Vec<u32>,
    rslot: Vec<u32>,
    /// corner columns a lattice row holds
    ncols: usize,
    /// the lattice build's running column sums
    vacc: Vec<f64>,
    /// one row of features ([`Self::rebuild_rows`])
    rowbuf: Vec<f64>,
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
}

impl SubIndex {
    /// Offsets for the sub-descriptor `sub` inside sums built for `sup`.
    pub fn new(sub: FeatureSet, sup: FeatureSet) -> SubIndex {
        let idx = sub.indices_in(sup);
        Self::from_indices(&idx, sup.len())
    }

    pub fn from_indices(idx: &[usize], dsup: usize) -> SubIndex {
        let mut q = Vec::new();
        for a in 0..idx.len() {
            for b in a..idx.len() {
                q.push(dsup + upper_index(idx[a], idx[b], dsup));
            }
        }
        SubIndex { d: idx.len(), p: idx.to_vec(), q }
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
    fn begin_full(&mut self, region: IRect, set: FeatureSet, d: usize) -> usize {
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
    fn window_sums_op<const ADD: bool>(&self, r: &IRect, sub: Option<&SubIndex>, out: &mut [f64]) {
        match sub {
            None => self.sums_at::<ADD>(r, 0..self.stride, &mut out[..self.stride]),
            Some(si) => {
                let k = si.d + si.q.len();
                self.sums_at::<ADD>(r, si.p.iter().copied().chain(si.q.iter().copied()), &mut out[..k])
            }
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
        let d = sub.map_or(self.d, |si| si.d);
        dispatch_ds!(d, moments_fixed(self, r, sub, out, mean))
    }

    #[inline]
    fn corner(&self, x: usize, y: usize) -> &[f64] {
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
    fn begin_lattice(&mut self, region: IRect, set: FeatureSet, d: usize, cols: &[usize], rows: &[usize]) -> usize {
        let (w, h) = (region.w as usize, region.h as usize);
        let s = d + d * (d + 1) / 2;
        debug_assert!(cols.windows(2).all(|p| p[0] < p[1]) && cols.last().map_or(true, |&c| c <= w));
        debug_assert!(rows.windows(2).all(|p| p[0] < p[1]) && rows.last().map_or(true, |&r| r <= h));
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
    fn sums_at<const ADD: bool>(&self, r: &IRect, offsets: impl Iterator<Item = usize>, out: &mut [f64]) {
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
        *out = SymMat::from_upper(self.d, &u);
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
}

/// [`IntegralTensor::window_moments`] for `D` features (`S` sums: a buffer of the size
/// needed, not of the largest descriptor, to zero per window).
#[inline(always)]
fn moments_fixed<const D: usize, const S: usize>(
    it: &IntegralTensor,
    r: &IRect,
    sub: Option<&SubIndex>,
    out: &mut [f64],
    mean: Option<&mut [f64]>,
) {
    let mut sums = [0.0f64; S];
    let n = r.area() as f64;
    match sub {
        None => it.sums_at::<false>(r, 0..S, &mut sums),
        Some(si) => it.sums_at::<false>(r, si.p.iter().copied().chain(si.q.iter().copied()), &mut sums),
    }
    let (p, q) = sums.split_at(D);
    packed_cov_from_sums::<D>(p, q, n, out);
    if let Some(m) = mean {
        for (m, p) in m.iter_mut().zip(p) {
            *m = p / n;
        }
    }
}

/// Prefix sums in one pass (regions below [`PAR_VALUES`]): each corner block is the
/// row's running sums plus the block above, `acc + above`, the same additions as the
/// two-pass [`build_fixed`], so the same values. With the block size `S` known at compile
/// time the loops unroll and the running sums can live in registers.
fn build_fused<const D: usize, const S: usize>(src: &mut impl Rows<D, S>, w: usize, h: usize, data: &mut [f64]) {
    debug_assert_eq!(S, D + D * (D + 1) / 2);
    let row = (w + 1) * S;
    for y in 0..h {
        let mut acc = [0.0f64; S];
        let (above, below) = data.split_at_mut((y + 1) * row);
        let up = &above[y * row..(y + 1) * row];
        let here = &mut below[..row];
        src.fused(y, &mut acc, &mut here[S..], &up[S..]);
    }
}

/// Where a one-thread build reads each row's features, and the row kernels that read
/// them: interleaved rows ([`Interleaved`]: a stack's, or rows written on demand) or
/// planes read in place ([`PlaneSource`]).
trait Rows<const D: usize, const S: usize> {
    /// [`fused_row`] over row `y`'s pixels (as many as `here` has blocks).
    fn fused(&mut self, y: usize, acc: &mut [f64; S], here: &mut [f64], up: &[f64]);
    /// [`lattice_row`] from pixel 0 over row `y`'s pixels up to the last of `cols`.
    fn lattice(&mut self, y: usize, acc: &mut [f64; S], cols: &[usize], vacc: &mut [f64]);
}

/// Rows of `D`-value pixels, interleaved: a stack's rows in place ([`Flat`]), or rows
/// written on demand into one buffer ([`Filled`]).
trait Interleaved {
    fn row(&mut self, y: usize) -> &[f64];
}

impl<T: Interleaved, const D: usize, const S: usize> Rows<D, S> for T {
    #[inline]
    fn fused(&mut self, y: usize, acc: &mut [f64; S], here: &mut [f64], up: &[f64]) {
        let n = here.len() / S;
        row_kernel::<D, S>()(acc, &self.row(y)[..n * D], here, up)
    }

    #[inline]
    fn lattice(&mut self, y: usize, acc: &mut [f64; S], cols: &[usize], vacc: &mut [f64]) {
        let n = cols.last().map_or(0, |&c| c);
        lattice_kernel::<D, S>()(acc, &self.row(y)[..n * D], 0, cols, vacc)
    }
}

/// A stack's rows of `n` values each.
struct Flat<'a> {
    feat: &'a [f64],
    n: usize,
}

impl Interleaved for Flat<'_> {
    #[inline]
    fn row(&mut self, y: usize) -> &[f64] {
        &self.feat[y * self.n..(y + 1) * self.n]
    }
}

/// Rows `fill(y, buf)` writes.
struct Filled<'a> {
    fill: &'a mut dyn FnMut(usize, &mut [f64]),
    buf: &'a mut [f64],
}

impl Interleaved for Filled<'_> {
    fn row(&mut self, y: usize) -> &[f64] {
        (self.fill)(y, self.buf);
        self.buf
    }
}

/// Where [`PlaneRows`] reads one feature: a whole-image plane, or the local column
/// (`X`) or row (`Y`, offset) as a value.
#[derive(Clone, Copy)]
pub enum PlaneCol<'a> {
    Plane(&'a [f64]),
    X,
    Y,
}

/// A region's features in whole-image planes, read in place: local pixel `(x, y)`'s
/// feature `k` is `cols[k]`'s plane at `start + y * stride + x`, or `x` (X), or
/// `y + y_base` (Y), as f64.
pub struct PlaneRows<'a> {
    pub cols: Vec<PlaneCol<'a>>,
    pub start: usize,
    pub stride: usize,
    pub y_base: i32,
}

impl PlaneRows<'_> {
    /// Local row `y`'s value of a Y column.
    #[inline]
    fn y_value(&self, y: usize) -> f64 {
        (y as i32 + self.y_base) as f64
    }

    /// Local row `y`'s pixels, interleaved (`d` values each, `o.len() / d` of them),
    /// into `o`.
    pub fn row(&self, y: usize, o: &mut [f64]) {
        let d = self.cols.len();
        let w = o.len() / d;
        for (k, c) in self.cols.iter().enumerate() {
            let col = o[k..].iter_mut().step_by(d);
            match *c {
                PlaneCol::Plane(p) => col.zip(&p[self.start + y * self.stride..][..w]).for_each(|(o, v)| *o = *v),
                PlaneCol::X => col.enumerate().for_each(|(x, o)| *o = x as f64),
                PlaneCol::Y => col.for_each(|o| *o = self.y_value(y)),
            }
        }
    }

    /// Local row `y`'s `D` feature rows of `w` pixels each: slices of the planes, and
    /// of `ramp` (X: `0..w`) or `yrow` (Y: refilled with the row's value).
    #[inline(always)]
    fn rows<'b, const D: usize>(
        &'b self,
        y: usize,
        w: usize,
        ramp: &'b [f64],
        yrow: &'b mut Vec<f64>,
    ) -> [&'b [f64]; D] {
        if self.cols.iter().any(|c| matches!(c, PlaneCol::Y)) {
            yrow.clear();
            yrow.resize(w, self.y_value(y));
        }
        let yrow = &*yrow;
        std::array::from_fn(|k| match self.cols[k] {
            PlaneCol::Plane(p) => &p[self.start + y * self.stride..][..w],
            PlaneCol::X => &ramp[..w],
            PlaneCol::Y => &yrow[..w],
        })
    }
}

/// [`PlaneRows`] as a one-thread build's row source, with the X ramp and the Y row its
/// rows point into.
struct PlaneSource<'a> {
    src: &'a PlaneRows<'a>,
    ramp: Vec<f64>,
    yrow: Vec<f64>,
}

impl<'a> PlaneSource<'a> {
    /// For rows of at most `w` pixels.
    fn new(src: &'a PlaneRows<'a>, w: usize) -> PlaneSource<'a> {
        PlaneSource { src, ramp: (0..w).map(|x| x as f64).collect(), yrow: Vec::new() }
    }
}

impl<const D: usize, const S: usize> Rows<D, S> for PlaneSource<'_> {
    #[inline]
    fn fused(&mut self, y: usize, acc: &mut [f64; S], here: &mut [f64], up: &[f64]) {
        let rows = self.src.rows::<D>(y, here.len() / S, &self.ramp, &mut self.yrow);
        plane_kernel::<D, S>()(acc, &rows, here, up)
    }

    #[inline]
    fn lattice(&mut self, y: usize, acc: &mut [f64; S], cols: &[usize], vacc: &mut [f64]) {
        let rows = self.src.rows::<D>(y, cols.last().map_or(0, |&c| c), &self.ramp, &mut self.yrow);
        lattice_plane_kernel::<D, S>()(acc, &rows, cols, vacc)
    }
}

/// The running sums of a row handed from the thread building its left half to the one
/// building its right half, row by row ([`build_fused_split`], [`build_lattice`]).
struct HandOver<const S: usize> {
    handed: Vec<std::sync::OnceLock<[f64; S]>>,
    /// the left half unwound: the right one stops waiting
    abandoned: std::sync::atomic::AtomicBool,
}

impl<const S: usize> HandOver<S> {
    fn new(rows: usize) -> HandOver<S> {
        HandOver { handed: (0..rows).map(|_| std::sync::OnceLock::new()).collect(), abandoned: Default::default() }
    }

    /// The left half's running sums at the end of row `y`.
    fn give(&self, y: usize, acc: [f64; S]) {
        let _ = self.handed[y].set(acc);
    }

    /// Waits for row `y`'s (`None`: the left half unwound).
    fn take(&self, y: usize) -> Option<[f64; S]> {
        use std::sync::atomic::Ordering;
        let mut spins = 0u32;
        loop {
            if let Some(a) = self.handed[y].get() {
                return Some(*a);
            }
            if self.abandoned.load(Ordering::Acquire) {
                return None;
            }
            std::hint::spin_loop();
            // should both threads ever share one core, let the left half run
            spins = spins.wrapping_add(1);
            if spins % 4096 == 0 {
                std::thread::yield_now();
            }
        }
    }

    /// Runs `left` here and `right` on the duo helper ([`crate::duo::join`]); should
    /// `left` unwind, `right` is told to stop waiting.
    fn join(&self, left: impl FnOnce(), right: impl FnOnce() + Send) {
        struct Guard<'a>(&'a std::sync::atomic::AtomicBool, bool);
        impl Drop for Guard<'_> {
            fn drop(&mut self) {
                if !self.1 {
                    self.0.store(true, std::sync::atomic::Ordering::Release);
                }
            }
        }
        crate::duo::join(
            || {
                let mut g = Guard(&self.abandoned, false);
                left();
                g.1 = true;
            },
            right,
        );
    }
}

/// A run of pixels of one row ([`fused_pixel`] for each): `feat` their features, `here`
/// and `up` their corner blocks in this row and the row above.
#[inline(always)]
fn fused_row<const D: usize, const S: usize>(acc: &mut [f64; S], feat: &[f64], here: &mut [f64], up: &[f64]) {
    for ((f, hb), ub) in feat.chunks_exact(D).zip(here.chunks_exact_mut(S)).zip(up.chunks_exact(S)) {
        fused_pixel::<D, S>(acc, f.try_into().unwrap(), hb.try_into().unwrap(), ub.try_into().unwrap());
    }
}

/// [`fused_row`] compiled for AVX2: the same operations on each value (a product
/// rounded, then added; Rust never fuses them), so the same bits, on wider vectors.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn fused_row_avx2<const D: usize, const S: usize>(
    acc: &mut [f64; S],
    feat: &[f64],
    here: &mut [f64],
    up: &[f64],
) {
    fused_row::<D, S>(acc, feat, here, up)
}

type RowKernel<const S: usize> = fn(&mut [f64; S], &[f64], &mut [f64], &[f64]);

/// The row kernel for this CPU: AVX2 where it has it (detected at run time, so one
/// binary serves every x86-64), else the baseline build.
fn row_kernel<const D: usize, const S: usize>() -> RowKernel<S> {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above)
        return |a, f, h, u| unsafe { fused_row_avx2::<D, S>(a, f, h, u) };
    }
    fused_row::<D, S>
}

/// [`fused_row`] over `rows[k]` (feature `k` of each of the row's pixels) instead of
/// interleaved pixels.
#[inline(always)]
fn fused_row_planes<const D: usize, const S: usize>(
    acc: &mut [f64; S],
    rows: &[&[f64]; D],
    here: &mut [f64],
    up: &[f64],
) {
    let w = here.len() / S;
    assert!(rows.iter().all(|r| r.len() >= w));
    for (x, (hb, ub)) in here.chunks_exact_mut(S).zip(up.chunks_exact(S)).enumerate() {
        // SAFETY: x < w <= every row's length (asserted above)
        let f: [f64; D] = std::array::from_fn(|k| unsafe { *rows[k].get_unchecked(x) });
        fused_pixel::<D, S>(acc, &f, hb.try_into().unwrap(), ub.try_into().unwrap());
    }
}

/// [`fused_row_planes`] compiled for AVX2 (the same operations, so the same bits).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn fused_row_planes_avx2<const D: usize, const S: usize>(
    acc: &mut [f64; S],
    rows: &[&[f64]; D],
    here: &mut [f64],
    up: &[f64],
) {
    fused_row_planes::<D, S>(acc, rows, here, up)
}

type PlaneKernel<const D: usize, const S: usize> = fn(&mut [f64; S], &[&[f64]; D], &mut [f64], &[f64]);

/// The planar row kernel for this CPU (see [`row_kernel`]).
fn plane_kernel<const D: usize, const S: usize>() -> PlaneKernel<D, S> {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above)
        return |a, r, h, u| unsafe { fused_row_planes_avx2::<D, S>(a, r, h, u) };
    }
    fused_row_planes::<D, S>
}

/// One pixel of [`build_fused`]: its features `f` and their products added to the
/// row's running sums `acc`, and its corner block `here = acc + up` (the block above).
#[inline(always)]
fn fused_pixel<const D: usize, const S: usize>(acc: &mut [f64; S], f: &[f64; D], here: &mut [f64; S], up: &[f64; S]) {
    // the same additions either way (product rounded, then added): a block of
    // products first vectorises best for small blocks; for large ones its
    // per-pixel zero-fill became a memset call, so the products go straight in
    if S <= SMALL_BLOCK {
        let mut v = [0.0f64; S];
        v[..D].copy_from_slice(f);
        let mut k = D;
        for i in 0..D {
            let fi = f[i];
            for j in i..D {
                v[k] = fi * f[j];
                k += 1;
            }
        }
        for k in 0..S {
            acc[k] += v[k];
            here[k] = acc[k] + up[k];
        }
    } else {
        accumulate_pixel(acc, f);
        for k in 0..S {
            here[k] = acc[k] + up[k];
        }
    }
}

/// [`IntegralTensor::rebuild_lattice`]'s build: `vacc` holds each lattice column's
/// corner block of the row reached, `data` receives them at the lattice rows. With
/// `two_threads`, the helper takes the lattice columns right of the middle pixel,
/// continuing each row's running sums from where this thread's left half ended them
/// (handed over row by row, as in [`build_fused_split`]): the same chains, the same bits.
fn build_lattice<const D: usize, const S: usize>(
    feat: &[f64],
    w: usize,
    cols: &[usize],
    rows: &[usize],
    vacc: &mut [f64],
    data: &mut [f64],
    two_threads: bool,
) {
    let nc = cols.len();
    let c = w / 2;
    let split = cols.partition_point(|&x| x <= c);
    if !two_threads || rows.is_empty() || split == 0 || split == nc {
        return build_lattice_one::<D, S>(&mut Flat { feat, n: w * D }, cols, rows, vacc, data);
    }
    let (last_col, last_row) = (cols[nc - 1], rows[rows.len() - 1]);
    let r0 = lattice_zero_row::<S>(nc, rows, data);
    // the lattice rows' blocks, cut at the split column
    let (mut lefts, mut rights): (Vec<&mut [f64]>, Vec<&mut [f64]>) =
        data[r0 * nc * S..rows.len() * nc * S].chunks_mut(nc * S).map(|r| r.split_at_mut(split * S)).unzip();
    let (va, vb) = vacc.split_at_mut(split * S);
    let (ca, cb) = cols.split_at(split);
    let kernel = lattice_kernel::<D, S>();
    let ho = HandOver::<S>::new(last_row);
    // corner row `rows[r0 + ri]` is complete after pixel row `y` = that row - 1
    let is_lattice_row = |ri: usize, y: usize| rows.get(r0 + ri) == Some(&(y + 1));
    ho.join(
        || {
            let mut ri = 0;
            for y in 0..last_row {
                let mut acc = [0.0f64; S];
                kernel(&mut acc, &feat[y * w * D..(y * w + c) * D], 0, ca, va);
                ho.give(y, acc);
                if is_lattice_row(ri, y) {
                    lefts[ri].copy_from_slice(va);
                    ri += 1;
                }
            }
        },
        || {
            let mut ri = 0;
            for y in 0..last_row {
                let Some(mut acc) = ho.take(y) else { return };
                kernel(&mut acc, &feat[(y * w + c) * D..(y * w + last_col) * D], c, cb, vb);
                if is_lattice_row(ri, y) {
                    rights[ri].copy_from_slice(vb);
                    ri += 1;
                }
            }
        },
    );
}

/// Zeroes corner row 0's blocks where it is a lattice row (it is zero in a full build);
/// returns how many lattice rows that settled (0 or 1).
fn lattice_zero_row<const S: usize>(nc: usize, rows: &[usize], data: &mut [f64]) -> usize {
    if rows.first() == Some(&0) {
        data[..nc * S].iter_mut().for_each(|v| *v = 0.0);
        1
    } else {
        0
    }
}

/// [`build_lattice`] on one thread, from any row source. Pixels right of the last
/// lattice column and below the last lattice row never reach a lattice corner.
fn build_lattice_one<const D: usize, const S: usize>(
    src: &mut impl Rows<D, S>,
    cols: &[usize],
    rows: &[usize],
    vacc: &mut [f64],
    data: &mut [f64],
) {
    let nc = cols.len();
    if nc == 0 || rows.is_empty() {
        return;
    }
    let last_row = rows[rows.len() - 1];
    let mut ri = lattice_zero_row::<S>(nc, rows, data);
    for y in 0..last_row {
        let mut acc = [0.0f64; S];
        src.lattice(y, &mut acc, cols, vacc);
        if rows.get(ri) == Some(&(y + 1)) {
            data[ri * nc * S..(ri + 1) * nc * S].copy_from_slice(vacc);
            ri += 1;
        }
    }
}

/// One row of [`build_lattice`]: the running sums `acc` continued over the row's
/// pixels `feat` (the first is pixel `x0`), added at each lattice column of `cols`
/// (all past `x0`) to its block of the row above (`vacc`) as [`fused_pixel`] adds them,
/// `acc + up`; the pixels after the last column are summed too (a hand-over).
#[inline(always)]
fn lattice_row<const D: usize, const S: usize>(
    acc: &mut [f64; S],
    feat: &[f64],
    x0: usize,
    cols: &[usize],
    vacc: &mut [f64],
) {
    let mut x = x0;
    for (&c, v) in cols.iter().zip(vacc.chunks_exact_mut(S)) {
        for f in feat[(x - x0) * D..(c - x0) * D].chunks_exact(D) {
            accumulate_pixel::<D>(acc, f.try_into().unwrap());
        }
        x = c;
        let v: &mut [f64; S] = v.try_into().unwrap();
        for k in 0..S {
            v[k] = acc[k] + v[k];
        }
    }
    for f in feat[(x - x0) * D..].chunks_exact(D) {
        accumulate_pixel::<D>(acc, f.try_into().unwrap());
    }
}

type LatticeKernel<const S: usize> = fn(&mut [f64; S], &[f64], usize, &[usize], &mut [f64]);

/// [`lattice_row`] compiled for AVX2 (the same operations, so the same bits).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn lattice_row_avx2<const D: usize, const S: usize>(
    acc: &mut [f64; S],
    feat: &[f64],
    x0: usize,
    cols: &[usize],
    vacc: &mut [f64],
) {
    lattice_row::<D, S>(acc, feat, x0, cols, vacc)
}

/// The lattice row kernel for this CPU (see [`row_kernel`]).
fn lattice_kernel<const D: usize, const S: usize>() -> LatticeKernel<S> {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above)
        return |a, f, x0, c, v| unsafe { lattice_row_avx2::<D, S>(a, f, x0, c, v) };
    }
    lattice_row::<D, S>
}

/// [`lattice_row`] from pixel 0 over `feat[k]` (feature `k` of each pixel up to the
/// last lattice column) instead of interleaved pixels.
#[inline(always)]
fn lattice_row_planes<const D: usize, const S: usize>(
    acc: &mut [f64; S],
    feat: &[&[f64]; D],
    cols: &[usize],
    vacc: &mut [f64],
) {
    let n = cols.last().map_or(0, |&c| c);
    assert!(feat.iter().all(|r| r.len() >= n));
    let mut x = 0;
    for (&c, v) in cols.iter().zip(vacc.chunks_exact_mut(S)) {
        for p in x..c {
            // SAFETY: p < c <= n <= every row's length (asserted above; cols ascend)
            let f: [f64; D] = std::array::from_fn(|k| unsafe { *feat[k].get_unchecked(p) });
            accumulate_pixel::<D>(acc, &f);
        }
        x = c;
        let v: &mut [f64; S] = v.try_into().unwrap();
        for k in 0..S {
            v[k] = acc[k] + v[k];
        }
    }
}

/// [`lattice_row_planes`] compiled for AVX2 (the same operations, so the same bits).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn lattice_row_planes_avx2<const D: usize, const S: usize>(
    acc: &mut [f64; S],
    feat: &[&[f64]; D],
    cols: &[usize],
    vacc: &mut [f64],
) {
    lattice_row_planes::<D, S>(acc, feat, cols, vacc)
}

type LatticePlaneKernel<const D: usize, const S: usize> = fn(&mut [f64; S], &[&[f64]; D], &[usize], &mut [f64]);

/// The planar lattice row kernel for this CPU (see [`row_kernel`]).
fn lattice_plane_kernel<const D: usize, const S: usize>() -> LatticePlaneKernel<D, S> {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above)
        return |a, f, c, v| unsafe { lattice_row_planes_avx2::<D, S>(a, f, c, v) };
    }
    lattice_row_planes::<D, S>
}

/// [`build_fused`] on two threads ([`crate::duo::join`]), the same values: this thread
/// builds the left half of every row's corner blocks, the helper the right half, each
/// right half starting from the running sums its row's left half ended with (handed
/// over row by row, so the helper trails by at most a row). Each value is the same
/// chain of additions as in the one-thread build.
fn build_fused_split<const D: usize, const S: usize>(feat: &[f64], w: usize, h: usize, data: &mut [f64]) {
    let row = (w + 1) * S;
    let c = w / 2;
    // corner columns 0..=c (pixels 0..c) on the left, c+1..=w (pixels c..w) on the right
    let (mut lefts, mut rights): (Vec<&mut [f64]>, Vec<&mut [f64]>) =
        data[..(h + 1) * row].chunks_mut(row).map(|r| r.split_at_mut((c + 1) * S)).unzip();
    let ho = HandOver::<S>::new(h);
    let kernel = row_kernel::<D, S>();
    ho.join(
        || {
            for y in 0..h {
                let mut acc = [0.0f64; S];
                let (above, below) = lefts.split_at_mut(y + 1);
                let (up, here) = (&*above[y], &mut *below[0]);
                kernel(&mut acc, &feat[y * w * D..(y * w + c) * D], &mut here[S..], &up[S..]);
                ho.give(y, acc);
            }
        },
        || {
            for y in 0..h {
                let Some(mut acc) = ho.take(y) else { return };
                let (above, below) = rights.split_at_mut(y + 1);
                let (up, here) = (&*above[y], &mut *below[0]);
                kernel(&mut acc, &feat[(y * w + c) * D..(y + 1) * w * D], here, up);
            }
        },
    );
}

/// Adds one pixel's features and their products (upper triangle, row by row) to the
/// running sums `acc` (`D` + `D(D+1)/2` values).
#[inline(always)]
fn accumulate_pixel<const D: usize>(acc: &mut [f64], f: &[f64; D]) {
    for k in 0..D {
        acc[k] += f[k];
    }
    let mut k = D;
    for i in 0..D {
        let fi = f[i];
        for j in i..D {
            acc[k] += fi * f[j];
            k += 1;
        }
    }
}

/// Largest block (values per pixel) built through a temporary block of products.
const SMALL_BLOCK: usize = 54;

/// Integral tensors of at least this many values are built on two threads when the
/// engine allows it ([`IntegralTensor::rebuild_with`]): about 0.1 ms of work, so the
/// hand-over per row costs little.
pub const SPLIT_VALUES: usize = 150_000;

/// Integral tensors of at least this many values are built with two threads.
pub const PAR_VALUES: usize = 8_000_000;

/// Prefix sums for a fixed dimension `D`. Small regions: one fused pass. Large ones: two
/// passes that each run in parallel and give the same bits: (1) every row's running
/// sums of features and products, written into that row; (2) each row adds the
/// finished row above it.
fn build_fixed<const D: usize>(feat: &[f64], w: usize, h: usize, data: &mut [f64]) {
    use rayon::prelude::*;
    let s = D + D * (D + 1) / 2;
    let row = (w + 1) * s;
    let row_pass = |(y, here_row): (usize, &mut [f64])| {
        let mut acc = [0.0f64; MAX_FEATURES + MAX_FEATURES * (MAX_FEATURES + 1) / 2];
        let acc = &mut acc[..s];
        for x in 0..w {
            let f: &[f64; D] = feat[(y * w + x) * D..(y * w + x + 1) * D].try_into().unwrap();
            accumulate_pixel(acc, f);
            let o = (x + 1) * s;
            here_row[o..o + s].copy_from_slice(acc);
        }
    };
    let rows = &mut data[row..];
    rows.par_chunks_mut(row).enumerate().for_each(row_pass);
    // vertical pass: split the columns among threads, each walks all rows
    let mid = (row / 2 / s) * s;
    let ptr = SyncPtr(data.as_mut_ptr());
    let len = data.len();
    let pass = move |c0: usize, c1: usize| {
        for y in 1..h {
            for c in c0..c1 {
                let i = (y + 1) * row + c;
                debug_assert!(i < len);
                // SAFETY: i and i - row are in bounds ((h+1) rows of `row` values);
                // the two threads touch disjoint column ranges [c0, c1).
                unsafe { *ptr.at(i) += *ptr.at(i - row) };
            }
        }
    };
    rayon::join(|| pass(0, mid), || pass(mid, row));
}

/// A raw pointer the two halves of the vertical pass share: they write disjoint column
/// ranges of every row, so no element is accessed by both threads.
#[derive(Clone, Copy)]
struct SyncPtr(*mut f64);
unsafe impl Send for SyncPtr {}
unsafe impl Sync for SyncPtr {}
impl SyncPtr {
    #[inline(always)]
    unsafe fn at(&self, i: usize) -> *mut f64 {
        self.0.add(i)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_region_cut_in_two_gives_every_windows_sums() {
        use crate::features::{compute_features_from, compute_features_into, Frame};
        let (fw, fh) = (48u32, 40u32);
        let rgb: Vec<u8> = (0..fw * fh * 3).map(|i| ((i * 7919 + i / 97) % 253) as u8).collect();
        let f = Frame::new(fw, fh, rgb);
        let region = IRect::new(5, 4, 30, 31);
        for (set, exact) in [(FeatureSet::parse("R,G,B,X,Y").unwrap(), true), (FeatureSet::all(), false)] {
            let mut st = FeatureStack { set, region, d: 0, data: Vec::new() };
            compute_features_into(&f, region, set, &mut st);
            let whole = IntegralTensor::build(&st);
            let cut = 17;
            let (ra, rb) = (IRect::new(5, 4, 30, cut - 4), IRect::new(5, cut, 30, 35 - cut));
            compute_features_from(&f, ra, region.y, set, &mut st);
            let top = IntegralTensor::build(&st);
            compute_features_from(&f, rb, region.y, set, &mut st);
            let bottom = IntegralTensor::build(&st);
            let split = SplitTensor { top: &top, bottom: &bottom };
            let sub = SubIndex::new(FeatureSet::parse("G,X,Y").unwrap(), set);
            let k = whole.stride;
            for w in [
                IRect::new(6, 5, 9, 20),
                IRect::new(10, 16, 12, 2),
                IRect::new(5, 4, 30, 31),
                IRect::new(7, 5, 4, 3),
                IRect::new(9, 20, 5, 9),
            ] {
                let (mut a, mut b) = (vec![0.0; k], vec![0.0; k]);
                whole.window_sums(&w.relative_to(&region), None, &mut a);
                split.window_sums(&w, None, &mut b);
                for (x, y) in a.iter().zip(&b) {
                    // colour and position are integers: their sums are exact either way
                    if exact {
                        assert_eq!(x, y, "{set} {w:?}");
                    } else {
                        assert!((x - y).abs() <= 1e-11 * x.abs().max(1.0), "{set} {w:?}: {x} vs {y}");
                    }
                }
                let n = sub.d + sub.q.len();
                let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
                whole.window_sums(&w.relative_to(&region), Some(&sub), &mut a);
                split.window_sums(&w, Some(&sub), &mut b);
                assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= 1e-11 * x.abs().max(1.0)), "{set} {w:?} sub");
            }
        }
    }

    #[test]
    fn lattice_build_gives_the_full_builds_corners_bit_for_bit() {
        use crate::features::{compute_features_into, Frame};
        let (fw, fh) = (90u32, 70u32);
        let rgb: Vec<u8> = (0..fw * fh * 3).map(|i| ((i * 7919 + i / 97) % 253) as u8).collect();
        let f = Frame::new(fw, fh, rgb);
        for (set, region) in [
            (FeatureSet::all(), IRect::new(3, 2, 81, 64)),
            (FeatureSet::parse("R,Ix,Mag").unwrap(), IRect::new(0, 0, 90, 70)),
            (FeatureSet::parse("G,X,Y,Dir").unwrap(), IRect::new(10, 5, 7, 40)),
        ] {
            let mut st = FeatureStack { set, region, d: 0, data: Vec::new() };
            compute_features_into(&f, region, set, &mut st);
            let full = IntegralTensor::build(&st);
            let (w, h) = (region.w as usize, region.h as usize);
            // a grid of windows' corners, with and without the border, and a lone column
            for (cols, rows) in [
                ((0..=w).step_by(5).chain([w]).collect::<Vec<_>>(), (0..=h).step_by(3).collect::<Vec<_>>()),
                ((2..w).step_by(7).collect(), (1..h).step_by(4).chain([h]).collect()),
                (vec![w / 2], vec![h]),
            ] {
                let (mut cols, mut rows) = (cols, rows);
                cols.dedup();
                rows.dedup();
                let mut lat = IntegralTensor::default();
                lat.rebuild_lattice(&st, &cols, &rows);
                // and on two threads (the helper takes the columns right of the middle)
                let mut lat2 = IntegralTensor::default();
                lat2.rebuild_lattice_with(&st, &cols, &rows, true);
                for &y in &rows {
                    for &x in &cols {
                        for l in [&lat, &lat2] {
                            let (a, b) = (full.corner(x, y), l.corner(x, y));
                            assert!(
                                a.iter().zip(b).all(|(a, b)| a.to_bits() == b.to_bits()),
                                "{set} corner ({x}, {y})"
                            );
                        }
                    }
                }
                // windows on the lattice: the same covariances and means as from the full build
                let win = IRect::new(
                    cols[0] as i32,
                    rows[0] as i32,
                    (cols[cols.len() - 1] - cols[0]) as i32,
                    (rows[rows.len() - 1] - rows[0]) as i32,
                );
                if win.area() > 0 {
                    let t = set.len() * (set.len() + 1) / 2;
                    let (mut a, mut b, mut ma, mut mb) =
                        (vec![0.0; t], vec![0.0; t], vec![0.0; set.len()], vec![0.0; set.len()]);
                    full.window_moments(&win, None, &mut a, Some(&mut ma));
                    lat.window_moments(&win, None, &mut b, Some(&mut mb));
                    assert_eq!((a, ma), (b, mb), "{set} {win:?}");
                }
            }
            // built from rows handed over one at a time: the same values
            let row = |y: usize, r: &mut [f64]| r.copy_from_slice(&st.data[y * w * set.len()..(y + 1) * w * set.len()]);
            let mut byrows = IntegralTensor::default();
            byrows.rebuild_rows(region, set, &mut { row }, None);
            assert!(
                full.data[..(w + 1) * (h + 1) * full.stride]
                    .iter()
                    .zip(&byrows.data)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{set} rows"
            );
            let (cols, rows) = ((0..=w).step_by(4).collect::<Vec<_>>(), (0..=h).step_by(5).collect::<Vec<_>>());
            byrows.rebuild_rows(region, set, &mut { row }, Some((&cols, &rows)));
            for &y in &rows {
                for &x in &cols {
                    assert!(
                        full.corner(x, y).iter().zip(byrows.corner(x, y)).all(|(a, b)| a.to_bits() == b.to_bits()),
                        "{set} rows lattice ({x}, {y})"
                    );
                }
            }
            // the tensor goes back to full builds
            let mut t = IntegralTensor::default();
            // an empty lattice holds nothing (and builds nothing)
            t.rebuild_lattice(&st, &[], &[]);
            t.rebuild_lattice(&st, &[0, 1], &[0, 1]);
            t.rebuild(&st);
            assert!(full.data[..(w + 1) * (h + 1) * full.stride]
                .iter()
                .zip(&t.data)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
            assert_eq!(t.corner(w, h), full.corner(w, h));
        }
    }

    #[test]
    fn planes_read_in_place_give_the_stacks_build_bit_for_bit() {
        use crate::features::{compute_features_from, Feature, Frame};
        let (fw, fh) = (400u32, 300u32);
        let rgb: Vec<u8> = (0..fw * fh * 3).map(|i| ((i * 7919 + i / 97) % 253) as u8).collect();
        let f = Frame::new(fw, fh, rgb);
        // whole-frame images of every feature but X and Y, one plane each
        let union = FeatureSet::parse("R,G,B,Ix,Iy,Ixx,Iyy,Mag,Dir").unwrap();
        let mut st = FeatureStack { set: union, region: f.bounds(), d: 0, data: Vec::new() };
        compute_features_from(&f, f.bounds(), 0, union, &mut st);
        let planes: Vec<Vec<f64>> =
            (0..st.d).map(|k| st.data.iter().skip(k).step_by(st.d).copied().collect()).collect();
        let all = FeatureSet::all();
        // (set, region, the frame row Y counts from); the last is above PAR_VALUES
        for (set, region, y0) in [
            (FeatureSet::parse("R,X,Iy,Y,Dir").unwrap(), IRect::new(7, 5, 60, 45), 5),
            (FeatureSet::parse("G,Ixx").unwrap(), IRect::new(31, 0, 17, 300), 0),
            (FeatureSet::parse("X,Y,Mag").unwrap(), IRect::new(100, 50, 33, 70), 20),
            (all, IRect::new(0, 10, 400, 290), 4),
        ] {
            let d = set.len();
            assert_eq!(set == all, region.area() as usize * (d + d * (d + 1) / 2) >= PAR_VALUES);
            let mut own = FeatureStack { set, region, d: 0, data: Vec::new() };
            compute_features_from(&f, region, y0, set, &mut own);
            let want = IntegralTensor::build(&own);
            let cols = set
                .features()
                .into_iter()
                .map(|ft| match ft {
                    Feature::X => PlaneCol::X,
                    Feature::Y => PlaneCol::Y,
                    _ => PlaneCol::Plane(&planes[union.features().iter().position(|u| *u == ft).unwrap()]),
                })
                .collect();
            let src = PlaneRows {
                cols,
                start: (region.y * fw as i32 + region.x) as usize,
                stride: fw as usize,
                y_base: region.y - y0,
            };
            let mut got = IntegralTensor::default();
            got.rebuild_planes(region, set, &src, None);
            let len = (region.w as usize + 1) * (region.h as usize + 1) * want.stride;
            assert!(
                want.data[..len].iter().zip(&got.data[..len]).all(|(a, b)| a.to_bits() == b.to_bits()),
                "{set} {region:?}"
            );
            let (w, h) = (region.w as usize, region.h as usize);
            let (lc, lr) = ((1..=w).step_by(6).collect::<Vec<_>>(), (0..=h).step_by(4).chain([h]).collect::<Vec<_>>());
            let mut lr = lr;
            lr.dedup();
            got.rebuild_planes(region, set, &src, Some((&lc, &lr)));
            for &y in &lr {
                for &x in &lc {
                    assert!(
                        want.corner(x, y).iter().zip(got.corner(x, y)).all(|(a, b)| a.to_bits() == b.to_bits()),
                        "{set} {region:?} lattice ({x}, {y})"
                    );
                }
            }
            // the interleaved rows the planes give are the region's own images
            let mut row = vec![f64::NAN; w * d];
            for y in [0, h / 2, h - 1] {
                src.row(y, &mut row);
                assert_eq!(row, own.data[y * w * d..(y + 1) * w * d], "{set} {region:?} row {y}");
            }
        }
    }

    #[test]
    #[should_panic]
    fn a_corner_off_the_lattice_is_not_read() {
        use crate::features::{compute_features_into, Frame};
        let f = Frame::new(20, 20, vec![7; 20 * 20 * 3]);
        let region = IRect::new(0, 0, 20, 20);
        let set = FeatureSet::parse("R,G").unwrap();
        let mut st = FeatureStack { set, region, d: 0, data: Vec::new() };
        compute_features_into(&f, region, set, &mut st);
        let mut lat = IntegralTensor::default();
        lat.rebuild_lattice(&st, &[0, 10], &[0, 10]);
        let mut out = vec![0.0; 5];
        lat.window_sums(&IRect::new(0, 0, 5, 10), None, &mut out);
    }

    #[test]
    fn two_thread_build_gives_the_one_thread_values() {
        use crate::features::{compute_features_into, Frame};
        let (fw, fh) = (90u32, 70u32);
        let rgb: Vec<u8> = (0..fw * fh * 3).map(|i| ((i * 7919 + i / 97) % 253) as u8).collect();
        let f = Frame::new(fw, fh, rgb);
        for (set, region) in [
            (FeatureSet::all(), IRect::new(3, 2, 81, 64)),
            (FeatureSet::parse("R,Ix,Mag").unwrap(), IRect::new(0, 0, 90, 70)),
            (FeatureSet::all(), IRect::new(10, 5, 3, 40)),
        ] {
            let mut st = FeatureStack { set, region, d: 0, data: Vec::new() };
            compute_features_into(&f, region, set, &mut st);
            let one = IntegralTensor::build(&st);
            let (w, h) = (region.w as usize, region.h as usize);
            let mut two = vec![0.0; one.data.len()];
            crate::dispatch_d!(set.len(), build_split_for_test(&st.data, w, h, &mut two));
            // every corner block, bit for bit (the border of zeros included)
            assert!(one.data.iter().zip(&two).all(|(a, b)| a.to_bits() == b.to_bits()), "{set} {region:?}");
            // through the engine's entry point too (a region above the threshold)
            let mut t = IntegralTensor::default();
            t.rebuild_with(&st, true);
            assert!(one.data.iter().zip(&t.data).all(|(a, b)| a.to_bits() == b.to_bits()));
        }
        fn build_split_for_test<const D: usize>(feat: &[f64], w: usize, h: usize, data: &mut [f64]) {
            dispatch_ds!(D, build_fused_split(feat, w, h, data))
        }
    }

    #[test]
    fn fused_and_two_pass_builds_agree() {
        // the parallel two-pass build only runs on very large regions: compare it with
        // the fused one directly on a small one (same values, entry by entry)
        let (w, h) = (13usize, 9usize);
        let feat: Vec<f64> = (0..w * h * 4).map(|i| ((i * 7919) % 251) as f64 * 0.37 - 20.0).collect();
        let s = 4 + 10;
        let mut a = vec![0.0; (w + 1) * (h + 1) * s];
        let mut b = a.clone();
        build_fused::<4, 14>(&mut Flat { feat: &feat, n: w * 4 }, w, h, &mut a);
        build_fixed::<4>(&feat, w, h, &mut b);
        assert_eq!(a, b);
        assert!(a.iter().any(|v| *v != 0.0));
    }

    #[test]
    fn the_avx2_row_kernel_gives_the_baseline_bits() {
        fn check<const D: usize, const S: usize>() {
            let w = 29;
            let feat: Vec<f64> =
                (0..w * D).map(|i| ((i * 7919) % 251) as f64 * 0.37 - 20.0 + 1.0 / (i + 3) as f64).collect();
            let up: Vec<f64> = (0..w * S).map(|i| (i as f64).sqrt() * 1e3 + 0.1).collect();
            let (mut acc_a, mut acc_b) = ([0.5f64; S], [0.5f64; S]);
            let (mut a, mut b) = (vec![0.0; w * S], vec![0.0; w * S]);
            fused_row::<D, S>(&mut acc_a, &feat, &mut a, &up);
            row_kernel::<D, S>()(&mut acc_b, &feat, &mut b, &up);
            assert_eq!(a, b, "D = {D}");
            assert_eq!(acc_a, acc_b, "D = {D}");
        }
        // the small-block path (products first) and the large one (straight in)
        check::<4, 14>();
        check::<11, 77>();
        check::<16, 152>();
    }
    use crate::covariance::covariance_direct;
    use crate::features::{compute_features, Frame};

    fn noise_frame(w: u32, h: u32, seed: u64) -> Frame {
        let mut s = seed;
        let mut rgb = Vec::new();
        for _ in 0..w * h * 3 {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            rgb.push((s >> 56) as u8);
        }
        Frame::new(w, h, rgb)
    }

    #[test]
    fn upper_index_is_dense() {
        let d = 5;
        let mut k = 0;
        for i in 0..d {
            for j in i..d {
                assert_eq!(upper_index(i, j, d), k);
                k += 1;
            }
        }
    }

    #[test]
    fn window_covariance_matches_direct() {
        let f = noise_frame(40, 30, 7);
        let region = IRect::new(3, 2, 30, 25);
        let st = compute_features(&f, region, FeatureSet::all());
        let it = IntegralTensor::build(&st);
        for r in [IRect::new(0, 0, 30, 25), IRect::new(5, 4, 8, 8), IRect::new(10, 3, 3, 9)] {
            let mut c = SymMat::zeros(11);
            it.covariance(&r, &mut c);
            let samples: Vec<&[f64]> = (r.y..r.y + r.h)
                .flat_map(|y| (r.x..r.x + r.w).map(move |x| (x as usize, y as usize)))
                .map(|(x, y)| st.pixel(x, y))
                .collect();
            let mut direct = covariance_direct(&samples);
            direct.regularise();
            assert!(c.rel_frobenius(&direct) < 1e-10, "window {r:?}: {}", c.rel_frobenius(&direct));
            // sub-descriptor = principal sub-matrix
            let sub = FeatureSet::parse("G,Y,Ixx,Dir").unwrap();
            let si = SubIndex::new(sub, FeatureSet::all());
            let mut cs = SymMat::zeros(4);
            it.covariance_sub(&r, &si, &mut cs);
            let mut full = SymMat::zeros(11);
            it.covariance(&r, &mut full);
            let pr = full.principal(&sub.indices_in(FeatureSet::all()));
            assert!(cs.rel_frobenius(&pr) < 1e-14);
        }
    }
}
