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
use crate::rgbd::SensorCalib;

/// Upper bound on the number of values per pixel of one descriptor's feature images:
/// the 22 features of the catalogue and the hidden validity channel ([`Feature::Valid`]),
/// with one to spare.
pub const MAX_FEATURES: usize = 24;

/// The colour features (the first [`COLOUR_FEATURES`] of [`Feature::ALL`]): what a
/// colour-only sequence offers, and the optimiser's chromosome on one.
pub const COLOUR_FEATURES: usize = 11;

/// Fewest valid depth pixels a window needs for a covariance of a depth descriptor; a
/// window with fewer is described by the regularisation alone (`C = 1e-6 I`, means 0),
/// as far from any real model as a window can be, never NaN.
pub const MIN_VALID: f64 = 2.0;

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
    Z,
    Zx,
    Zy,
    Zxx,
    Zyy,
    GradZ,
    Xw,
    Yw,
    Zw,
    Nx,
    Ny,
    /// Hidden: 1 where the pixel's depth features are defined, 0 at a hole. Never in a
    /// user's descriptor; the stored feature images of a descriptor with depth features
    /// end with it ([`FeatureSet::stored`]), so its first-order window sum is the count
    /// of valid pixels.
    Valid,
}

impl Feature {
    /// The catalogue, in canonical order (bit `i` of a [`FeatureSet`] is `ALL[i]`).
    pub const ALL: [Feature; 22] = [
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
        Feature::Z,
        Feature::Zx,
        Feature::Zy,
        Feature::Zxx,
        Feature::Zyy,
        Feature::GradZ,
        Feature::Xw,
        Feature::Yw,
        Feature::Zw,
        Feature::Nx,
        Feature::Ny,
    ];

    /// [`Self::ALL`] and the hidden validity channel (the order of stored images).
    pub const STORED: [Feature; 23] = {
        let mut v = [Feature::Valid; 23];
        let mut i = 0;
        while i < 22 {
            v[i] = Feature::ALL[i];
            i += 1;
        }
        v
    };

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
            Feature::Z => "Z",
            Feature::Zx => "Zx",
            Feature::Zy => "Zy",
            Feature::Zxx => "Zxx",
            Feature::Zyy => "Zyy",
            Feature::GradZ => "GradZ",
            Feature::Xw => "Xw",
            Feature::Yw => "Yw",
            Feature::Zw => "Zw",
            Feature::Nx => "Nx",
            Feature::Ny => "Ny",
            Feature::Valid => "Valid",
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
            Feature::Z => "depth, metres (RGB-D)",
            Feature::Zx => "Sobel first derivative of depth along x, metres per pixel",
            Feature::Zy => "Sobel first derivative of depth along y, metres per pixel",
            Feature::Zxx => "Sobel second derivative of depth along x",
            Feature::Zyy => "Sobel second derivative of depth along y",
            Feature::GradZ => "depth gradient magnitude sqrt(Zx^2+Zy^2)",
            Feature::Xw => "world x of the back-projected pixel, metres",
            Feature::Yw => "world y of the back-projected pixel, metres",
            Feature::Zw => "world z of the back-projected pixel, metres",
            Feature::Nx => "surface normal, sensor x component (from the depth gradient)",
            Feature::Ny => "surface normal, sensor y component (from the depth gradient)",
            Feature::Valid => "1 where the depth features are defined (hidden)",
        }
    }

    /// Position in the catalogue (its bit in a [`FeatureSet`]).
    pub fn index(self) -> usize {
        self as usize
    }

    /// Whether this feature is computed from the depth plane (needs an RGB-D frame).
    pub fn is_depth(self) -> bool {
        self.index() >= COLOUR_FEATURES
    }

    /// Whether computing this feature needs the Sobel derivatives of depth (and so all
    /// nine depth pixels around it valid).
    pub fn needs_depth_gradient(self) -> bool {
        matches!(
            self,
            Feature::Zx | Feature::Zy | Feature::Zxx | Feature::Zyy | Feature::GradZ | Feature::Nx | Feature::Ny
        )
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

    /// The 11 colour features (`--features all`: what every sequence offers).
    pub fn all() -> FeatureSet {
        FeatureSet((1u32 << COLOUR_FEATURES) - 1)
    }

    /// The whole catalogue, colour and depth (`--features rgbd`; an RGB-D sequence).
    pub fn full() -> FeatureSet {
        FeatureSet((1u32 << Feature::ALL.len()) - 1)
    }

    /// The first `n` features of the catalogue (11: colour, 22: all).
    pub fn first(n: usize) -> FeatureSet {
        FeatureSet(((1u64 << n.min(Feature::ALL.len())) - 1) as u32)
    }

    /// Number of features in the catalogue, colour and depth.
    pub fn catalogue_len() -> usize {
        Feature::ALL.len()
    }

    /// Whether any feature of the set is a depth feature (it needs an RGB-D sequence,
    /// and its windows are over their valid depth pixels only).
    pub fn has_depth(self) -> bool {
        self.0 & !((1u32 << COLOUR_FEATURES) - 1) & !(1u32 << Feature::Valid.index()) != 0
    }

    /// Whether the set holds the hidden validity channel.
    pub fn has_valid(self) -> bool {
        self.0 & (1u32 << Feature::Valid.index()) != 0
    }

    /// The set of feature images stored for `self`: with depth features, the hidden
    /// validity channel appended ([`Feature::Valid`]); otherwise `self` (colour-only
    /// descriptors store and compute exactly what they always did).
    pub fn stored(self) -> FeatureSet {
        if self.has_depth() {
            FeatureSet(self.0 | (1u32 << Feature::Valid.index()))
        } else {
            self
        }
    }

    /// `self` without the hidden validity channel.
    pub fn visible(self) -> FeatureSet {
        FeatureSet(self.0 & !(1u32 << Feature::Valid.index()))
    }

    /// A usage error when the set has depth features and the input has no depth
    /// (`what` names the input in the message).
    pub fn check_input(self, has_depth: bool, what: &str) -> Result<()> {
        if self.has_depth() && !has_depth {
            let depth: Vec<&str> = self.features().iter().filter(|f| f.is_depth()).map(|f| f.name()).collect();
            return Err(Error::input(format!(
                "depth features {} need an RGB-D sequence (rgb/, depth/, calib.json), but {what} has no depth",
                depth.join(",")
            )));
        }
        Ok(())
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
        Feature::STORED.iter().copied().filter(|&f| self.contains(f)).collect()
    }

    /// Positions of `self`'s features inside the ordered feature list of `sup`
    /// (which must contain them): the rows/columns of the principal sub-matrix.
    pub fn indices_in(self, sup: FeatureSet) -> Vec<usize> {
        assert!(self.is_subset_of(sup), "{self} is not a subset of {sup}");
        sup.features().iter().enumerate().filter(|(_, f)| self.contains(**f)).map(|(i, _)| i).collect()
    }

    /// Bit string in catalogue order, e.g. `11111000000` for R,G,B,X,Y: 11 bits for a
    /// colour-only set (as always), 22 with a depth feature.
    pub fn bit_string(self) -> String {
        self.bit_string_len(if self.has_depth() { Feature::ALL.len() } else { COLOUR_FEATURES })
    }

    /// The first `n` bits of the bit string (a chromosome of `n` genes).
    pub fn bit_string_len(self, n: usize) -> String {
        (0..n).map(|i| if self.0 & (1 << i) != 0 { '1' } else { '0' }).collect()
    }

    /// Parses `R,G,B,X,Y`, a bit string (`11111000000`: 11 or 22 bits), `all` (the 11
    /// colour features) or `rgbd` (all 22).
    pub fn parse(s: &str) -> Result<FeatureSet> {
        let t = s.trim();
        if t.eq_ignore_ascii_case("all") {
            return Ok(FeatureSet::all());
        }
        if t.eq_ignore_ascii_case("rgbd") {
            return Ok(FeatureSet::full());
        }
        let n = t.len();
        if (n == COLOUR_FEATURES || n == Feature::ALL.len()) && t.chars().all(|c| c == '0' || c == '1') {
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
    // a descriptor with depth features stores the validity channel after them
    let set = set.stored();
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
        sobel_row(&inten[y * gw..][..gw], &inten[(y + 1) * gw..][..gw], &inten[(y + 2) * gw..][..gw], w, out)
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
                // depth features and the validity channel: `DepthRows::row`
                _ => {}
            }
        }
    };
    if !set.has_valid() {
        rows(&mut out.data, w * d, h, par, split, row_fn);
        BUFS.with(|b| *b.borrow_mut() = (inten, grads));
        return;
    }
    // Depth: the colour features as above, then the depth ones and the validity channel
    // of each row, and every value of a pixel whose depth features are undefined set to
    // 0 (so sums run over the valid pixels only; the validity channel counts them).
    let dep = DepthRows::new(frame, region, &feats);
    let row_fn = |(y, row): (usize, &mut [f64])| {
        row_fn((y, &mut *row));
        dep.row(y, &feats, row);
    };
    rows(&mut out.data, w * d, h, par, split, row_fn);
    BUFS.with(|b| *b.borrow_mut() = (inten, grads));
}

/// The depth images of one region (see the depth features of [`Feature`]): depth in
/// metres with a one-pixel border (read from the frame, clamped at its edges; 0 at a
/// hole), its Sobel responses as those of intensity, and each pixel's validity: its
/// depth measured and, when a feature needs the depth gradient, all nine depth pixels
/// around it measured (a derivative across a hole would treat the hole as a distance).
/// A frame without depth has every pixel invalid.
struct DepthRows<'a> {
    frame: &'a Frame,
    region: IRect,
    /// depth with border, `(w + 2) x (h + 2)`
    z: Vec<f64>,
    /// Zx, Zy, Zxx, Zyy per row (`4 w` values a row), when needed
    grads: Vec<f64>,
    valid: Vec<bool>,
}

impl<'a> DepthRows<'a> {
    fn new(frame: &'a Frame, region: IRect, feats: &[Feature]) -> DepthRows<'a> {
        let (w, h) = (region.w as usize, region.h as usize);
        let (gw, gh) = (w + 2, h + 2);
        let need_grad = feats.iter().any(|f| f.needs_depth_gradient());
        let mut z = vec![0.0; gw * gh];
        let mut ok = vec![false; gw * gh];
        if let Some(dp) = &frame.depth {
            for yy in 0..gh {
                for xx in 0..gw {
                    if let Some(v) = dp.metres(region.x + xx as i32 - 1, region.y + yy as i32 - 1) {
                        z[yy * gw + xx] = v;
                        ok[yy * gw + xx] = true;
                    }
                }
            }
        }
        let mut valid = vec![false; w * h];
        for y in 0..h {
            for x in 0..w {
                valid[y * w + x] = if need_grad {
                    (0..3).all(|j| ok[(y + j) * gw + x..][..3].iter().all(|&b| b))
                } else {
                    ok[(y + 1) * gw + x + 1]
                };
            }
        }
        let mut grads = Vec::new();
        if need_grad {
            grads.resize(4 * w * h, 0.0);
            for (y, out) in grads.chunks_mut(4 * w).enumerate() {
                sobel_row(&z[y * gw..][..gw], &z[(y + 1) * gw..][..gw], &z[(y + 2) * gw..][..gw], w, out);
            }
        }
        DepthRows { frame, region, z, grads, valid }
    }

    /// Writes the depth features and the validity channel of row `y` into `row` (the
    /// interleaved row of `feats`) and zeroes the invalid pixels.
    fn row(&self, y: usize, feats: &[Feature], row: &mut [f64]) {
        let (w, d) = (self.region.w as usize, feats.len());
        let gw = w + 2;
        let zrow = &self.z[(y + 1) * gw + 1..][..w];
        let g = if self.grads.is_empty() { &[][..] } else { &self.grads[y * 4 * w..(y + 1) * 4 * w] };
        let dp = self.frame.depth.as_deref();
        let v = (self.region.y as usize + y) as f64;
        for x in 0..w {
            let px = &mut row[x * d..(x + 1) * d];
            if !self.valid[y * w + x] {
                px.iter_mut().for_each(|p| *p = 0.0);
                continue;
            }
            // valid implies a depth plane
            let Some(dp) = dp else { continue };
            let z = zrow[x];
            let (su, sv) = dp.sensor_pixel((self.region.x as usize + x) as f64, v);
            let grad = |k: usize| g[k * w + x];
            let mut world = None;
            for (k, f) in feats.iter().enumerate() {
                let value = match f {
                    Feature::Z => z,
                    Feature::Zx => grad(0),
                    Feature::Zy => grad(1),
                    Feature::Zxx => grad(2),
                    Feature::Zyy => grad(3),
                    Feature::GradZ => (grad(0) * grad(0) + grad(1) * grad(1)).sqrt(),
                    Feature::Xw | Feature::Yw | Feature::Zw => {
                        let p = *world.get_or_insert_with(|| dp.calib.back_project(su, sv, z));
                        p[*f as usize - Feature::Xw as usize]
                    }
                    Feature::Nx | Feature::Ny => {
                        let n = surface_normal(&dp.calib, dp.map, su, sv, z, grad(0), grad(1));
                        n[*f as usize - Feature::Nx as usize]
                    }
                    Feature::Valid => 1.0,
                    _ => continue,
                };
                px[k] = value;
            }
        }
    }
}

/// One row of 3x3 Sobel responses (`Ix, Iy, Ixx, Iyy`, `w` values each, into `out`)
/// from three bordered rows: the formulas of the module header.
#[inline(always)]
fn sobel_row(r0: &[f64], r1: &[f64], r2: &[f64], w: usize, out: &mut [f64]) {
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
}

/// Unit surface normal (sensor coordinates, facing the sensor: `n_z <= 0`) at sensor
/// pixel `(u, v)` of depth `z`, from the depth derivatives `zx`, `zy` per plane pixel
/// (`map` turns them into per sensor pixel): the cross product of the tangents
/// `dP/du`, `dP/dv` of `P(u, v) = z K^-1 [u v 1]^T`.
pub fn surface_normal(calib: &SensorCalib, map: [f64; 4], u: f64, v: f64, z: f64, zx: f64, zy: f64) -> [f64; 3] {
    let k = &calib.intrinsics;
    let (zu, zv) = (zx / map[0], zy / map[2]);
    let (a, b) = ((u - k.cx) / k.fx, (v - k.cy) / k.fy);
    let tu = [z / k.fx + zu * a, zu * b, zu];
    let tv = [zv * a, z / k.fy + zv * b, zv];
    let n = [tu[1] * tv[2] - tu[2] * tv[1], tu[2] * tv[0] - tu[0] * tv[2], tu[0] * tv[1] - tu[1] * tv[0]];
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    let s = if n[2] > 0.0 { -1.0 / len } else { 1.0 / len };
    if !(len > 0.0) {
        return [0.0, 0.0, -1.0];
    }
    [n[0] * s, n[1] * s, n[2] * s]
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
