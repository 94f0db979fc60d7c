//! The image layer: [`Frame`] (RGB8, and on an RGB-D sequence its registered
//! [`DepthPlane`]), area resampling and box-filter downscaling (the
//! improved tracker's working resolution), and per-pixel prefix sums ([`PixelSums`],
//! [`GreyMap`]) from which window sums and cell means are read in O(1). Nothing here
//! knows about features or tracking; the feature images are built from a [`Frame`] in
//! [`crate::features`].

use std::sync::Arc;

use crate::geometry::IRect;
use crate::rgbd::SensorCalib;

/// An RGB frame, 8 bits per channel, interleaved, row-major; on an RGB-D sequence also
/// its depth plane (registered: the same pixel grid). Colour-only frames carry `None`.
#[derive(Clone, Debug)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
    pub depth: Option<Arc<DepthPlane>>,
}

/// A frame's depth: raw 16-bit readings (`calib.depth_scale` metres per unit, 0 = hole)
/// on the frame's pixel grid, the sensor's calibration, and where each pixel lies on the
/// sensor's own grid (a working frame resampled from the sensor's image keeps
/// back-projecting through the sensor's intrinsics): pixel `(x, y)` is sensor pixel
/// `(map[0] x + map[1], map[2] y + map[3])`.
#[derive(Clone, Debug)]
pub struct DepthPlane {
    pub width: u32,
    pub height: u32,
    pub raw: Vec<u16>,
    pub calib: Arc<SensorCalib>,
    pub map: [f64; 4],
}

impl DepthPlane {
    /// A plane on the sensor's own grid.
    pub fn new(width: u32, height: u32, raw: Vec<u16>, calib: Arc<SensorCalib>) -> DepthPlane {
        assert_eq!(raw.len(), width as usize * height as usize);
        DepthPlane { width, height, raw, calib, map: [1.0, 0.0, 1.0, 0.0] }
    }

    /// Depth in metres at `(x, y)` (clamped to the plane), `None` at a hole or outside
    /// the sensor's range.
    #[inline]
    pub fn metres(&self, x: i32, y: i32) -> Option<f64> {
        let xc = x.clamp(0, self.width as i32 - 1) as usize;
        let yc = y.clamp(0, self.height as i32 - 1) as usize;
        self.calib.metres(self.raw[yc * self.width as usize + xc])
    }

    /// The sensor pixel of plane pixel `(x, y)`.
    #[inline]
    pub fn sensor_pixel(&self, x: f64, y: f64) -> (f64, f64) {
        (self.map[0] * x + self.map[1], self.map[2] * y + self.map[3])
    }

    /// A `w x h` plane whose pixel `(i, j)` takes the nearest reading to source point
    /// `(ax i + bx, ay j + by)` (clamped): nearest, so a hole stays a hole and no depth is
    /// averaged across an object's edge.
    fn sampled(&self, w: usize, h: usize, [ax, bx, ay, by]: [f64; 4]) -> DepthPlane {
        let (sw, sh) = (self.width as usize, self.height as usize);
        let near = |a: f64, b: f64, i: usize, len: usize| ((a * i as f64 + b).round().max(0.0) as usize).min(len - 1);
        let xs: Vec<usize> = (0..w).map(|i| near(ax, bx, i, sw)).collect();
        let mut raw = Vec::with_capacity(w * h);
        for j in 0..h {
            let row = &self.raw[near(ay, by, j, sh) * sw..][..sw];
            raw.extend(xs.iter().map(|&x| row[x]));
        }
        let m = self.map;
        let map = [m[0] * ax, m[0] * bx + m[1], m[2] * ay, m[2] * by + m[3]];
        DepthPlane { width: w as u32, height: h as u32, raw, calib: self.calib.clone(), map }
    }
}

impl Frame {
    pub fn new(width: u32, height: u32, rgb: Vec<u8>) -> Frame {
        assert_eq!(rgb.len(), width as usize * height as usize * 3);
        Frame { width, height, rgb, depth: None }
    }

    /// The frame with a depth plane of its size (the caller checks the size and names
    /// the file: see `sequence::load_rgbd`).
    pub fn with_depth(mut self, depth: DepthPlane) -> Frame {
        assert_eq!((depth.width, depth.height), (self.width, self.height));
        self.depth = Some(Arc::new(depth));
        self
    }

    /// `self` with the depth of `src` sampled onto its grid: its pixel `(i, j)` is the
    /// point `(a i + b, c j + d)` of `src` (`[a, b, c, d]`); nothing for colour frames.
    fn depth_from(mut self, src: &Frame, affine: [f64; 4]) -> Frame {
        if let Some(d) = &src.depth {
            self.depth = Some(Arc::new(d.sampled(self.width as usize, self.height as usize, affine)));
        }
        self
    }

    #[inline]
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    pub fn bounds(&self) -> IRect {
        IRect::new(0, 0, self.width as i32, self.height as i32)
    }

    #[inline]
    pub fn intensity(&self, x: i32, y: i32) -> f64 {
        let xc = x.clamp(0, self.width as i32 - 1) as u32;
        let yc = y.clamp(0, self.height as i32 - 1) as u32;
        let [r, g, b] = self.pixel(xc, yc);
        0.299 * r as f64 + 0.587 * g as f64 + 0.114 * b as f64
    }
}

/// Box-filter downscale by an integer factor `k` (the last partial row/column dropped).
/// Row by row: the `k` source rows are summed into a row of u32 (a vectorisable loop),
/// then each output pixel's `k` neighbouring sums; rounding `(sum + n/2) / n` per
/// channel. With `two_threads`, a large frame's output rows in two halves at once
/// ([`crate::duo::split`]; each output row is computed the same way wherever it is).
pub fn downscale_with(frame: &Frame, k: u32, two_threads: bool) -> Frame {
    if k <= 1 {
        return frame.clone();
    }
    let (fw, fh) = (frame.width as usize, frame.height as usize);
    let k = k as usize;
    let (w, h) = ((fw / k).max(1), (fh / k).max(1));
    let n = (k * k) as u32;
    let mut rgb = vec![0u8; w * h * 3];
    // x / n by a multiply and shift (a division per channel would dominate the loop):
    // with m = ceil(2^32 / n), floor(x m / 2^32) = floor(x / n) for x < 2^32 / n, and
    // x <= 255 n + n / 2 here, so for n < 4096
    let m = (1u64 << 32).div_ceil(n as u64);
    let div = |x: u32| if n < 4096 { ((x as u64 * m) >> 32) as u8 } else { (x / n) as u8 };
    let rows = |first: usize, part: &mut [u8]| {
        let mut acc = vec![0u32; fw * 3];
        for (i, out) in part.chunks_exact_mut(w * 3).enumerate() {
            let y = first + i;
            acc.iter_mut().for_each(|a| *a = 0);
            for yy in 0..k {
                let sy = (y * k + yy).min(fh - 1);
                let row = &frame.rgb[sy * fw * 3..(sy + 1) * fw * 3];
                for (a, &v) in acc.iter_mut().zip(row) {
                    *a += v as u32;
                }
            }
            let put = |o: &mut [u8], px: [u32; 3]| {
                for c in 0..3 {
                    o[c] = div(px[c] + n / 2);
                }
            };
            if w * k <= fw {
                for (o, blk) in out.chunks_exact_mut(3).zip(acc[..w * k * 3].chunks_exact(3 * k)) {
                    let mut px = [0u32; 3];
                    for p in blk.chunks_exact(3) {
                        px[0] += p[0];
                        px[1] += p[1];
                        px[2] += p[2];
                    }
                    put(o, px);
                }
            } else {
                // a frame narrower than k: its last column repeats
                for (x, o) in out.chunks_exact_mut(3).enumerate() {
                    let mut px = [0u32; 3];
                    for sx in (x * k..(x + 1) * k).map(|c| c.min(fw - 1)) {
                        px[0] += acc[sx * 3];
                        px[1] += acc[sx * 3 + 1];
                        px[2] += acc[sx * 3 + 2];
                    }
                    put(o, px);
                }
            }
        }
    };
    if two_threads && fw * fh >= SPLIT_PIXELS && h >= 2 {
        crate::duo::split(&mut rgb, w * 3, rows);
    } else {
        rows(0, &mut rgb);
    }
    let (kf, c) = (k as f64, 0.5 * (k as f64 - 1.0));
    Frame::new(w as u32, h as u32, rgb).depth_from(frame, [kf, c, kf, c])
}

/// Source pixels from which [`downscale_with`] may use two threads.
const SPLIT_PIXELS: usize = 40_000;

/// Area resampling down by a real factor `s` >= 1 (OpenCV's INTER_AREA): output pixel
/// (x, y) is the mean of the source over [x s, (x+1) s) x [y s, (y+1) s), partial
/// source pixels weighted by their overlap; the output is `floor(W / s)` x
/// `floor(H / s)` (at least 1 x 1). An integer `s` is [`downscale_with`] (the exact box
/// filter); 1 is the frame itself. Rows are computed the same way on either thread.
pub fn resample_with(frame: &Frame, s: f64, two_threads: bool) -> Frame {
    if !(s > 1.0) {
        return frame.clone();
    }
    if s.fract() == 0.0 && s <= u32::MAX as f64 {
        return downscale_with(frame, s as u32, two_threads);
    }
    let (fw, fh) = (frame.width as usize, frame.height as usize);
    let (w, h) = (((fw as f64 / s).floor() as usize).max(1), ((fh as f64 / s).floor() as usize).max(1));
    let taps = area_taps(w, fw, s);
    let row_taps = area_taps(h, fh, s);
    let mut rgb = vec![0u8; w * h * 3];
    let rows = |first: usize, part: &mut [u8]| {
        let mut acc = vec![0f32; fw * 3];
        for (i, out) in part.chunks_exact_mut(w * 3).enumerate() {
            acc.iter_mut().for_each(|a| *a = 0.0);
            let (y0, ws) = &row_taps[first + i];
            for (j, &wt) in ws.iter().enumerate() {
                let row = &frame.rgb[(y0 + j) * fw * 3..(y0 + j + 1) * fw * 3];
                for (a, &v) in acc.iter_mut().zip(row) {
                    *a += wt * v as f32;
                }
            }
            for (o, (x0, ws)) in out.chunks_exact_mut(3).zip(&taps) {
                let mut px = [0f32; 3];
                for (j, &wt) in ws.iter().enumerate() {
                    let a = &acc[(x0 + j) * 3..(x0 + j) * 3 + 3];
                    px[0] += wt * a[0];
                    px[1] += wt * a[1];
                    px[2] += wt * a[2];
                }
                for c in 0..3 {
                    o[c] = (px[c] + 0.5).clamp(0.0, 255.0) as u8;
                }
            }
        }
    };
    if two_threads && fw * fh >= SPLIT_PIXELS && h >= 2 {
        crate::duo::split(&mut rgb, w * 3, rows);
    } else {
        rows(0, &mut rgb);
    }
    let c = 0.5 * (s - 1.0);
    Frame::new(w as u32, h as u32, rgb).depth_from(frame, [s, c, s, c])
}

/// The part `region` of [`resample_with`]`(frame, s)`, computed alone: the same bytes as
/// cropping the whole resampled frame (each output pixel's taps and sums are the same,
/// in the same order), from only the source rows and columns the region covers. The
/// improved tracker's working frame is made this way over the region it searches, so a
/// large frame costs no more than its search region. `region` (in resampled
/// coordinates) is clipped to the resampled frame; the output is at least 1 x 1.
pub fn resample_region(frame: &Frame, s: f64, region: &IRect) -> Frame {
    let (fw, fh) = (frame.width as usize, frame.height as usize);
    let whole = if !(s > 1.0) {
        frame.bounds()
    } else {
        IRect::new(0, 0, ((fw as f64 / s).floor() as i32).max(1), ((fh as f64 / s).floor() as i32).max(1))
    };
    let mut r = region.intersect(&whole);
    if r.w < 1 || r.h < 1 {
        r = IRect::new(r.x.clamp(0, whole.w - 1), r.y.clamp(0, whole.h - 1), 1, 1);
    }
    let (x0, y0, w, h) = (r.x as usize, r.y as usize, r.w as usize, r.h as usize);
    let mut rgb = vec![0u8; w * h * 3];
    if !(s > 1.0) {
        for (j, out) in rgb.chunks_exact_mut(w * 3).enumerate() {
            let start = ((y0 + j) * fw + x0) * 3;
            out.copy_from_slice(&frame.rgb[start..start + w * 3]);
        }
    } else if s.fract() == 0.0 && s <= u32::MAX as f64 {
        // as downscale_with: exact integer sums, so the order of the adds does not matter
        let k = s as usize;
        let n = (k * k) as u32;
        let m = (1u64 << 32).div_ceil(n as u64);
        let div = |x: u32| if n < 4096 { ((x as u64 * m) >> 32) as u8 } else { (x / n) as u8 };
        for (j, out) in rgb.chunks_exact_mut(w * 3).enumerate() {
            let y = y0 + j;
            for (i, o) in out.chunks_exact_mut(3).enumerate() {
                let x = x0 + i;
                let mut px = [0u32; 3];
                for yy in 0..k {
                    let sy = (y * k + yy).min(fh - 1);
                    for sx in (x * k..(x + 1) * k).map(|c| c.min(fw - 1)) {
                        let p = &frame.rgb[(sy * fw + sx) * 3..(sy * fw + sx) * 3 + 3];
                        px[0] += p[0] as u32;
                        px[1] += p[1] as u32;
                        px[2] += p[2] as u32;
                    }
                }
                for c in 0..3 {
                    o[c] = div(px[c] + n / 2);
                }
            }
        }
    } else {
        let ws = whole.w as usize;
        let taps: Vec<(usize, Vec<f32>)> = area_taps(ws, fw, s).into_iter().skip(x0).take(w).collect();
        let row_taps: Vec<(usize, Vec<f32>)> =
            area_taps(whole.h as usize, fh, s).into_iter().skip(y0).take(h).collect();
        // the source columns the region's taps read
        let c0 = taps[0].0;
        let c1 = taps.iter().map(|(f, ws)| f + ws.len()).max().unwrap_or(c0 + 1);
        let mut acc = vec![0f32; (c1 - c0) * 3];
        for (out, (ry, rws)) in rgb.chunks_exact_mut(w * 3).zip(&row_taps) {
            acc.iter_mut().for_each(|a| *a = 0.0);
            for (j, &wt) in rws.iter().enumerate() {
                let row = &frame.rgb[((ry + j) * fw + c0) * 3..((ry + j) * fw + c1) * 3];
                for (a, &v) in acc.iter_mut().zip(row) {
                    *a += wt * v as f32;
                }
            }
            for (o, (tx, tws)) in out.chunks_exact_mut(3).zip(&taps) {
                let mut px = [0f32; 3];
                for (j, &wt) in tws.iter().enumerate() {
                    let a = &acc[(tx - c0 + j) * 3..(tx - c0 + j) * 3 + 3];
                    px[0] += wt * a[0];
                    px[1] += wt * a[1];
                    px[2] += wt * a[2];
                }
                for c in 0..3 {
                    o[c] = (px[c] + 0.5).clamp(0.0, 255.0) as u8;
                }
            }
        }
    }
    Frame::new(w as u32, h as u32, rgb)
}

/// Bilinear resampling of the part `region` of `frame` enlarged by `1 / s` (`s` <= 1:
/// the improved tracker's working frame for a small target, made only over the region
/// it searches, so a large frame costs no more than its search region). `region` is in
/// enlarged coordinates: output pixel (i, j) samples the source at
/// `((region.x + i + 0.5) s - 0.5, (region.y + j + 0.5) s - 0.5)`, clamped to the frame,
/// so pixel centres map onto pixel centres as in [`resample_with`]. The output is
/// `region.w x region.h` (at least 1 x 1).
pub fn enlarge_region(frame: &Frame, s: f64, region: &IRect) -> Frame {
    let (fw, fh) = (frame.width as usize, frame.height as usize);
    let (w, h) = (region.w.max(1) as usize, region.h.max(1) as usize);
    let tap = |o: i32, i: usize, len: usize| {
        let v = ((o as f64 + i as f64 + 0.5) * s - 0.5).clamp(0.0, (len - 1) as f64);
        let i0 = (v.floor() as usize).min(len - 1);
        let i1 = (i0 + 1).min(len - 1);
        (i0, i1, (v - i0 as f64) as f32)
    };
    let xs: Vec<(usize, usize, f32)> = (0..w).map(|i| tap(region.x, i, fw)).collect();
    let mut rgb = vec![0u8; w * h * 3];
    for (j, out) in rgb.chunks_exact_mut(w * 3).enumerate() {
        let (y0, y1, fy) = tap(region.y, j, fh);
        let (r0, r1) = (&frame.rgb[y0 * fw * 3..(y0 + 1) * fw * 3], &frame.rgb[y1 * fw * 3..(y1 + 1) * fw * 3]);
        for (o, &(x0, x1, fx)) in out.chunks_exact_mut(3).zip(&xs) {
            for c in 0..3 {
                let top = r0[x0 * 3 + c] as f32 * (1.0 - fx) + r0[x1 * 3 + c] as f32 * fx;
                let bot = r1[x0 * 3 + c] as f32 * (1.0 - fx) + r1[x1 * 3 + c] as f32 * fx;
                o[c] = (top * (1.0 - fy) + bot * fy + 0.5).clamp(0.0, 255.0) as u8;
            }
        }
    }
    let (bx, by) = ((region.x as f64 + 0.5) * s - 0.5, (region.y as f64 + 0.5) * s - 0.5);
    Frame::new(w as u32, h as u32, rgb).depth_from(frame, [s, bx, s, by])
}

/// Per output index 0..n: the first source index and the weights of the source
/// pixels [i s, (i+1) s) overlaps (summing to 1), clamped to the `len` source pixels.
fn area_taps(n: usize, len: usize, s: f64) -> Vec<(usize, Vec<f32>)> {
    (0..n)
        .map(|i| {
            let (a, b) = (i as f64 * s, ((i + 1) as f64 * s).min(len as f64));
            let first = (a.floor() as usize).min(len - 1);
            let last = ((b.ceil() as usize).max(first + 1)).min(len);
            let span = (b - a).max(1e-9);
            let ws = (first..last)
                .map(|c| (((c + 1) as f64).min(b) - (c as f64).max(a)).max(0.0) / span)
                .map(|v| v as f32)
                .collect();
            (first, ws)
        })
        .collect()
}

/// Prefix sums over a region of a value of each pixel's RGB: sums over rectangles in O(1)
/// (the colour likelihood's map and [`GreyMap`]).
pub struct PixelSums {
    region: IRect,
    /// row-major, `(w + 1) x (h + 1)`, zero first row and column
    sums: Vec<f64>,
}

impl PixelSums {
    /// The sums of `value(pixel)` over `region` (inside the frame).
    pub fn new(frame: &Frame, region: &IRect, value: impl Fn(&[u8]) -> f64) -> PixelSums {
        let (w, h) = (region.w as usize, region.h as usize);
        let w1 = w + 1;
        let fw = frame.width as usize;
        let px = |y: usize| {
            let row = (region.y as usize + y) * fw + region.x as usize;
            frame.rgb[row * 3..(row + w) * 3].chunks_exact(3)
        };
        // appended row by row (no zero-fill of the whole first); four rows at a time,
        // their running sums interleaved (four independent chains of additions instead
        // of one; each value is the same chain as row by row: the row's running sum,
        // added to the value above)
        let mut sums = Vec::with_capacity(w1 * (h + 1));
        sums.resize(w1, 0.0);
        let mut y = 0;
        // four rows' values, each row's first (its zero column) never written
        let mut rows = vec![0.0f64; if h >= 4 { 4 * w1 } else { 0 }];
        while y + 4 <= h {
            let mut acc = [0.0f64; 4];
            let (mut r0, mut r1, mut r2, mut r3) = (px(y), px(y + 1), px(y + 2), px(y + 3));
            let up = &sums[y * w1..(y + 1) * w1];
            for x in 0..w {
                let v = [
                    value(r0.next().unwrap()),
                    value(r1.next().unwrap()),
                    value(r2.next().unwrap()),
                    value(r3.next().unwrap()),
                ];
                for k in 0..4 {
                    acc[k] += v[k];
                }
                let s0 = up[x + 1] + acc[0];
                let s1 = s0 + acc[1];
                let s2 = s1 + acc[2];
                let s3 = s2 + acc[3];
                rows[x + 1] = s0;
                rows[w1 + x + 1] = s1;
                rows[2 * w1 + x + 1] = s2;
                rows[3 * w1 + x + 1] = s3;
            }
            sums.extend_from_slice(&rows);
            y += 4;
        }
        for y in y..h {
            let mut acc = 0.0;
            sums.push(0.0);
            for (x, p) in px(y).enumerate() {
                acc += value(p);
                let v = sums[y * w1 + x + 1] + acc;
                sums.push(v);
            }
        }
        PixelSums { region: *region, sums }
    }

    /// The region the sums cover (frame coordinates).
    #[inline]
    pub fn region(&self) -> &IRect {
        &self.region
    }

    /// Sum over `r` (frame coordinates, inside the region).
    #[inline]
    pub fn sum(&self, r: &IRect) -> f64 {
        let w1 = self.region.w as usize + 1;
        let (x0, y0) = ((r.x - self.region.x) as usize, (r.y - self.region.y) as usize);
        let (x1, y1) = (x0 + r.w as usize, y0 + r.h as usize);
        self.sums[y1 * w1 + x1] - self.sums[y0 * w1 + x1] - self.sums[y1 * w1 + x0] + self.sums[y0 * w1 + x0]
    }
}

/// Cells per side of a [`GreyMap`]'s cell grid (the improved tracker's template).
pub const TEMPLATE_GRID: usize = 8;
/// Cells of that grid.
pub const TEMPLATE_CELLS: usize = TEMPLATE_GRID * TEMPLATE_GRID;

/// Prefix sums of grey intensity (the mean of R, G, B) over a region: cell means in O(1).
/// The sums are of `R + G + B`, integers, so exact (below 2^53: any frame), and a
/// cell's mean is its sum divided by `3 x area` once. A map may be a view of a larger
/// one ([`GreyMap::view`]): the same cell means (the sums are exact), the same region.
#[derive(Clone)]
pub struct GreyMap {
    sums: std::sync::Arc<PixelSums>,
    /// the area cells are read in (inside the sums')
    region: IRect,
}

impl GreyMap {
    pub fn new(frame: &Frame, region: &IRect) -> GreyMap {
        GreyMap {
            sums: std::sync::Arc::new(PixelSums::new(frame, region, |p| {
                (p[0] as u32 + p[1] as u32 + p[2] as u32) as f64
            })),
            region: *region,
        }
    }

    /// This map limited to `region` (inside its own): cells outside it are not read, as
    /// with a map of `region` alone.
    pub fn view(&self, region: &IRect) -> GreyMap {
        assert!(self.region.contains_rect(region), "grey map view {region:?} outside {:?}", self.region);
        GreyMap { sums: self.sums.clone(), region: *region }
    }

    /// The area cells are read in.
    #[inline]
    pub fn region(&self) -> &IRect {
        &self.region
    }

    /// The window's grid of [`TEMPLATE_GRID`]^2 cell means (not normalised); `None`
    /// when a cell lies outside the map.
    #[inline]
    pub fn cell_means(&self, r: &IRect) -> Option<[f64; TEMPLATE_CELLS]> {
        let g = TEMPLATE_GRID as i32;
        if !self.region.contains_rect(r) || r.w < g || r.h < g {
            return None;
        }
        const G1: usize = TEMPLATE_GRID + 1;
        let xs: [i32; G1] = std::array::from_fn(|i| r.x + i as i32 * r.w / g);
        let ys: [i32; G1] = std::array::from_fn(|j| r.y + j as i32 * r.h / g);
        // the grid's corner sums, read once each (a cell's four corners are shared with
        // its neighbours'), then each cell's sum from its four
        let (reg, w1) = (&self.sums.region, self.sums.region.w as usize + 1);
        let mut c = [0.0; G1 * G1];
        for (j, y) in ys.iter().enumerate() {
            let row = &self.sums.sums[(y - reg.y) as usize * w1..];
            for (i, x) in xs.iter().enumerate() {
                c[j * G1 + i] = row[(x - reg.x) as usize];
            }
        }
        // 3 x a cell's area in f64 (exact: small integers), so the loop vectorises
        let wx: [f64; TEMPLATE_GRID] = std::array::from_fn(|i| 3.0 * (xs[i + 1] - xs[i]) as f64);
        let mut v = [0.0; TEMPLATE_CELLS];
        for j in 0..TEMPLATE_GRID {
            let hy = (ys[j + 1] - ys[j]) as f64;
            for i in 0..TEMPLATE_GRID {
                let sum = c[(j + 1) * G1 + i + 1] - c[j * G1 + i + 1] - c[(j + 1) * G1 + i] + c[j * G1 + i];
                v[j * TEMPLATE_GRID + i] = sum / (wx[i] * hy);
            }
        }
        Some(v)
    }

    /// The window's grid of [`TEMPLATE_GRID`]^2 cell means, row by row, centred and of
    /// unit norm; `None` when it is flat or a cell lies outside the map.
    pub fn cells(&self, r: &IRect) -> Option<[f64; TEMPLATE_CELLS]> {
        let mut v = self.cell_means(r)?;
        normalise(&mut v).then_some(v)
    }
}

/// Centres `v` and scales it to unit norm; false when it is flat.
pub fn normalise(v: &mut [f64]) -> bool {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    v.iter_mut().for_each(|x| *x -= m);
    let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    if !(n > 1e-9) {
        return false;
    }
    v.iter_mut().for_each(|x| *x /= n);
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn enlarged_regions_crop_at_scale_one_and_interpolate_a_ramp() {
        // scale 1: the region's pixels themselves
        let rgb: Vec<u8> = (0..30 * 20 * 3).map(|i| (i * 37 % 251) as u8).collect();
        let f = Frame::new(30, 20, rgb);
        let r = IRect::new(4, 3, 11, 7);
        let crop = enlarge_region(&f, 1.0, &r);
        assert_eq!((crop.width, crop.height), (11, 7));
        for (j, i) in [(0, 0), (3, 5), (6, 10)] {
            assert_eq!(crop.pixel(i, j), f.pixel(i + 4, j + 3));
        }
        // twice as large: a horizontal ramp 10 x (column) stays a ramp of half the slope
        let ramp: Vec<u8> = (0..20 * 4).flat_map(|i| [(10 * (i % 20)) as u8; 3]).collect();
        let f = Frame::new(20, 4, ramp);
        let e = enlarge_region(&f, 0.5, &IRect::new(6, 0, 20, 8));
        // output column i samples source x = (6 + i + 0.5) / 2 - 0.5
        for i in 0..20u32 {
            let x = (6.0 + i as f64 + 0.5) * 0.5 - 0.5;
            assert_eq!(e.pixel(i, 3)[0], (10.0 * x + 0.5) as u8, "column {i}");
        }
        // outside the frame: clamped to its edge
        let edge = enlarge_region(&f, 0.5, &IRect::new(-4, -4, 3, 3));
        assert_eq!(edge.pixel(0, 0), f.pixel(0, 0));
    }

    #[test]
    fn a_view_of_a_whole_frame_grey_map_reads_as_a_map_of_its_region() {
        let rgb: Vec<u8> = (0..60 * 50 * 3).map(|i| (i * 37 % 251) as u8).collect();
        let f = Frame::new(60, 50, rgb);
        let region = IRect::new(7, 5, 40, 33);
        let (whole, own) = (GreyMap::new(&f, &f.bounds()), GreyMap::new(&f, &region));
        let view = whole.view(&region);
        for r in [IRect::new(7, 5, 16, 16), IRect::new(20, 9, 27, 29), IRect::new(30, 20, 8, 8)] {
            assert_eq!(
                view.cell_means(&r).map(|c| c.map(f64::to_bits)),
                own.cell_means(&r).map(|c| c.map(f64::to_bits)),
                "{r:?}"
            );
            assert!(view.cell_means(&r).is_some());
        }
        // outside the region: nothing, as with the region's own map (the whole map has it)
        let out = IRect::new(40, 30, 16, 16);
        assert!(view.cell_means(&out).is_none() && own.cell_means(&out).is_none());
        assert!(whole.cell_means(&out).is_some());
    }

    #[test]
    fn downscale_averages_blocks() {
        let mut rgb = vec![0u8; 4 * 2 * 3];
        for (i, v) in rgb.iter_mut().enumerate() {
            *v = if (i / 3) % 4 < 2 { 100 } else { 200 };
        }
        let f = Frame::new(4, 2, rgb);
        let g = downscale_with(&f, 2, false);
        assert_eq!((g.width, g.height), (2, 1));
        assert_eq!(g.pixel(0, 0), [100, 100, 100]);
        assert_eq!(g.pixel(1, 0), [200, 200, 200]);
        assert_eq!(downscale_with(&f, 1, false).rgb, f.rgb);
    }

    #[test]
    fn pixel_sums_are_the_row_by_row_chain_bit_for_bit() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        // non-integer values (a likelihood's), so the order of additions shows
        let lik: Vec<f64> = (0..512).map(|_| rng.gen::<f64>()).collect();
        for (fw, fh, region) in [
            (40u32, 30u32, IRect::new(3, 2, 31, 23)),
            (9, 7, IRect::new(0, 0, 9, 7)),
            (12, 4, IRect::new(1, 0, 10, 4)),
            (8, 3, IRect::new(2, 1, 5, 2)),
            (20, 20, IRect::new(4, 4, 0, 0)),
        ] {
            let f = Frame::new(fw, fh, (0..fw * fh * 3).map(|_| rng.gen::<u8>()).collect());
            // an 8 x 8 x 8 RGB bin's value, as the colour likelihood reads one
            let bin = |p: &[u8]| ((p[0] as usize >> 5) << 6) | ((p[1] as usize >> 5) << 3) | (p[2] as usize >> 5);
            let value = |p: &[u8]| lik[bin(p)];
            let got = PixelSums::new(&f, &region, value);
            let (w, h) = (region.w as usize, region.h as usize);
            let mut want = vec![0.0f64; (w + 1) * (h + 1)];
            for y in 0..h {
                let mut acc = 0.0;
                for x in 0..w {
                    acc += value(&f.pixel(region.x as u32 + x as u32, region.y as u32 + y as u32));
                    want[(y + 1) * (w + 1) + x + 1] = want[y * (w + 1) + x + 1] + acc;
                }
            }
            assert_eq!(
                got.sums.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                want.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                "{region:?}"
            );
        }
    }

    #[test]
    fn downscale_equals_the_per_pixel_definition() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for (fw, fh, k) in [
            (37u32, 23u32, 2u32),
            (40, 30, 3),
            (5, 9, 4),
            (3, 2, 5),
            (64, 48, 1),
            (150, 70, 7),
            (600, 130, 65),
            (330, 250, 2),
        ] {
            let f = Frame::new(fw, fh, (0..fw * fh * 3).map(|_| rng.gen::<u8>()).collect());
            let g = downscale_with(&f, k, false);
            assert_eq!(downscale_with(&f, k, true).rgb, g.rgb);
            let (w, h) = ((fw / k).max(1), (fh / k).max(1));
            assert_eq!((g.width, g.height), (w, h));
            let n = k * k;
            for y in 0..h {
                for x in 0..w {
                    let mut acc = [0u32; 3];
                    for yy in 0..k {
                        for xx in 0..k {
                            let p = f.pixel((x * k + xx).min(fw - 1), (y * k + yy).min(fh - 1));
                            (0..3).for_each(|c| acc[c] += p[c] as u32);
                        }
                    }
                    assert_eq!(g.pixel(x, y), acc.map(|a| ((a + n / 2) / n) as u8), "{fw}x{fh}/{k} at {x},{y}");
                }
            }
        }
    }

    #[test]
    fn resampling_by_a_real_factor_is_the_area_mean() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for (fw, fh, s) in [(37u32, 23u32, 1.5f64), (40, 30, 1.3125), (64, 48, 2.5), (9, 7, 4.75), (330, 250, 1.0625)] {
            let f = Frame::new(fw, fh, (0..fw * fh * 3).map(|_| rng.gen::<u8>()).collect());
            let g = resample_with(&f, s, false);
            assert_eq!(resample_with(&f, s, true).rgb, g.rgb, "{fw}x{fh}/{s}: two threads differ");
            let (w, h) = ((fw as f64 / s).floor() as u32, (fh as f64 / s).floor() as u32);
            assert_eq!((g.width, g.height), (w, h));
            // the definition: the mean over [x s, (x+1) s) x [y s, (y+1) s), each source
            // pixel weighted by the area it shares with that square
            let overlap =
                |i: u32, c: u32| (((c + 1) as f64).min((i + 1) as f64 * s) - (c as f64).max(i as f64 * s)).max(0.0);
            for y in 0..h {
                for x in 0..w {
                    let mut acc = [0f64; 3];
                    for sy in 0..fh {
                        for sx in 0..fw {
                            let a = overlap(x, sx) * overlap(y, sy);
                            if a > 0.0 {
                                let p = f.pixel(sx, sy);
                                (0..3).for_each(|c| acc[c] += a * p[c] as f64);
                            }
                        }
                    }
                    let want = acc.map(|v| v / (s * s));
                    let got = g.pixel(x, y);
                    for c in 0..3 {
                        // f32 accumulation, rounded to u8: within half a grey level
                        assert!(
                            (got[c] as f64 - want[c]).abs() <= 0.5 + 1e-3,
                            "{fw}x{fh}/{s} at {x},{y}: {} vs {}",
                            got[c],
                            want[c]
                        );
                    }
                }
            }
        }
        // a region alone is the same bytes as the crop of the whole (real, whole and unit
        // factors; regions at the corners, inside, and past the edge, clipped)
        for (fw, fh, s) in [(37u32, 23u32, 1.5f64), (64, 48, 2.5), (50, 41, 3.0), (330, 250, 1.0625), (20, 20, 1.0)] {
            let f = Frame::new(fw, fh, (0..fw * fh * 3).map(|_| rng.gen::<u8>()).collect());
            let g = resample_with(&f, s, false);
            for r in [
                IRect::new(0, 0, 5, 4),
                IRect::new(3, 2, 7, 9),
                IRect::new(g.width as i32 - 6, g.height as i32 - 3, 6, 3),
                IRect::new(g.width as i32 - 4, -2, 10, 8),
                IRect::new(0, 0, g.width as i32, g.height as i32),
            ] {
                let c = resample_region(&f, s, &r);
                let rr = r.intersect(&g.bounds());
                assert_eq!((c.width as i32, c.height as i32), (rr.w, rr.h), "{fw}x{fh}/{s} {r:?}");
                for y in 0..rr.h {
                    for x in 0..rr.w {
                        let want = g.pixel((rr.x + x) as u32, (rr.y + y) as u32);
                        assert_eq!(c.pixel(x as u32, y as u32), want, "{fw}x{fh}/{s} {r:?} at {x},{y}");
                    }
                }
            }
        }
        // whole factors are the exact box filter, 1 (or less) the frame itself
        let f = Frame::new(40, 30, (0..40 * 30 * 3).map(|i| (i * 7 % 251) as u8).collect());
        assert_eq!(resample_with(&f, 3.0, false).rgb, downscale_with(&f, 3, false).rgb);
        assert_eq!(resample_with(&f, 1.0, false).rgb, f.rgb);
    }
}
