//! Exact CPU twins of the kernels, one function per shader stage, named after it: each
//! computes from a [`Plan`] (and the previous stage's output) what the kernel computes,
//! with the same integer arithmetic (wrapping mod 2^64 where the kernel's emulated i64
//! wraps) and the same f32 steps in the same order. They make each stage checkable on
//! its own: `tests/gpu.rs` compares every kernel's output with its twin bit for bit on
//! real frames, and the tests here compare the twins with the f64 CPU engine (another
//! algorithm: two-pass f64 moments) within [`REL_FROBENIUS_BOUND`] and [`MEAN_BOUND`],
//! without a device.
//!
//! The one place a twin cannot promise the device's bits is a transcendental function:
//! WGSL leaves the accuracy of `atan2` (Dir) to the implementation, so the twin uses
//! Rust's `f32::atan2`, and a device may round a Dir value to the neighbouring quantum
//! (2^-21 rad); `sqrt` is correctly rounded on both sides.

use super::layout::{feature_scale, out_stride, NO_FEATURE};
use super::plan::Plan;
use crate::engine::{PackedCovs, RawCovs};
use crate::features::Feature;
use std::sync::Arc;

/// Bound on the relative Frobenius error of a GPU window covariance (and its twin's)
/// against the CPU f64 reference (`SymMat::rel_frobenius`), any window size.
pub const REL_FROBENIUS_BOUND: f64 = 1e-5;
/// Bound on a window mean's error against the CPU f64 reference, relative to
/// max(1, |mean|): fixed-point features (at most half a quantum off per pixel), f32 out.
pub const MEAN_BOUND: f64 = 1e-5;

/// `shaders/window_cov.wgsl`'s regularisation constants (those of `SymMat::regularise`
/// in f32).
const REL_EPS: f32 = 1e-4;
const ABS_EPS: f32 = 1e-6;

/// `features.wgsl`: the feature images of every region (`plan.feat_words` i32: plane `k`
/// of region `r` at `feat_base + k w h + y w + x`).
pub fn features(plan: &Plan) -> Vec<i32> {
    let mut feats = vec![0i32; plan.feat_words as usize];
    let d = plan.info.d as usize;
    let mag_factor = (feature_scale(Feature::Mag) / feature_scale(Feature::Ix)) as f32;
    let dir_scale = feature_scale(Feature::Dir) as f32;
    for reg in &plan.region_recs {
        let (w, h) = (reg.w as usize, reg.h as usize);
        let (in_base, st, plane) = (reg.in_base as usize, w + 2, w * h);
        let inten = |x: usize, y: usize| -> i32 {
            let p = plan.rgb[in_base + y * st + x];
            299 * (p & 0xff) as i32 + 587 * ((p >> 8) & 0xff) as i32 + 114 * ((p >> 16) & 0xff) as i32
        };
        for y in 0..h {
            for x in 0..w {
                let (a, b, c) = (inten(x, y), inten(x + 1, y), inten(x + 2, y));
                let (d_, e, f) = (inten(x, y + 1), inten(x + 1, y + 1), inten(x + 2, y + 1));
                let (g, h_, i) = (inten(x, y + 2), inten(x + 1, y + 2), inten(x + 2, y + 2));
                let ix = (c + 2 * f + i) - (a + 2 * d_ + g);
                let iy = (g + 2 * h_ + i) - (a + 2 * b + c);
                let ixx = (a - 2 * b + c) + 2 * (d_ - 2 * e + f) + (g - 2 * h_ + i);
                let iyy = (a - 2 * d_ + g) + 2 * (b - 2 * e + h_) + (c - 2 * f + i);
                let p = plan.rgb[in_base + (y + 1) * st + x + 1];
                let o = reg.feat_base as usize + y * w + x;
                for k in 0..d {
                    let v = match Feature::ALL.get(plan.info.codes[k] as usize) {
                        Some(Feature::R) => (p & 0xff) as i32,
                        Some(Feature::G) => ((p >> 8) & 0xff) as i32,
                        Some(Feature::B) => ((p >> 16) & 0xff) as i32,
                        Some(Feature::X) => x as i32,
                        Some(Feature::Y) => y as i32,
                        Some(Feature::Ix) => ix,
                        Some(Feature::Iy) => iy,
                        Some(Feature::Ixx) => ixx,
                        Some(Feature::Iyy) => iyy,
                        Some(Feature::Mag) => {
                            let (fx, fy) = (ix as f32, iy as f32);
                            (mag_factor * (fx * fx + fy * fy).sqrt()).round_ties_even() as i32
                        }
                        Some(Feature::Dir) => {
                            if ix == 0 && iy == 0 {
                                0
                            } else {
                                (dir_scale * (iy.abs() as f32).atan2(ix.abs() as f32)).round_ties_even() as i32
                            }
                        }
                        // depth features never reach the GPU (refused by `Plan::new`)
                        Some(_) | None => 0,
                    };
                    feats[o + k * plane] = v;
                }
            }
        }
    }
    feats
}

/// `scan_cols.wgsl`: column prefix sums of every sum term over `feats` (the output of
/// [`features`]): plane `k` of a region holds at `(y+1, x+1)` the sum of term `k` over
/// rows `0..=y` of column `x`, row 0 and column 0 zero (`plan.integ_words` i64).
pub fn scan_cols(plan: &Plan, feats: &[i32]) -> Vec<i64> {
    let mut integ = vec![0i64; plan.integ_words as usize];
    for reg in &plan.region_recs {
        let (w, h) = (reg.w as usize, reg.h as usize);
        let (w1, plane) = (w + 1, w * h);
        for (k, term) in plan.terms.iter().enumerate() {
            let base = reg.integ_base as usize + k * w1 * (h + 1);
            // column 0 and row 0 are zero (already)
            for cx in 1..=w {
                let fb = reg.feat_base as usize + cx - 1;
                let pi = fb + term.i as usize * plane;
                let mut acc = 0i64;
                for y in 0..h {
                    let a = feats[pi + y * w] as i64;
                    let v =
                        if term.j == NO_FEATURE { a } else { a * feats[fb + term.j as usize * plane + y * w] as i64 };
                    acc = acc.wrapping_add(v);
                    integ[base + (y + 1) * w1 + cx] = acc;
                }
            }
        }
    }
    integ
}

/// `scan_rows.wgsl`: row prefix sums over the column sums `cols` (the output of
/// [`scan_cols`]), giving the integral tensors: plane `k` holds at `(y, x)` the sum of
/// term `k` over rows `< y`, columns `< x` (wrapping mod 2^64, as on the device).
pub fn scan_rows(plan: &Plan, cols: &[i64]) -> Vec<i64> {
    let mut integ = cols.to_vec();
    for reg in &plan.region_recs {
        let (w, h) = (reg.w as usize, reg.h as usize);
        let w1 = w + 1;
        for k in 0..plan.terms.len() {
            for y in 1..=h {
                let row = reg.integ_base as usize + k * w1 * (h + 1) + y * w1;
                let mut acc = 0i64;
                for x in 1..=w {
                    acc = acc.wrapping_add(integ[row + x]);
                    integ[row + x] = acc;
                }
            }
        }
    }
    integ
}

/// `i64_to_f32` of `lib_i64.wgsl`: the two words converted separately (two roundings),
/// a negative value negated first.
fn i64_to_f32(v: i64) -> f32 {
    let parts = |u: u64| ((u >> 32) as u32 as f32, u as u32 as f32);
    if v < 0 {
        let (hi, lo) = parts(v.wrapping_neg() as u64);
        -(hi * 4294967296.0 + lo)
    } else {
        let (hi, lo) = parts(v as u64);
        hi * 4294967296.0 + lo
    }
}

/// `inv_scale` of the catalogue prelude: `1 / S` as WGSL evaluates the constant
/// expression `1.0 / S` (in f64, then rounded to f32).
fn inv_scale(code: u32) -> f32 {
    Feature::ALL.get(code as usize).map_or(1.0, |&f| (1.0 / feature_scale(f)) as f32)
}

/// `window_cov.wgsl`: every window's regularised covariance (upper triangle, row by row)
/// and feature means from the integral tensors `integ` (the output of [`scan_rows`]),
/// `plan.out_words` f32 at each batch's `out_base + index * t_sub`.
pub fn window_cov(plan: &Plan, integ: &[i64]) -> Vec<f32> {
    let mut outc = vec![0f32; plan.out_words as usize];
    let d = plan.info.d;
    let (code_x, code_y) = (Feature::X.index() as u32, Feature::Y.index() as u32);
    for win in &plan.window_recs {
        let bat = &plan.batch_recs[win.batch as usize];
        let reg = &plan.region_recs[bat.region as usize];
        let ds = bat.d_sub as usize;
        let mut o = (bat.out_base + win.local * bat.t_sub) as usize;
        let w1 = reg.w + 1;
        let plane = w1 * (reg.h + 1);
        let ib = reg.integ_base;
        let c00 = win.y * w1 + win.x;
        let c10 = c00 + win.w;
        let c01 = c00 + win.h * w1;
        let c11 = c01 + win.w;
        let window_sum = |plane_base: u32| -> i64 {
            let at = |c: u32| integ[(plane_base + c) as usize];
            at(c11).wrapping_sub(at(c10)).wrapping_sub(at(c01)).wrapping_add(at(c00))
        };
        let n = (win.w * win.h) as i32;
        let nf = n as f32;
        let (ox, oy) = (bat.ox as i32, bat.oy as i32);
        let mut pw = [0i64; crate::features::MAX_FEATURES];
        let mut pl = pw;
        let mut m = [0i32; crate::features::MAX_FEATURES];
        let mut pc = [0f32; crate::features::MAX_FEATURES];
        let mut sc = pc;
        for a in 0..ds {
            let fa = bat.idx[a];
            let code = plan.info.codes[fa as usize];
            let off = if code == code_x {
                ox
            } else if code == code_y {
                oy
            } else {
                0
            };
            let p = window_sum(ib + fa * plane);
            pw[a] = p;
            let p_own = p.wrapping_sub(n as i64 * off as i64);
            pl[a] = p_own;
            let ma = ((i64_to_f32(p_own) / nf).round_ties_even() as i32).wrapping_add(off);
            m[a] = ma;
            pc[a] = i64_to_f32(p.wrapping_sub(n as i64 * ma as i64));
            sc[a] = inv_scale(code);
        }
        for a in 0..ds {
            let fa = bat.idx[a];
            let row0 = d + fa * (2 * d - fa + 1) / 2;
            for b in a..ds {
                let fb = bat.idx[b];
                let mut q = window_sum(ib + (row0 + fb - fa) * plane);
                q = q.wrapping_sub(pw[b].wrapping_mul(m[a] as i64));
                q = q.wrapping_sub(pw[a].wrapping_mul(m[b] as i64));
                q = q.wrapping_add((m[a] as i64 * m[b] as i64).wrapping_mul(n as i64));
                let mut c = (i64_to_f32(q) - pc[a] * pc[b] / nf) / (nf - 1.0) * (sc[a] * sc[b]);
                if a == b {
                    c = c * (1.0 + REL_EPS) + ABS_EPS;
                }
                outc[o] = c;
                o += 1;
            }
        }
        for a in 0..ds {
            outc[o] = i64_to_f32(pl[a]) / nf * sc[a];
            o += 1;
        }
    }
    outc
}

/// All four stages: what the engine's kernels return for `plan`.
pub fn covariances(plan: &Plan) -> Vec<f32> {
    let feats = features(plan);
    let integ = scan_rows(plan, &scan_cols(plan, &feats));
    window_cov(plan, &integ)
}

/// The per-batch results of a plan's output words (as the engine hands them out).
pub fn unpack(plan: &Plan, out: &[f32]) -> Vec<PackedCovs> {
    let words: Arc<Vec<u32>> = Arc::new(bytemuck::cast_slice(out).to_vec());
    plan.outs
        .iter()
        .map(|&(d, base, n)| {
            debug_assert!(base + out_stride(d) * n <= words.len());
            RawCovs::F32 { words: words.clone(), d, base, n }.unpack()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::{CovEngine, CpuEngine, WindowBatch};
    use crate::features::{compute_features, FeatureSet};
    use crate::geometry::IRect;
    use crate::image::Frame;

    fn crossing(i: usize) -> Frame {
        let p = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/testdata/Crossing"));
        crate::sequence::Sequence::open(p).unwrap().frame(i).unwrap()
    }

    fn plan(frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Plan {
        Plan::new(frame, set, batches, u64::MAX, "twin").unwrap()
    }

    /// Windows of several sizes at several positions of `region`.
    fn windows_of(region: IRect, sizes: &[(i32, i32)]) -> Vec<IRect> {
        let mut v = Vec::new();
        for &(ww, wh) in sizes {
            let (ww, wh) = (ww.min(region.w), wh.min(region.h));
            for (fx, fy) in [(0, 0), (1, 3), (2, 1), (3, 3)] {
                v.push(IRect::new(region.x + (region.w - ww) * fx / 3, region.y + (region.h - wh) * fy / 3, ww, wh));
            }
        }
        v
    }

    #[test]
    fn features_twin_against_the_f64_features() {
        let frame = crossing(0);
        // one region at the frame's corner (border clamping), one inside
        for region in [IRect::new(0, 0, 40, 30), IRect::new(180, 120, 60, 100)] {
            let set = FeatureSet::all();
            let b = WindowBatch { region, windows: vec![], sub: set };
            let q = features(&plan(&frame, set, std::slice::from_ref(&b)));
            let cpu = compute_features(&frame, region, set);
            let (w, h) = (region.w as usize, region.h as usize);
            let fs = set.features();
            let (kx, ky) = (
                fs.iter().position(|&f| f == Feature::Ix).unwrap(),
                fs.iter().position(|&f| f == Feature::Iy).unwrap(),
            );
            for (k, f) in fs.into_iter().enumerate() {
                // exact features exactly; Mag, Dir within half a quantum and f32 rounding
                let tol = match f {
                    Feature::Mag => 1e-4,
                    Feature::Dir => 1e-5,
                    _ => 1e-9,
                };
                for y in 0..h {
                    for x in 0..w {
                        let t = q[k * w * h + y * w + x] as f64 / feature_scale(f);
                        let c = cpu.pixel(x, y)[k];
                        // where the f64 gradient is below half a fixed-point quantum (rounding
                        // noise of a flat patch) its direction is noise too: the f64 engine
                        // reads atan2 of the noise, the fixed-point twin (and device) 0
                        let (gx, gy) = (cpu.pixel(x, y)[kx], cpu.pixel(x, y)[ky]);
                        let half = 0.5 / feature_scale(Feature::Ix);
                        if f == Feature::Dir && gx.abs() < half && gy.abs() < half {
                            continue;
                        }
                        assert!((t - c).abs() <= tol, "{} at ({x},{y}) of {region:?}: twin {t} f64 {c}", f.name());
                    }
                }
            }
        }
    }

    #[test]
    fn scan_twins_build_exact_integral_tensors() {
        let frame = crossing(30);
        let region = IRect::new(150, 90, 57, 43);
        let set = FeatureSet::parse("R,X,Ix,Ixx,Dir").unwrap();
        let p = plan(&frame, set, &[WindowBatch { region, windows: vec![], sub: set }]);
        let q = features(&p);
        let it = scan_rows(&p, &scan_cols(&p, &q));
        let (w, h, d) = (region.w as usize, region.h as usize, set.len());
        let (w1, h1) = (w + 1, h + 1);
        assert_eq!(it.len(), p.s * w1 * h1);
        for (k, t) in p.terms.iter().enumerate() {
            let mut r = vec![0i64; w1 * h1];
            for y in 1..=h {
                for x in 1..=w {
                    let a = q[t.i as usize * w * h + (y - 1) * w + x - 1] as i64;
                    let v =
                        if t.j == NO_FEATURE { a } else { a * q[t.j as usize * w * h + (y - 1) * w + x - 1] as i64 };
                    r[y * w1 + x] = v + r[(y - 1) * w1 + x] + r[y * w1 + x - 1] - r[(y - 1) * w1 + x - 1];
                }
            }
            assert_eq!(&it[k * w1 * h1..(k + 1) * w1 * h1], &r[..], "term {k} of {d} features");
        }
    }

    /// The twin of the whole pipeline against the f64 CPU engine on real frames: every
    /// covariance within [`REL_FROBENIUS_BOUND`], every mean within [`MEAN_BOUND`].
    #[test]
    fn twin_covariances_within_bound_of_the_f64_engine() {
        let mut cpu = CpuEngine::new();
        // Dir is left out here: on a flat patch the f64 gradient is rounding noise with a
        // direction (atan2 of two ~1e-14 values, often pi/4) where the fixed-point gradient
        // is 0 and so is its Dir; the features test compares Dir wherever it is defined
        let no_dir = FeatureSet(FeatureSet::all().0 & !FeatureSet::parse("Dir").unwrap().0);
        for (fi, region) in [(0, IRect::new(186, 125, 60, 100)), (60, IRect::new(0, 0, 360, 240))] {
            let frame = crossing(fi);
            let set = no_dir;
            let r2 = IRect::new(region.x + 5, region.y + 7, region.w - 9, region.h - 11);
            let batches = vec![
                WindowBatch {
                    region,
                    windows: windows_of(region, &[(3, 3), (8, 8), (17, 30), (1000, 1000)]),
                    sub: set,
                },
                WindowBatch {
                    region: r2,
                    windows: windows_of(r2, &[(6, 5), (20, 12)]),
                    sub: FeatureSet::parse("X,Y,Mag").unwrap(),
                },
                WindowBatch {
                    region,
                    windows: windows_of(region, &[(7, 9)]),
                    sub: FeatureSet::parse("G,Iy,Iyy").unwrap(),
                },
            ];
            let p = plan(&frame, set, &batches);
            let tw = unpack(&p, &covariances(&p));
            let cc = cpu.covariances(&frame, set, &batches).unwrap();
            let (mut worst, mut worst_mean) = (0.0f64, 0.0f64);
            for (bi, (t, c)) in tw.iter().zip(&cc).enumerate() {
                assert_eq!((t.d, t.len()), (c.d, c.len()));
                for i in 0..t.len() {
                    let e = t.get(i).rel_frobenius(&c.get(i));
                    worst = worst.max(e);
                    assert!(e < REL_FROBENIUS_BOUND, "frame {fi}, batch {bi}, window {i}: {e:.2e}");
                    for (k, (a, b)) in t.mean(i).iter().zip(c.mean(i)).enumerate() {
                        let e = (a - b).abs() / b.abs().max(1.0);
                        worst_mean = worst_mean.max(e);
                        assert!(e <= MEAN_BOUND, "frame {fi}, batch {bi}, window {i}, mean {k}: twin {a} f64 {b}");
                    }
                }
            }
            eprintln!(
                "Crossing #{fi}: twin against f64: worst relative Frobenius {worst:.2e}, worst mean {worst_mean:.2e}"
            );
        }
    }
}
