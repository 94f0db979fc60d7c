//! Row sources: where a build reads each row's feature values (an interleaved stack, rows
//! written on demand, or whole-image planes read in place), and the per-row and per-pixel
//! accumulation kernels (with AVX2 versions chosen at run time) that every build shares.

/// Where a one-thread build reads each row's features, and the row kernels that read
/// them: interleaved rows ([`Interleaved`]: a stack's, or rows written on demand) or
/// planes read in place ([`PlaneSource`]).
pub(super) trait Rows<const D: usize, const S: usize> {
    /// [`fused_row`] over row `y`'s pixels (as many as `here` has blocks).
    fn fused(&mut self, y: usize, acc: &mut [f64; S], here: &mut [f64], up: &[f64]);
    /// [`lattice_row`] from pixel 0 over row `y`'s pixels up to the last of `cols`.
    fn lattice(&mut self, y: usize, acc: &mut [f64; S], cols: &[usize], vacc: &mut [f64]);
}

/// Rows of `D`-value pixels, interleaved: a stack's rows in place ([`Flat`]), or rows
/// written on demand into one buffer ([`Filled`]).
pub(super) trait Interleaved {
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
pub(super) struct Flat<'a> {
    pub(super) feat: &'a [f64],
    pub(super) n: usize,
}

impl Interleaved for Flat<'_> {
    #[inline]
    fn row(&mut self, y: usize) -> &[f64] {
        &self.feat[y * self.n..(y + 1) * self.n]
    }
}

/// Rows `fill(y, buf)` writes.
pub(super) struct Filled<'a> {
    pub(super) fill: &'a mut dyn FnMut(usize, &mut [f64]),
    pub(super) buf: &'a mut [f64],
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
    pub(super) fn y_value(&self, y: usize) -> f64 {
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
    pub(super) fn rows<'b, const D: usize>(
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
pub(super) struct PlaneSource<'a> {
    pub(super) src: &'a PlaneRows<'a>,
    pub(super) ramp: Vec<f64>,
    pub(super) yrow: Vec<f64>,
}

impl<'a> PlaneSource<'a> {
    /// For rows of at most `w` pixels.
    pub(super) fn new(src: &'a PlaneRows<'a>, w: usize) -> PlaneSource<'a> {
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

/// A run of pixels of one row ([`fused_pixel`] for each): `feat` their features, `here`
/// and `up` their corner blocks in this row and the row above.
#[inline(always)]
pub(super) fn fused_row<const D: usize, const S: usize>(
    acc: &mut [f64; S],
    feat: &[f64],
    here: &mut [f64],
    up: &[f64],
) {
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

pub(super) type RowKernel<const S: usize> = fn(&mut [f64; S], &[f64], &mut [f64], &[f64]);

/// The row kernel for this CPU: AVX2 where it has it (detected at run time, so one
/// binary serves every x86-64), else the baseline build.
pub(super) fn row_kernel<const D: usize, const S: usize>() -> RowKernel<S> {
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
pub(super) fn fused_row_planes<const D: usize, const S: usize>(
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

pub(super) type PlaneKernel<const D: usize, const S: usize> = fn(&mut [f64; S], &[&[f64]; D], &mut [f64], &[f64]);

/// The planar row kernel for this CPU (see [`row_kernel`]).
pub(super) fn plane_kernel<const D: usize, const S: usize>() -> PlaneKernel<D, S> {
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
pub(super) fn fused_pixel<const D: usize, const S: usize>(
    acc: &mut [f64; S],
    f: &[f64; D],
    here: &mut [f64; S],
    up: &[f64; S],
) {
    // the same additions either way (product rounded, then added): a block of
    // products first vectorises best for small blocks; for large ones its
    // per-pixel zero-fill became a memset call, so the products go straight in
    if S <= SMALL_BLOCK {
        let mut v = [0.0f64; S];
        v[..D].copy_from_slice(f);
        let mut k = D;
        for i in 0..D {
            let fi = f[i];
            #[allow(clippy::needless_range_loop)]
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

/// Adds one pixel's features and their products (upper triangle, row by row) to the
/// running sums `acc` (`D` + `D(D+1)/2` values).
#[inline(always)]
pub(super) fn accumulate_pixel<const D: usize>(acc: &mut [f64], f: &[f64; D]) {
    for k in 0..D {
        acc[k] += f[k];
    }
    let mut k = D;
    for i in 0..D {
        let fi = f[i];
        #[allow(clippy::needless_range_loop)]
        for j in i..D {
            acc[k] += fi * f[j];
            k += 1;
        }
    }
}

/// Largest block (values per pixel) built through a temporary block of products.
pub(super) const SMALL_BLOCK: usize = 54;

/// One row of [`build_lattice`]: the running sums `acc` continued over the row's
/// pixels `feat` (the first is pixel `x0`), added at each lattice column of `cols`
/// (all past `x0`) to its block of the row above (`vacc`) as [`fused_pixel`] adds them,
/// `acc + up`; the pixels after the last column are summed too (a hand-over).
#[inline(always)]
pub(super) fn lattice_row<const D: usize, const S: usize>(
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
            v[k] += acc[k];
        }
    }
    for f in feat[(x - x0) * D..].chunks_exact(D) {
        accumulate_pixel::<D>(acc, f.try_into().unwrap());
    }
}

pub(super) type LatticeKernel<const S: usize> = fn(&mut [f64; S], &[f64], usize, &[usize], &mut [f64]);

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
pub(super) fn lattice_kernel<const D: usize, const S: usize>() -> LatticeKernel<S> {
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
pub(super) fn lattice_row_planes<const D: usize, const S: usize>(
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
            v[k] += acc[k];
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

pub(super) type LatticePlaneKernel<const D: usize, const S: usize> =
    fn(&mut [f64; S], &[&[f64]; D], &[usize], &mut [f64]);

/// The planar lattice row kernel for this CPU (see [`row_kernel`]).
pub(super) fn lattice_plane_kernel<const D: usize, const S: usize>() -> LatticePlaneKernel<D, S> {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above)
        return |a, f, c, v| unsafe { lattice_row_planes_avx2::<D, S>(a, f, c, v) };
    }
    lattice_row_planes::<D, S>
}
