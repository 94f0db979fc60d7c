//! Search geometry of the improved tracker: one frame's search plan ([`Search`]: window
//! size, coarse grid, the regions its windows lie in, the fine windows), window grids,
//! windows centred at a point, unions of windows, and how far the local descent after
//! the fine grid may move.

use crate::engine::WindowBatch;
use crate::geometry::IRect;

/// Continuous centre of `r`.
#[inline]
pub(super) fn rect_centre(r: &IRect) -> (f64, f64) {
    (r.x as f64 + r.w as f64 / 2.0, r.y as f64 + r.h as f64 / 2.0)
}

/// Window of size `ww x wh` centred (as near as integers allow) at `c`, inside `frame`.
pub(super) fn window_at(frame: &IRect, c: (f64, f64), ww: i32, wh: i32) -> IRect {
    let ww = ww.clamp(2, frame.w);
    let wh = wh.clamp(2, frame.h);
    let x = ((c.0 - ww as f64 / 2.0).round() as i32).clamp(0, frame.w - ww);
    let y = ((c.1 - wh as f64 / 2.0).round() as i32).clamp(0, frame.h - wh);
    IRect::new(x, y, ww, wh)
}

/// Grid of `ww x wh` windows with steps `sx, sy` centred in `region` (which holds one).
pub(super) fn grid(region: &IRect, ww: i32, wh: i32, sx: i32, sy: i32) -> Vec<IRect> {
    let nx = (region.w - ww) / sx + 1;
    let ny = (region.h - wh) / sy + 1;
    let ox = region.x + (region.w - ww - (nx - 1) * sx) / 2;
    let oy = region.y + (region.h - wh - (ny - 1) * sy) / 2;
    let mut v = Vec::with_capacity((nx * ny) as usize);
    for j in 0..ny {
        for i in 0..nx {
            v.push(IRect::new(ox + i * sx, oy + j * sy, ww, wh));
        }
    }
    v
}

/// Smallest rectangle holding every window of `ws` (not empty).
pub(super) fn union_all(ws: &[IRect]) -> IRect {
    ws.iter().skip(1).fold(ws[0], |a, b| a.union(b))
}

/// Most 1 px moves of the local descent after the fine grid.
pub(super) const REFINE_MOVES: usize = 4;

/// One frame's search geometry in working px: the frame's bounds, the fine step, the
/// window size, the coarse grid (its steps and windows) and the region every window of
/// the frame lies in (the batch's).
pub(super) struct Search {
    pub(super) bounds: IRect,
    /// fine grid step
    pub(super) fs: i32,
    /// window size (the current box)
    pub(super) ww: i32,
    pub(super) wh: i32,
    /// coarse grid steps
    pub(super) sx: i32,
    pub(super) sy: i32,
    /// how far the largest scale's window reaches past the current one, per side
    pub(super) gx: i32,
    pub(super) gy: i32,
    /// the coarse grid's windows over the region all of this frame's windows lie in
    pub(super) batch: WindowBatch,
}

impl Search {
    /// Moves the plan into the coordinates of `crop` (which holds the batch's region):
    /// its windows and region shifted by the crop's corner, its bounds the crop's size
    /// (the enlarged working frame is made only over the crop).
    pub(super) fn localise(&mut self, crop: &IRect) {
        let (dx, dy) = (crop.x, crop.y);
        self.bounds = IRect::new(0, 0, crop.w, crop.h);
        let r = &mut self.batch.region;
        (r.x, r.y) = (r.x - dx, r.y - dy);
        for w in &mut self.batch.windows {
            (w.x, w.y) = (w.x - dx, w.y - dy);
        }
    }

    /// The fine stage's windows: positions `fs` px apart within half a coarse step of
    /// each coarse maximum in `tops`, sorted and without repeats; and the region the rest
    /// of the frame's windows lie in (these, the descent's reach and the scales' growth).
    pub(super) fn fine_windows(&self, tops: &[IRect]) -> (Vec<IRect>, IRect) {
        let (bounds, fs, ww, wh) = (&self.bounds, self.fs, self.ww, self.wh);
        let mut fine: Vec<IRect> = Vec::new();
        // the best position lies within half a coarse step of a coarse maximum
        let (kx, ky) = ((self.sx + 1) / 2 / fs, (self.sy + 1) / 2 / fs);
        for t in tops {
            for j in -ky..=ky {
                for i in -kx..=kx {
                    let x = (t.x + i * fs).clamp(0, bounds.w - ww);
                    let y = (t.y + j * fs).clamp(0, bounds.h - wh);
                    fine.push(IRect::new(x, y, ww, wh));
                }
            }
        }
        fine.sort_by_key(|r| (r.y, r.x));
        fine.dedup();
        // the rest of the frame's windows lie within the fine windows, the local
        // descent's reach and the scales' growth: one integral tensor over that (the
        // coarse grid's, over the search region, is built only at its windows' corners)
        let fu = union_all(&fine);
        let (fx, fy) = (REFINE_MOVES as i32 + self.gx + 1, REFINE_MOVES as i32 + self.gy + 1);
        let fine_region = IRect::new(fu.x - fx, fu.y - fy, fu.w + 2 * fx, fu.h + 2 * fy).intersect(bounds);
        (fine, fine_region)
    }
}
