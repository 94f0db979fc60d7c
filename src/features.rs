//! Feature catalogue: the one source of truth for which per-pixel features exist, their
//! names, their order, and how each is computed on the CPU. A descriptor ("chromosome")
//! is a [`FeatureSet`], a bit vector over this catalogue. The GPU engine, the optimiser
//! and the reports all take names and order from here.
//!
//! Conventions (shared with the WGSL kernels in `shaders/`):
//! * intensity `I = 0.299 R + 0.587 G + 0.114 B` (R, G, B in 0..255);
//! * derivatives are 3x3 Sobel filters on `I`, borders replicated from the *frame*
//!   (pixels outside the region are read from the frame, outside the frame clamped);
//!   `Ix = [-1 0 1] x [1 2 1]^T / 8`, `Ixx = [1 -2 1] x [1 2 1]^T / 4`, transposed for y;
//! * `Mag = sqrt(Ix^2 + Iy^2)`, `Dir = atan2(|Iy|, |Ix|)` in `[0, pi/2]`;
//! * `X`, `Y` are region-local pixel coordinates (column/row offset from the region's
//!   top-left corner). Covariance is translation invariant, so this changes no
//!   descriptor but keeps integral sums small.
//!
//! To add a feature (depth, a Gabor response, ...): add a [`Feature`] variant, its entry
//! in [`Feature::ALL`] and [`Feature::name`], and its computation in
//! [`compute_features`]. The tracker, optimiser and reports need no change. The GPU needs
//! its fixed-point scale (`gpu::layout::feature_scale`, a match the compiler checks is
//! complete), a case in `shaders/features.wgsl`, and the regenerated constants of
//! `shaders/catalogue.wgsl` (`UPDATE_CATALOGUE=1 cargo test --lib gpu::layout`; a test
//! fails while the checked-in file differs from the catalogue).

use crate::error::{Error, Result};
use crate::geometry::IRect;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

use crate::image::Frame;

/// Upper bound on the number of features in one descriptor (room above the 11 built-in).
pub const MAX_FEATURES: usize = 16;

/// One per-pixel feature of the catalogue.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Feature {
    R,
    G,
    B,
    X,
    Y,
    Ix,
    Iy,
    Ixx,
    Iyy,
    Mag,
    Dir,
}

impl Feature {
    /// The catalogue, in canonical order (bit `i` of a [`FeatureSet`] is `ALL[i]`).
    pub const ALL: [Feature; 11] = [
        Feature::R,
        Feature::G,
        Feature::B,
        Feature::X,
        Feature::Y,
        Feature::Ix,
        Feature::Iy,
        Feature::Ixx,
        Feature::Iyy,
        Feature::Mag,
        Feature::Dir,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Feature::R => "R",
            Feature::G => "G",
            Feature::B => "B",
            Feature::X => "X",
            Feature::Y => "Y",
            Feature::Ix => "Ix",
            Feature::Iy => "Iy",
            Feature::Ixx => "Ixx",
            Feature::Iyy => "Iyy",
            Feature::Mag => "Mag",
            Feature::Dir => "Dir",
        }
    }

    pub fn description(self) -> &'static str {
        match self {
            Feature::R => "red channel, 0..255",
            Feature::G => "green channel, 0..255",
            Feature::B => "blue channel, 0..255",
            Feature::X => "column, region-local pixels",
            Feature::Y => "row, region-local pixels",
            Feature::Ix => "Sobel first derivative of intensity along x",
            Feature::Iy => "Sobel first derivative of intensity along y",
            Feature::Ixx => "Sobel second derivative of intensity along x",
            Feature::Iyy => "Sobel second derivative of intensity along y",
            Feature::Mag => "gradient magnitude sqrt(Ix^2+Iy^2)",
            Feature::Dir => "gradient direction atan2(|Iy|,|Ix|), radians",
        }
    }

    /// Position in the catalogue (its bit in a [`FeatureSet`]).
    pub fn index(self) -> usize {
        Feature::ALL.iter().position(|&f| f == self).unwrap()
    }

    /// Whether computing this feature needs the Sobel derivatives of intensity.
    pub fn needs_gradient(self) -> bool {
        matches!(self, Feature::Ix | Feature::Iy | Feature::Ixx | Feature::Iyy | Feature::Mag | Feature::Dir)
    }

    pub fn from_name(s: &str) -> Option<Feature> {
        Feature::ALL.iter().copied().find(|f| f.name().eq_ignore_ascii_case(s.trim()))
    }
}

/// A descriptor: an ordered subset of the catalogue, stored as a bit vector.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, Default)]
#[serde(into = "String", try_from = "String")]
pub struct FeatureSet(pub u32);

impl FeatureSet {
    pub const EMPTY: FeatureSet = FeatureSet(0);

    pub fn all() -> FeatureSet {
        FeatureSet((1u32 << Feature::ALL.len()) - 1)
    }

    /// Number of features in the catalogue (the chromosome length).
    pub fn catalogue_len() -> usize {
        Feature::ALL.len()
    }

    pub fn from_features(fs: &[Feature]) -> FeatureSet {
        FeatureSet(fs.iter().fold(0, |m, f| m | (1 << f.index())))
    }

    pub fn contains(self, f: Feature) -> bool {
        self.0 & (1 << f.index()) != 0
    }

    pub fn len(self) -> usize {
        self.0.count_ones() as usize
    }

    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    pub fn union(self, o: FeatureSet) -> FeatureSet {
        FeatureSet(self.0 | o.0)
    }

    pub fn is_subset_of(self, o: FeatureSet) -> bool {
        self.0 & !o.0 == 0
    }

    /// Features in canonical order.
    pub fn features(self) -> Vec<Feature> {
        Feature::ALL.iter().copied().filter(|&f| self.contains(f)).collect()
    }

    /// Positions of `self`'s features inside the ordered feature list of `sup`
    /// (which must contain them): the rows/columns of the principal sub-matrix.
    pub fn indices_in(self, sup: FeatureSet) -> Vec<usize> {
        assert!(self.is_subset_of(sup), "{self} is not a subset of {sup}");
        sup.features().iter().enumerate().filter(|(_, f)| self.contains(**f)).map(|(i, _)| i).collect()
    }

    /// Bit string in catalogue order, e.g. `11111000000` for R,G,B,X,Y.
    pub fn bit_string(self) -> String {
        (0..Feature::ALL.len()).map(|i| if self.0 & (1 << i) != 0 { '1' } else { '0' }).collect()
    }

    /// Parses `R,G,B,X,Y`, a bit string (`11111000000`), or `all`.
    pub fn parse(s: &str) -> Result<FeatureSet> {
        let t = s.trim();
        if t.eq_ignore_ascii_case("all") {
            return Ok(FeatureSet::all());
        }
        let n = Feature::ALL.len();
        if t.len() == n && t.chars().all(|c| c == '0' || c == '1') {
            let mut m = 0;
            for (i, c) in t.chars().enumerate() {
                if c == '1' {
                    m |= 1 << i;
                }
            }
            if m == 0 {
                return Err(Error::input(format!("feature set '{s}' selects no feature")));
            }
            return Ok(FeatureSet(m));
        }
        let mut m = 0u32;
        for part in t.split([',', '+', ' ']).filter(|p| !p.is_empty()) {
            let f = Feature::from_name(part).ok_or_else(|| {
                Error::input(format!(
                    "unknown feature '{part}' in '{s}' (known: {})",
                    Feature::ALL.map(|f| f.name()).join(",")
                ))
            })?;
            m |= 1 << f.index();
        }
        if m == 0 {
            return Err(Error::input(format!("feature set '{s}' selects no feature")));
        }
        Ok(FeatureSet(m))
    }

    /// The feature sets of the original work's Table 1.
    pub fn table1() -> Vec<(&'static str, FeatureSet)> {
        use Feature::*;
        vec![
            ("RGBXY", FeatureSet::from_features(&[R, G, B, X, Y])),
            ("+Ix,Iy", FeatureSet::from_features(&[R, G, B, X, Y, Ix, Iy])),
            ("+Ixx,Iyy", FeatureSet::from_features(&[R, G, B, X, Y, Ix, Iy, Ixx, Iyy])),
            ("+Mag", FeatureSet::from_features(&[R, G, B, X, Y, Ix, Iy, Ixx, Iyy, Mag])),
            ("+Dir", FeatureSet::all()),
        ]
    }
}

impl fmt::Display for FeatureSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let names: Vec<&str> = self.features().iter().map(|f| f.name()).collect();
        write!(f, "{}", names.join(","))
    }
}

impl fmt::Debug for FeatureSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "FeatureSet({self})")
    }
}

impl FromStr for FeatureSet {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        FeatureSet::parse(s)
    }
}

impl From<FeatureSet> for String {
    fn from(f: FeatureSet) -> String {
        f.to_string()
    }
}

impl TryFrom<String> for FeatureSet {
    type Error = Error;
    fn try_from(s: String) -> Result<Self> {
        FeatureSet::parse(&s)
    }
}

/// Feature images of one region: `d` values per pixel, interleaved, row-major.
#[derive(Clone, Debug)]
pub struct FeatureStack {
    pub set: FeatureSet,
    pub region: IRect,
    pub d: usize,
    /// the first `w * h * d` values are the region's (a reused buffer may be longer)
    pub data: Vec<f64>,
}

impl FeatureStack {
    #[inline]
    pub fn pixel(&self, x: usize, y: usize) -> &[f64] {
        let i = (y * self.region.w as usize + x) * self.d;
        &self.data[i..i + self.d]
    }
}

/// Computes the features of `set` (in canonical order) for every pixel of `region`
/// (which must lie inside the frame). Reuses `out`'s allocation.
pub fn compute_features_into(frame: &Frame, region: IRect, set: FeatureSet, out: &mut FeatureStack) {
    compute_features_from(frame, region, region.y, set, out)
}

/// [`compute_features_into`] with Y counted from frame row `y0` instead of the
/// region's top row (the lower band of a region cut in two keeps the whole region's
/// coordinates, so sums over both bands add up: see `integral::SplitTensor`).
pub fn compute_features_from(frame: &Frame, region: IRect, y0: i32, set: FeatureSet, out: &mut FeatureStack) {
    compute_features_with(frame, region, y0, set, out, false)
}

/// [`compute_features_from`]; with `two_threads`, a region of at least [`SPLIT_WORK`]
/// is computed in two row halves at once ([`crate::duo::join`]; the same values, each
/// pixel's arithmetic does not depend on who computes it).
pub fn compute_features_with(
    frame: &Frame,
    region: IRect,
    y0: i32,
    set: FeatureSet,
    out: &mut FeatureStack,
    two_threads: bool,
) {
    assert!(frame.bounds().contains_rect(&region), "region {region:?} outside frame");
    let feats = set.features();
    let d = feats.len();
    let (w, h) = (region.w as usize, region.h as usize);
    out.set = set;
    out.region = region;
    out.d = d;
    // every value is overwritten below; the buffer never shrinks (a tracker's regions
    // change size from frame to frame, and growing back zero-fills), only the first
    // `w * h * d` values are this region's
    if out.data.len() < w * h * d {
        out.data.resize(w * h * d, 0.0);
    }
    let need_grad = feats.iter().any(|f| f.needs_gradient());
    prefetch_region(frame, region);
    // Intensity with a one-pixel border (read from the frame, clamped at its edges).
    let (gw, gh) = (w + 2, h + 2);
    thread_local! {
        /// intensity and Sobel buffers, reused across calls on this thread
        static BUFS: std::cell::RefCell<(Vec<f64>, Vec<f64>)> = const { std::cell::RefCell::new((Vec::new(), Vec::new())) };
    }
    let (mut inten, mut grads) = BUFS.with(|b| std::mem::take(&mut *b.borrow_mut()));
    if need_grad {
        if inten.len() < gw * gh {
            inten.resize(gw * gh, 0.0);
        }
        for yy in 0..gh {
            for xx in 0..gw {
                inten[yy * gw + xx] = frame.intensity(region.x + xx as i32 - 1, region.y + yy as i32 - 1);
            }
        }
    }
    // Sobel responses, per row: Ix, Iy, Ixx, Iyy (w values each)
    let grad_row = |(y, out): (usize, &mut [f64])| {
        let (r0, r1, r2) = (&inten[y * gw..][..gw], &inten[(y + 1) * gw..][..gw], &inten[(y + 2) * gw..][..gw]);
        let (gx, rest) = out.split_at_mut(w);
        let (gy, rest) = rest.split_at_mut(w);
        let (gxx, gyy) = rest.split_at_mut(w);
        for x in 0..w {
            let (a, b_, c) = (r0[x], r0[x + 1], r0[x + 2]);
            let (d_, e, f) = (r1[x], r1[x + 1], r1[x + 2]);
            let (g, h_, i) = (r2[x], r2[x + 1], r2[x + 2]);
            gx[x] = ((c + 2.0 * f + i) - (a + 2.0 * d_ + g)) / 8.0;
            gy[x] = ((g + 2.0 * h_ + i) - (a + 2.0 * b_ + c)) / 8.0;
            gxx[x] = ((a - 2.0 * b_ + c) + 2.0 * (d_ - 2.0 * e + f) + (g - 2.0 * h_ + i)) / 4.0;
            gyy[x] = ((a - 2.0 * d_ + g) + 2.0 * (b_ - 2.0 * e + h_) + (c - 2.0 * f + i)) / 4.0;
        }
    };
    let work = w * h * (d + if need_grad { 8 } else { 0 });
    let par = work >= PAR_WORK;
    let split = !par && two_threads && work >= SPLIT_WORK && h >= 2;
    // `f` on each of the first `h` rows of `row` values of `data`: on every thread
    // (rayon), in two halves (one on the duo helper), or here
    fn rows<F: Fn((usize, &mut [f64])) + Sync + Send>(
        data: &mut [f64],
        row: usize,
        h: usize,
        par: bool,
        split: bool,
        f: F,
    ) {
        use rayon::prelude::*;
        let data = &mut data[..row * h];
        if par {
            data.par_chunks_mut(row).enumerate().for_each(f);
        } else if split {
            crate::duo::split(data, row, |first, half| {
                half.chunks_mut(row).enumerate().for_each(|(i, r)| f((first + i, r)))
            });
        } else {
            data.chunks_mut(row).enumerate().for_each(f);
        }
    }
    if need_grad {
        if grads.len() < 4 * w * h {
            grads.resize(4 * w * h, 0.0);
        }
        rows(&mut grads, 4 * w, h, par, split, grad_row);
    }
    // One row at a time, one feature at a time (a tight loop per feature, written
    // strided into the interleaved row); the arithmetic of each value is that of the
    // formulas in the module header, so every feature is bit-for-bit the same whatever
    // else is in the set.
    let row_fn = |(y, row): (usize, &mut [f64])| {
        let fy = region.y as usize + y;
        let rgb = &frame.rgb[(fy * frame.width as usize + region.x as usize) * 3..][..w * 3];
        let g = if need_grad { &grads[y * 4 * w..(y + 1) * 4 * w] } else { &[][..] };
        let grad: [&[f64]; 4] =
            if need_grad { [&g[..w], &g[w..2 * w], &g[2 * w..3 * w], &g[3 * w..]] } else { [&[]; 4] };
        for (k, feat) in feats.iter().enumerate() {
            let col = &mut row[k..];
            #[inline(always)]
            fn put(col: &mut [f64], w: usize, d: usize, f: impl Fn(usize) -> f64) {
                if w == 0 {
                    return;
                }
                let col = &mut col[..(w - 1) * d + 1];
                for x in 0..w {
                    col[x * d] = f(x);
                }
            }
            match feat {
                Feature::R | Feature::G | Feature::B => {
                    let c = *feat as usize;
                    put(col, w, d, |x| rgb[3 * x + c] as f64)
                }
                Feature::X => put(col, w, d, |x| x as f64),
                Feature::Y => put(col, w, d, |_| (y as i32 + region.y - y0) as f64),
                Feature::Ix => put(col, w, d, |x| grad[0][x]),
                Feature::Iy => put(col, w, d, |x| grad[1][x]),
                Feature::Ixx => put(col, w, d, |x| grad[2][x]),
                Feature::Iyy => put(col, w, d, |x| grad[3][x]),
                Feature::Mag => put(col, w, d, |x| {
                    let (ix, iy) = (grad[0][x], grad[1][x]);
                    (ix * ix + iy * iy).sqrt()
                }),
                Feature::Dir => put(col, w, d, |x| atan2_first_quadrant(grad[1][x].abs(), grad[0][x].abs())),
            }
        }
    };
    rows(&mut out.data, w * d, h, par, split, row_fn);
    BUFS.with(|b| *b.borrow_mut() = (inten, grads));
}

/// Asks the memory system for every cache line of the region's pixels (and a one-pixel
/// border) before they are read: a new frame is usually not in cache, and the loads of
/// one row after another would otherwise wait for memory one row at a time.
#[inline]
fn prefetch_region(frame: &Frame, region: IRect) {
    #[cfg(target_arch = "x86_64")]
    {
        let fw = frame.width as usize;
        let x0 = (region.x - 1).max(0) as usize;
        let x1 = ((region.x + region.w + 1) as usize).min(fw);
        let y0 = (region.y - 1).max(0) as usize;
        let y1 = ((region.y + region.h + 1) as usize).min(frame.height as usize);
        for y in y0..y1 {
            let row = &frame.rgb[(y * fw + x0) * 3..(y * fw + x1) * 3];
            for i in (0..row.len()).step_by(64).chain(std::iter::once(row.len().saturating_sub(1))) {
                // SAFETY: prefetching has no observable effect; the address is in bounds
                unsafe {
                    std::arch::x86_64::_mm_prefetch(row.as_ptr().add(i) as *const i8, std::arch::x86_64::_MM_HINT_T0)
                };
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (frame, region);
}

/// `atan2(y, x)` for `y, x >= 0`, in `[0, pi/2]`: Cephes' rational approximation of
/// `atan` (as in Go's `math.Atan`), about 4x faster than libm's general `atan2` and
/// within 2 ulp of it (tested). `atan2(0, 0) = 0`.
#[inline]
pub fn atan2_first_quadrant(y: f64, x: f64) -> f64 {
    const P: [f64; 5] = [
        -8.750_608_600_031_904e-1,
        -1.615_753_718_733_365_2e1,
        -7.500_855_792_314_705e1,
        -1.228_866_684_490_136_1e2,
        -6.485_021_904_942_025e1,
    ];
    const Q: [f64; 5] = [
        2.485_846_490_142_306_2e1,
        1.650_270_098_316_988_5e2,
        4.328_810_604_912_902_7e2,
        4.853_903_996_359_137e2,
        1.945_506_571_482_614e2,
    ];
    const MOREBITS: f64 = 6.123_233_995_736_766e-17;
    const TAN3PIO8: f64 = 2.414_213_562_373_095;
    #[inline(always)]
    fn xatan(x: f64) -> f64 {
        let z = x * x;
        let z = z * ((((P[0] * z + P[1]) * z + P[2]) * z + P[3]) * z + P[4])
            / (((((z + Q[0]) * z + Q[1]) * z + Q[2]) * z + Q[3]) * z + Q[4]);
        x * z + x
    }
    if y == 0.0 {
        return 0.0;
    }
    let t = y / x; // +inf when x = 0
    if t <= 0.66 {
        xatan(t)
    } else if t > TAN3PIO8 {
        std::f64::consts::FRAC_PI_2 - xatan(x / y) + MOREBITS
    } else {
        std::f64::consts::FRAC_PI_4 + xatan((y - x) / (y + x)) + 0.5 * MOREBITS
    }
}

/// Regions whose feature work (pixels x (features + gradient cost)) reaches this are
/// processed by rows on all threads (rayon); below it a fork-join costs more than it
/// saves. Tracker frames are split in two bands by the engine instead (`engine::bands`).
pub const PAR_WORK: usize = 1_000_000;
/// Work from which [`compute_features_with`] may split a region in two halves.
pub const SPLIT_WORK: usize = 60_000;

pub fn compute_features(frame: &Frame, region: IRect, set: FeatureSet) -> FeatureStack {
    let mut out = FeatureStack { set, region, d: 0, data: Vec::new() };
    compute_features_into(frame, region, set, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_and_print_round_trip() {
        let s = FeatureSet::parse("R,G,B,X,Y,Ix,Iy").unwrap();
        assert_eq!(s.to_string(), "R,G,B,X,Y,Ix,Iy");
        assert_eq!(s.bit_string(), "11111110000");
        assert_eq!(FeatureSet::parse(&s.bit_string()).unwrap(), s);
        assert_eq!(FeatureSet::parse("all").unwrap().len(), 11);
        assert_eq!(FeatureSet::parse("dir,mag").unwrap().to_string(), "Mag,Dir");
        assert!(FeatureSet::parse("R,Q").unwrap_err().to_string().contains("'Q'"));
        assert!(FeatureSet::parse("00000000000").is_err());
    }

    #[test]
    fn fast_atan2_matches_libm() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut worst = 0.0f64;
        let mut check = |y: f64, x: f64| {
            let (a, b) = (atan2_first_quadrant(y, x), y.atan2(x));
            let ulp = (b.abs() * f64::EPSILON).max(f64::MIN_POSITIVE);
            worst = worst.max((a - b).abs() / ulp);
            assert!((a - b).abs() <= 2.0 * ulp, "atan2({y}, {x}) = {a}, libm {b}");
        };
        for _ in 0..200_000 {
            let (y, x): (f64, f64) = (rng.gen_range(0.0..300.0), rng.gen_range(0.0..300.0));
            check(y, x);
            check(y * 1e-6, x);
            check(y, x * 1e-6);
        }
        for (y, x) in
            [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0), (0.66, 1.0), (2.414_213_562_373_095, 1.0), (0.125, 0.125)]
        {
            check(y, x);
        }
        eprintln!("fast atan2: worst error {worst:.2} ulp of libm");
        assert!(worst <= 2.0, "{worst}");
    }

    #[test]
    fn sub_indices() {
        let sup = FeatureSet::parse("R,B,X,Ix,Dir").unwrap();
        let sub = FeatureSet::parse("B,Ix").unwrap();
        assert_eq!(sub.indices_in(sup), vec![1, 3]);
    }

    #[test]
    fn sobel_on_a_ramp() {
        // I increases by 1 per column (R=G=B=x): Ix = 1, Iy = 0, second derivatives 0.
        let (w, h) = (8u32, 6u32);
        let mut rgb = Vec::new();
        for _y in 0..h {
            for x in 0..w {
                rgb.extend_from_slice(&[x as u8 * 10; 3]);
            }
        }
        let f = Frame::new(w, h, rgb);
        let st = compute_features(&f, IRect::new(2, 1, 4, 4), FeatureSet::all());
        let p = st.pixel(1, 1);
        assert!((p[Feature::Ix.index()] - 10.0).abs() < 1e-9);
        assert!(p[Feature::Iy.index()].abs() < 1e-9);
        assert!(p[Feature::Ixx.index()].abs() < 1e-9);
        assert!((p[Feature::Mag.index()] - 10.0).abs() < 1e-9);
        assert!(p[Feature::Dir.index()].abs() < 1e-9);
        assert_eq!(p[Feature::X.index()], 1.0);
        assert_eq!(p[Feature::R.index()], 30.0);
    }
}
