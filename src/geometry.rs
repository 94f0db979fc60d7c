//! Boxes: OTB-convention boxes (`x,y,w,h`, 1-based, float) and integer pixel rectangles
//! (0-based, half-open) used for regions and candidate windows.

use serde::{Deserialize, Serialize};

/// A box in the OTB convention: `x, y` = 1-based top-left pixel, `w, h` in pixels.
/// Its centre is `x + (w-1)/2, y + (h-1)/2`, as the OTB toolkits compute it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BBox {
    pub x: f64,
    pub y: f64,
    pub w: f64,
    pub h: f64,
}

impl BBox {
    pub fn new(x: f64, y: f64, w: f64, h: f64) -> BBox {
        BBox { x, y, w, h }
    }

    pub fn centre(&self) -> (f64, f64) {
        (self.x + (self.w - 1.0) / 2.0, self.y + (self.h - 1.0) / 2.0)
    }

    pub fn from_centre(cx: f64, cy: f64, w: f64, h: f64) -> BBox {
        BBox { x: cx - (w - 1.0) / 2.0, y: cy - (h - 1.0) / 2.0, w, h }
    }

    pub fn area(&self) -> f64 {
        self.w.max(0.0) * self.h.max(0.0)
    }

    /// Intersection over union, computed as the OTB toolkits do (continuous extents).
    pub fn iou(&self, o: &BBox) -> f64 {
        let iw = ((self.x + self.w).min(o.x + o.w) - self.x.max(o.x)).max(0.0);
        let ih = ((self.y + self.h).min(o.y + o.h) - self.y.max(o.y)).max(0.0);
        let inter = iw * ih;
        let uni = self.area() + o.area() - inter;
        if uni <= 0.0 {
            0.0
        } else {
            inter / uni
        }
    }

    pub fn is_valid(&self) -> bool {
        [self.x, self.y, self.w, self.h].iter().all(|v| v.is_finite()) && self.w > 0.0 && self.h > 0.0
    }

    /// The integer pixel rectangle (0-based) this box covers, rounded.
    pub fn to_irect(&self) -> IRect {
        IRect::new(
            (self.x - 1.0).round() as i32,
            (self.y - 1.0).round() as i32,
            self.w.round().max(1.0) as i32,
            self.h.round().max(1.0) as i32,
        )
    }

    pub fn from_irect(r: &IRect) -> BBox {
        BBox::new(r.x as f64 + 1.0, r.y as f64 + 1.0, r.w as f64, r.h as f64)
    }

    pub fn format(&self) -> String {
        fn f(v: f64) -> String {
            // shortest representation that reads back as the same value
            if v.fract() == 0.0 {
                format!("{}", v as i64)
            } else {
                format!("{v}")
            }
        }
        format!("{},{},{},{}", f(self.x), f(self.y), f(self.w), f(self.h))
    }
}

/// An integer rectangle: 0-based top-left `x, y`, size `w, h` (covers `x..x+w`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
pub struct IRect {
    pub x: i32,
    pub y: i32,
    pub w: i32,
    pub h: i32,
}

impl IRect {
    pub fn new(x: i32, y: i32, w: i32, h: i32) -> IRect {
        IRect { x, y, w, h }
    }

    pub fn area(&self) -> i64 {
        self.w.max(0) as i64 * self.h.max(0) as i64
    }

    pub fn contains_rect(&self, o: &IRect) -> bool {
        o.x >= self.x && o.y >= self.y && o.x + o.w <= self.x + self.w && o.y + o.h <= self.y + self.h
    }

    pub fn intersect(&self, o: &IRect) -> IRect {
        let x0 = self.x.max(o.x);
        let y0 = self.y.max(o.y);
        let x1 = (self.x + self.w).min(o.x + o.w);
        let y1 = (self.y + self.h).min(o.y + o.h);
        IRect::new(x0, y0, (x1 - x0).max(0), (y1 - y0).max(0))
    }

    /// Smallest rectangle containing both.
    pub fn union(&self, o: &IRect) -> IRect {
        let x0 = self.x.min(o.x);
        let y0 = self.y.min(o.y);
        let x1 = (self.x + self.w).max(o.x + o.w);
        let y1 = (self.y + self.h).max(o.y + o.h);
        IRect::new(x0, y0, x1 - x0, y1 - y0)
    }

    /// The same rectangle expressed relative to `origin`'s top-left corner.
    pub fn relative_to(&self, origin: &IRect) -> IRect {
        IRect::new(self.x - origin.x, self.y - origin.y, self.w, self.h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn otb_centre_and_iou() {
        let b = BBox::new(1.0, 1.0, 10.0, 20.0);
        assert_eq!(b.centre(), (5.5, 10.5));
        assert_eq!(b.iou(&b), 1.0);
        let c = BBox::new(6.0, 1.0, 10.0, 20.0);
        assert!((b.iou(&c) - 50.0 / 150.0).abs() < 1e-12);
        assert_eq!(b.iou(&BBox::new(100.0, 100.0, 5.0, 5.0)), 0.0);
        let r = b.to_irect();
        assert_eq!(r, IRect::new(0, 0, 10, 20));
        assert_eq!(BBox::from_irect(&r), b);
        let (cx, cy) = b.centre();
        assert_eq!(BBox::from_centre(cx, cy, 10.0, 20.0), b);
    }
}
