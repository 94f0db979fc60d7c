//! Part geometry and part descriptors of the improved tracker: a window's parts (the
//! whole box plus a grid of cells, or four halves), whether they fit, how part distances
//! combine (the worst part discarded, so a partly hidden target still matches), the X/Y
//! size normalisation, and the working-resolution factor chosen from the first box.

use super::config::{ImprovedConfig, MAX_GRID};
use crate::covariance::SymMat;
use crate::features::{Feature, FeatureSet, MAX_FEATURES};
use crate::geometry::IRect;
use crate::tracker::original::min_window_ok;

/// Most parts of a window: the whole box and the cells of the largest grid.
pub(super) const MAX_PARTS: usize = 1 + MAX_GRID * MAX_GRID;
/// Packed upper triangle of the largest part descriptor.
pub(super) const PACKED_MAX: usize = MAX_FEATURES * (MAX_FEATURES + 1) / 2;

/// Sub-windows of `r`: the whole window, then (with `parts`) the `grid` x `grid` cells
/// row by row (they tile `r`), or for `grid` < 2 the top, bottom, left and right halves.
pub fn part_rects(r: &IRect, parts: bool, grid: usize) -> Vec<IRect> {
    part_rects_fixed(r, parts, grid).to_vec()
}

/// [`part_rects`] without an allocation (the scoring loop's).
#[derive(Clone, Copy)]
pub struct Parts {
    n: usize,
    r: [IRect; MAX_PARTS],
}

impl std::ops::Deref for Parts {
    type Target = [IRect];
    fn deref(&self) -> &[IRect] {
        &self.r[..self.n]
    }
}

impl Parts {
    #[inline(always)]
    fn push(&mut self, r: IRect) {
        self.r[self.n] = r;
        self.n += 1;
    }
}

/// [`part_rects`] in a fixed-size list.
#[inline(always)]
pub fn part_rects_fixed(r: &IRect, parts: bool, grid: usize) -> Parts {
    let mut v = Parts { n: 0, r: [IRect::new(0, 0, 0, 0); MAX_PARTS] };
    v.push(*r);
    if !parts {
        return v;
    }
    if grid >= 2 {
        let g = grid.min(MAX_GRID) as i32;
        for j in 0..g {
            let (y0, y1) = (r.y + j * r.h / g, r.y + (j + 1) * r.h / g);
            for i in 0..g {
                let (x0, x1) = (r.x + i * r.w / g, r.x + (i + 1) * r.w / g);
                v.push(IRect::new(x0, y0, x1 - x0, y1 - y0));
            }
        }
        return v;
    }
    let (hw, hh) = (r.w / 2, r.h / 2);
    v.push(IRect::new(r.x, r.y, r.w, hh));
    v.push(IRect::new(r.x, r.y + hh, r.w, r.h - hh));
    v.push(IRect::new(r.x, r.y, hw, r.h));
    v.push(IRect::new(r.x + hw, r.y, r.w - hw, r.h));
    v
}

/// The working-resolution factor (>= 1) for an initial box of `w` x `h` full-frame px:
/// the frame is resampled so that the box's geometric-mean side becomes `work_side`
/// (0: full size) and its shorter side stays at least `work_min`, the factor rounded
/// down to a multiple of `work_step` (so nearby boxes share one working frame).
pub fn working_factor(w: f64, h: f64, ic: &ImprovedConfig) -> f64 {
    if !(ic.work_side > 0.0) {
        return 1.0;
    }
    let mut f = (w * h).sqrt() / ic.work_side;
    if ic.work_min > 0.0 {
        f = f.min(w.min(h) / ic.work_min);
    }
    let q = ic.work_step;
    if f < 1.0 && ic.work_up > 1.0 {
        // enlarged: by 1/f, at most `work_up`, rounded down to a multiple of 1/4
        let u = ((1.0 / f).min(ic.work_up) * 4.0 + 1e-9).floor() / 4.0;
        return if u > 1.0 { 1.0 / u } else { 1.0 };
    }
    ((f / q + 1e-9).floor() * q).max(1.0)
}

/// Whether every part of a `w x h` window is a valid window for `d` features.
pub fn parts_fit(w: i32, h: i32, d: usize, grid: usize) -> bool {
    if grid >= 2 {
        let g = grid.min(MAX_GRID) as i32;
        return min_window_ok(w / g, h / g, d);
    }
    min_window_ok(w / 2, h, d) && min_window_ok(w, h / 2, d)
}

/// Combined part distance: the sum over parts minus the worst (one part: itself).
#[inline]
pub fn combine_parts(ds: &[f64]) -> f64 {
    if ds.len() <= 1 {
        return ds.first().copied().unwrap_or(f64::INFINITY);
    }
    if ds.iter().any(|d| !d.is_finite()) {
        return f64::INFINITY;
    }
    let worst = ds.iter().cloned().fold(f64::MIN, f64::max);
    ds.iter().sum::<f64>() - worst
}

/// Scales X by `sx` and Y by `sy` (rows and columns): `C <- S C S`, `S = diag(s)`.
pub fn scale_xy(c: &mut SymMat, xy: (Option<usize>, Option<usize>), sx: f64, sy: f64) {
    let d = c.d;
    let mut s = [1.0f64; MAX_FEATURES];
    if let Some(i) = xy.0 {
        s[i] = sx;
    }
    if let Some(i) = xy.1 {
        s[i] = sy;
    }
    for i in 0..d {
        for j in 0..d {
            c.a[i * d + j] *= s[i] * s[j];
        }
    }
}

/// Positions of X and Y in the ordered feature list of `set`.
pub fn xy_indices(set: FeatureSet) -> (Option<usize>, Option<usize>) {
    let fs = set.features();
    (fs.iter().position(|f| *f == Feature::X), fs.iter().position(|f| *f == Feature::Y))
}

#[cfg(test)]
mod tests {
    use super::super::search::union_all;
    use super::*;

    #[test]
    fn parts_cover_the_window() {
        let r = IRect::new(3, 4, 11, 9);
        let p = part_rects(&r, true, 0);
        assert_eq!(p.len(), 5);
        assert_eq!(p[0], r);
        // top + bottom and left + right tile the window exactly
        assert_eq!(p[1].area() + p[2].area(), r.area());
        assert_eq!(p[3].area() + p[4].area(), r.area());
        assert_eq!(p[1].union(&p[2]), r);
        assert_eq!(p[3].union(&p[4]), r);
        assert_eq!(part_rects(&r, false, 3), vec![r]);
        assert!(parts_fit(20, 20, 11, 0) && !parts_fit(4, 4, 11, 0));
        // g x g cells tile the window: no overlap, no gap, whatever the remainder
        for g in 2..=MAX_GRID {
            for r in [IRect::new(3, 4, 11, 9), IRect::new(0, 0, 17, 50), IRect::new(5, 2, 8, 8)] {
                let p = part_rects(&r, true, g);
                assert_eq!(p.len(), 1 + g * g);
                assert_eq!(p[0], r);
                assert_eq!(p[1..].iter().map(|c| c.area()).sum::<i64>(), r.area(), "{g}: {r:?}");
                assert_eq!(union_all(&p[1..]), r);
                for (i, a) in p[1..].iter().enumerate() {
                    for b in &p[i + 2..] {
                        assert_eq!(a.intersect(b).area(), 0, "{a:?} overlaps {b:?}");
                    }
                }
            }
        }
        assert!(parts_fit(30, 30, 11, 3) && !parts_fit(9, 9, 11, 3));
    }

    #[test]
    fn worst_part_is_discarded() {
        // one occluded part (large distance) does not change the ranking
        let clean = combine_parts(&[1.0, 1.0, 1.0, 1.0, 1.0]);
        let occluded = combine_parts(&[1.0, 1.0, 1.0, 1.0, 50.0]);
        assert_eq!(clean, 4.0);
        assert_eq!(occluded, 4.0);
        assert_eq!(combine_parts(&[2.5]), 2.5);
        assert_eq!(combine_parts(&[1.0, f64::NAN]), f64::INFINITY);
    }

    #[test]
    fn xy_normalisation_is_a_congruence() {
        let set = FeatureSet::parse("R,X,Y").unwrap();
        let xy = xy_indices(set);
        assert_eq!(xy, (Some(1), Some(2)));
        let mut c = SymMat::from_rows(&[vec![4.0, 2.0, 1.0], vec![2.0, 9.0, 0.5], vec![1.0, 0.5, 16.0]]);
        scale_xy(&mut c, xy, 1.0 / 3.0, 0.25);
        assert!((c.get(1, 1) - 1.0).abs() < 1e-12 && (c.get(2, 2) - 1.0).abs() < 1e-12);
        assert!((c.get(0, 1) - 2.0 / 3.0).abs() < 1e-12 && (c.get(0, 0) - 4.0).abs() < 1e-12);
        assert_eq!(xy_indices(FeatureSet::parse("R,G").unwrap()), (None, None));
    }

    #[test]
    fn working_factor_follows_the_side_the_short_side_and_the_step() {
        let ic = ImprovedConfig { work_side: 32.0, work_min: 20.0, work_step: 0.0625, ..Default::default() };
        // 51 x 36: geometric-mean side 42.85 -> 1.339, rounded down to 1.3125
        assert_eq!(working_factor(51.0, 36.0, &ic), 1.3125);
        // a thin box: the side rule says 1.40, its 21 px short side at most 1.05
        assert_eq!(working_factor(21.0, 95.0, &ic), 1.0);
        assert_eq!(working_factor(30.0, 95.0, &ic), 1.5);
        // never up unless work_up allows it, and 0 is full size
        assert_eq!(working_factor(10.0, 12.0, &ic), 1.0);
        // enlarged by 1 / f, at most work_up, rounded down to a multiple of 1/4: 10 x 12
        // (side 10.95: f = 0.342) by 2.92 -> 2.75; a thin 10 x 40 (side 20: 0.625) by the
        // short-side rule (10 / 20: 0.5) twice, without it by 1.6 -> 1.5; 4 x 4 by work_up
        let up = ImprovedConfig { work_up: 3.0, ..ic.clone() };
        assert_eq!(working_factor(10.0, 12.0, &up), 1.0 / 2.75);
        assert_eq!(working_factor(10.0, 40.0, &up), 0.5);
        assert_eq!(working_factor(10.0, 40.0, &ImprovedConfig { work_min: 0.0, ..up.clone() }), 1.0 / 1.5);
        assert_eq!(working_factor(4.0, 4.0, &up), 1.0 / 3.0);
        // a box within a quarter of the side is not enlarged
        assert_eq!(working_factor(30.0, 30.0, &ImprovedConfig { work_min: 0.0, ..up.clone() }), 1.0);
        assert_eq!(working_factor(500.0, 500.0, &ImprovedConfig { work_side: 0.0, ..ic.clone() }), 1.0);
        // whole factors (work_step 1) as before real factors existed: floor(side / 32)
        let whole = ImprovedConfig { work_step: 1.0, work_min: 0.0, ..ic.clone() };
        assert_eq!(working_factor(76.0, 84.0, &whole), 2.0);
        assert_eq!(working_factor(51.0, 36.0, &whole), 1.0);
        // 76 x 84: side 79.9 -> 2.497 -> 2.4375
        assert_eq!(working_factor(76.0, 84.0, &ImprovedConfig { work_min: 0.0, ..ic.clone() }), 2.4375);
        // a stored config from before real factors reads as whole factors
        let old: ImprovedConfig = serde_json::from_str(r#"{"work_side": 32.0}"#).unwrap();
        assert_eq!((old.work_step, old.work_min), (1.0, 0.0));
        assert!(ImprovedConfig { work_step: 0.0, ..ic.clone() }
            .validate()
            .unwrap_err()
            .to_string()
            .contains("work_step"));
    }
}
