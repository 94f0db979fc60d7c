//! Appearance models of the improved tracker beside the part covariances: colour
//! histograms of the target and its surround ([`ColourModel`], read per window through a
//! [`LikelihoodMap`]) and a coarse grid of grey cell means ([`TemplateModel`], compared
//! by normalised cross-correlation on a [`GreyMap`]). Covariances say little about which
//! colours a window holds or where its dark and bright parts lie; these terms do.

use crate::geometry::IRect;
use crate::image::{normalise, Frame, GreyMap, PixelSums, TEMPLATE_CELLS};

/// Colour histograms (8 x 8 x 8 RGB bins) of the target box and of the ring around it
/// (the box grown to twice its size, minus the box); a pixel's target likelihood is
/// `p_t / (p_t + p_b)` of its bin's normalised frequencies (0.5 where neither has seen it).
#[derive(Clone, Debug)]
pub struct ColourModel {
    fg: Vec<f64>,
    bg: Vec<f64>,
}

#[inline]
fn colour_bin(p: &[u8]) -> usize {
    ((p[0] as usize >> 5) << 6) | ((p[1] as usize >> 5) << 3) | (p[2] as usize >> 5)
}

/// Prefix sums of the target likelihood over a region: window means in O(1).
pub struct LikelihoodMap(PixelSums);

impl LikelihoodMap {
    /// Mean likelihood over `r` (clipped to the map's region; 0.5 outside it).
    #[inline]
    pub fn mean(&self, r: &IRect) -> f64 {
        let c = r.intersect(self.0.region());
        if c.area() == 0 {
            return 0.5;
        }
        self.0.sum(&c) / c.area() as f64
    }
}

impl ColourModel {
    fn histograms(frame: &Frame, r: &IRect) -> (Vec<f64>, Vec<f64>) {
        let mut fg = vec![0.0; 512];
        let mut bg = vec![0.0; 512];
        let ring = IRect::new(r.x - r.w / 2, r.y - r.h / 2, 2 * r.w, 2 * r.h).intersect(&frame.bounds());
        let fw = frame.width as usize;
        for y in ring.y..ring.y + ring.h {
            for x in ring.x..ring.x + ring.w {
                let i = (y as usize * fw + x as usize) * 3;
                let b = colour_bin(&frame.rgb[i..i + 3]);
                let inside = x >= r.x && x < r.x + r.w && y >= r.y && y < r.y + r.h;
                if inside {
                    fg[b] += 1.0;
                } else {
                    bg[b] += 1.0;
                }
            }
        }
        for h in [&mut fg, &mut bg] {
            let n: f64 = h.iter().sum();
            if n > 0.0 {
                h.iter_mut().for_each(|v| *v /= n);
            }
        }
        (fg, bg)
    }

    pub fn new(frame: &Frame, r: &IRect) -> ColourModel {
        let (fg, bg) = Self::histograms(frame, r);
        ColourModel { fg, bg }
    }

    /// Blends in the histograms of box `r` with rate `lr`.
    pub fn update(&mut self, frame: &Frame, r: &IRect, lr: f64) {
        let (fg, bg) = Self::histograms(frame, r);
        for (h, new) in [(&mut self.fg, fg), (&mut self.bg, bg)] {
            for (a, b) in h.iter_mut().zip(new) {
                *a = (1.0 - lr) * *a + lr * b;
            }
        }
    }

    /// Target likelihood of every pixel of `region`, as prefix sums.
    pub fn likelihood_integral(&self, frame: &Frame, region: &IRect) -> LikelihoodMap {
        let lik: Vec<f64> =
            self.fg.iter().zip(&self.bg).map(|(f, b)| if f + b > 0.0 { f / (f + b) } else { 0.5 }).collect();
        LikelihoodMap(PixelSums::new(frame, region, |p| lik[colour_bin(p)]))
    }
}

/// The target's grid of cell intensities (see [`GreyMap::cells`]), blended over accepted
/// frames; windows are compared with it by normalised cross-correlation. Coarse (a few
/// px a cell at the working resolution), so it tolerates small deformation, and
/// scale-free (the grid divides whatever window it is given).
#[derive(Clone, Debug)]
pub struct TemplateModel {
    t: [f64; TEMPLATE_CELLS],
}

impl TemplateModel {
    pub fn new(frame: &Frame, r: &IRect) -> Option<TemplateModel> {
        GreyMap::new(frame, r).cells(r).map(|t| TemplateModel { t })
    }

    /// NCC of window `r` with the template, -1..=1 (0 where it cannot be computed or
    /// the window is flat). One pass over the cell means `c`: the template has zero
    /// mean and unit norm, so `sum (c - mean) t / |c - mean| = sum c t / sqrt(sum c^2 -
    /// (sum c)^2 / n)` (the scoring loop calls this for every candidate window).
    #[inline]
    pub fn ncc(&self, map: &GreyMap, r: &IRect) -> f64 {
        let Some(c) = map.cell_means(r) else { return 0.0 };
        let (mut ct, mut s1, mut s2) = (0.0, 0.0, 0.0);
        for (a, b) in c.iter().zip(&self.t) {
            ct += a * b;
            s1 += a;
            s2 += a * a;
        }
        let n = (s2 - s1 * s1 / TEMPLATE_CELLS as f64).max(0.0).sqrt();
        if !(n > 1e-9) {
            return 0.0;
        }
        (ct / n).clamp(-1.0, 1.0)
    }

    /// Blends in box `r` with rate `lr`.
    pub fn update(&mut self, frame: &Frame, r: &IRect, lr: f64) {
        self.update_from(None, frame, r, lr)
    }

    /// [`Self::update`], the cells read from `map` where it covers `r` (the frame's
    /// map over the search region: its sums are exact, so the same cells as a map of
    /// `r` alone).
    pub fn update_from(&mut self, map: Option<&GreyMap>, frame: &Frame, r: &IRect, lr: f64) {
        let cells = match map {
            Some(m) if m.region().contains_rect(r) => m.cells(r),
            _ => GreyMap::new(frame, r).cells(r),
        };
        if let Some(c) = cells {
            let mut t = self.t;
            t.iter_mut().zip(c).for_each(|(a, b)| *a = (1.0 - lr) * *a + lr * b);
            if normalise(&mut t) {
                self.t = t;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::TEMPLATE_GRID;

    #[test]
    fn colour_likelihood_separates_target_from_background_and_window_means_are_exact() {
        // red target on a blue-green background with a little noise
        let (w, h) = (60u32, 40u32);
        let tgt = IRect::new(20, 12, 16, 12);
        let mut rgb = Vec::new();
        for y in 0..h as i32 {
            for x in 0..w as i32 {
                let n = ((x * 31 + y * 17) % 23) as u8;
                if tgt.contains_rect(&IRect::new(x, y, 1, 1)) {
                    rgb.extend([200 + n, 30 + n, 20]);
                } else {
                    rgb.extend([20, 120 + n, 180 - n]);
                }
            }
        }
        let f = Frame::new(w, h, rgb);
        let cm = ColourModel::new(&f, &tgt);
        let region = IRect::new(5, 3, 50, 34);
        let m = cm.likelihood_integral(&f, &region);
        assert!(m.mean(&tgt) > 0.95, "target {}", m.mean(&tgt));
        let off = IRect::new(38, 3, 16, 12);
        assert!(m.mean(&off) < 0.05, "background {}", m.mean(&off));
        // window means equal the brute-force mean of the per-pixel likelihood
        let lik = |x: i32, y: i32| {
            let i = ((y as u32 * w + x as u32) * 3) as usize;
            let b = colour_bin(&f.rgb[i..i + 3]);
            let (p, q) = (cm.fg[b], cm.bg[b]);
            if p + q > 0.0 {
                p / (p + q)
            } else {
                0.5
            }
        };
        for r in [IRect::new(10, 8, 20, 15), IRect::new(5, 3, 50, 34), IRect::new(30, 20, 7, 3)] {
            let mut s = 0.0;
            for y in r.y..r.y + r.h {
                for x in r.x..r.x + r.w {
                    s += lik(x, y);
                }
            }
            let want = s / r.area() as f64;
            assert!((m.mean(&r) - want).abs() < 1e-12, "{r:?}: {} vs {want}", m.mean(&r));
        }
        // a window partly outside the map is clipped to it; wholly outside: undecided
        assert!((m.mean(&IRect::new(0, 0, 10, 10)) - m.mean(&IRect::new(5, 3, 5, 7))).abs() < 1e-12);
        assert_eq!(m.mean(&IRect::new(56, 38, 3, 2)), 0.5);
        // updating with rate 0 changes nothing, rate 1 takes the new box's histograms
        let mut c2 = cm.clone();
        c2.update(&f, &off, 0.0);
        assert_eq!(c2.fg, cm.fg);
        c2.update(&f, &off, 1.0);
        assert_eq!(c2.fg, ColourModel::new(&f, &off).fg);
    }

    #[test]
    fn template_cells_are_exact_and_ncc_finds_the_pattern() {
        // a bright/dark layout (a light top over a dark bottom with a bright spot) in a
        // textured frame, and the same colours in another layout further right
        let (w, h) = (80u32, 40u32);
        let tgt = IRect::new(10, 8, 16, 24);
        let val = |x: i32, y: i32| -> [u8; 3] {
            let n = ((x * 13 + y * 7) % 11) as u8;
            if tgt.contains_rect(&IRect::new(x, y, 1, 1)) {
                let (lx, ly) = (x - tgt.x, y - tgt.y);
                if ly < 8 {
                    [220, 200 - n, 190]
                } else if lx > 10 && ly > 16 {
                    [250, 250, 250 - n]
                } else {
                    [40 + n, 30, 20]
                }
            } else if (50..66).contains(&x) && (8..32).contains(&y) {
                if y - 8 >= 16 {
                    [220, 200 - n, 190]
                } else {
                    [40 + n, 30, 20]
                } // flipped layout
            } else {
                [100 + n, 110, 120 - n]
            }
        };
        let mut rgb = Vec::new();
        for y in 0..h as i32 {
            for x in 0..w as i32 {
                rgb.extend(val(x, y));
            }
        }
        let f = Frame::new(w, h, rgb);
        let map = GreyMap::new(&f, &f.bounds());
        // cells: the brute-force means of the grey values over the same cells, centred and
        // of unit norm
        let r = IRect::new(7, 5, 21, 29);
        let c = map.cells(&r).unwrap();
        let g = TEMPLATE_GRID as i32;
        let mut want = Vec::new();
        for j in 0..g {
            for i in 0..g {
                let (x0, x1, y0, y1) =
                    (r.x + i * r.w / g, r.x + (i + 1) * r.w / g, r.y + j * r.h / g, r.y + (j + 1) * r.h / g);
                let mut s = 0.0;
                for y in y0..y1 {
                    for x in x0..x1 {
                        let p = val(x, y);
                        s += (p[0] as f64 + p[1] as f64 + p[2] as f64) / 3.0;
                    }
                }
                want.push(s / ((x1 - x0) * (y1 - y0)) as f64);
            }
        }
        let m = want.iter().sum::<f64>() / want.len() as f64;
        let n = want.iter().map(|v| (v - m) * (v - m)).sum::<f64>().sqrt();
        for (a, b) in c.iter().zip(&want) {
            assert!((a - (b - m) / n).abs() < 1e-12);
        }
        // the template matches its own box (NCC 1), less a shifted box, and the flipped
        // layout (same colours, so the histograms cannot tell) is anti-correlated
        let t = TemplateModel::new(&f, &tgt).unwrap();
        assert!((t.ncc(&map, &tgt) - 1.0).abs() < 1e-12);
        let shifted = t.ncc(&map, &IRect::new(tgt.x + 4, tgt.y + 6, tgt.w, tgt.h));
        let flipped = t.ncc(&map, &IRect::new(50, 8, 16, 24));
        assert!(shifted < 0.5 && flipped < 0.0, "shifted {shifted}, flipped {flipped}");
        // flat windows, windows outside the map and windows narrower than the grid: 0
        assert_eq!(t.ncc(&map, &IRect::new(30, 34, 12, 6)), 0.0);
        assert_eq!(t.ncc(&GreyMap::new(&f, &IRect::new(0, 0, 40, 40)), &IRect::new(35, 5, 10, 10)), 0.0);
        assert_eq!(t.ncc(&map, &IRect::new(10, 8, g - 1, 20)), 0.0);
        // updates: rate 0 keeps the template, rate 1 takes the new box; unit norm stays
        let mut t2 = t.clone();
        t2.update(&f, &IRect::new(50, 8, 16, 24), 0.0);
        assert!(t2.t.iter().zip(&t.t).all(|(a, b)| (a - b).abs() < 1e-12));
        t2.update(&f, &IRect::new(50, 8, 16, 24), 0.5);
        assert!((t2.t.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
        t2.update(&f, &IRect::new(50, 8, 16, 24), 1.0);
        assert!((t2.ncc(&map, &IRect::new(50, 8, 16, 24)) - 1.0).abs() < 1e-12);
    }
}
