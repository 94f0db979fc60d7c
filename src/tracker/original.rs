//! The reference tracker (`Mode::Original`), as in the original
//! work: the model is the descriptor of the initial box, kept forever; the next centre
//! is predicted from past centres (linear from the last two, or a 2nd-order polynomial
//! fit of the last four); a search region of `search_factor` x the last box is laid
//! around the prediction; candidate windows on a grid of `step` px at three scales
//! (smaller, same, larger) are compared with the model and the closest one wins.
//! Ties go to the first candidate in scan order, so results do not depend on threads.

use super::config::{Predict, TrackerConfig};
use crate::distance::Model;
use crate::engine::{CovEngine, WindowBatch};
use crate::error::{Error, Result};
use crate::geometry::{BBox, IRect};
use crate::image::Frame;

/// Predicts the next centre from past centres (oldest first).
pub fn predict_centre(hist: &[(f64, f64)], p: Predict) -> (f64, f64) {
    let n = hist.len();
    let last = hist[n - 1];
    match p {
        Predict::None => last,
        Predict::Linear if n >= 2 => {
            let prev = hist[n - 2];
            (2.0 * last.0 - prev.0, 2.0 * last.1 - prev.1)
        }
        Predict::Poly2 if n >= 4 => {
            // fit c(t) = a + b t + c t^2 at t = -3..0, evaluate at t = 1
            let ts = [-3.0f64, -2.0, -1.0, 0.0];
            let fit = |vals: [f64; 4]| -> f64 {
                let mut ata = nalgebra::Matrix3::<f64>::zeros();
                let mut atb = nalgebra::Vector3::<f64>::zeros();
                for (t, v) in ts.iter().zip(vals) {
                    let row = nalgebra::Vector3::new(1.0, *t, t * t);
                    ata += row * row.transpose();
                    atb += row * v;
                }
                let c = ata.lu().solve(&atb).unwrap();
                c[0] + c[1] + c[2]
            };
            let h = &hist[n - 4..];
            (fit([h[0].0, h[1].0, h[2].0, h[3].0]), fit([h[0].1, h[1].1, h[2].1, h[3].1]))
        }
        Predict::Poly2 => predict_centre(hist, Predict::Linear),
        Predict::Linear => last,
    }
}

/// Smallest window side and area allowed for `d` features (a covariance of `d`
/// features needs more than `d + 1` samples to be full rank).
pub fn min_window_ok(w: i32, h: i32, d: usize) -> bool {
    w >= 2 && h >= 2 && (w as i64 * h as i64) > d as i64 + 1
}

/// Validates and clips an initial box against the frame.
pub fn validate_box(b: &BBox, frame: &Frame, d: usize) -> Result<IRect> {
    if !b.is_valid() {
        return Err(Error::input(format!("box {} has zero or invalid size", b.format())));
    }
    let r = b.to_irect();
    let c = r.intersect(&frame.bounds());
    if c.area() == 0 {
        return Err(Error::input(format!(
            "box {} lies outside the {}x{} image",
            b.format(),
            frame.width,
            frame.height
        )));
    }
    if !min_window_ok(c.w, c.h, d) {
        return Err(Error::input(format!(
            "box {} ({}x{} px inside the image) is too small for a descriptor of {} features (needs more than {} pixels, at least 2x2)",
            b.format(),
            c.w,
            c.h,
            d,
            d + 1
        )));
    }
    Ok(c)
}

/// Candidate windows for a search: a grid of `step` px at each scale, inside `region`
/// (expanded if needed so that at least one window of each scale fits), clipped to the
/// frame. Returns the region the windows span, the windows in scan order, and each
/// window's scale factor. Scales that round to the same window size are searched once,
/// attributed to the factor closest to 1 (so small boxes do not drift in size).
pub fn candidate_windows(
    frame: &IRect,
    centre: (f64, f64),
    size: (f64, f64),
    cfg: &TrackerConfig,
    d: usize,
) -> (IRect, Vec<IRect>, Vec<f64>) {
    let (w, h) = size;
    let sw = (w * cfg.search_factor).round().max(1.0);
    let sh = (h * cfg.search_factor).round().max(1.0);
    let search = BBox::from_centre(centre.0, centre.1, sw, sh).to_irect().intersect(frame);
    let mut span: Option<IRect> = None;
    let step = cfg.step.max(1) as i32;
    let size_of = |s: f64| {
        let mut ww = ((w * s).round() as i32).clamp(2, frame.w);
        let mut wh = ((h * s).round() as i32).clamp(2, frame.h);
        if !min_window_ok(ww, wh, d) {
            ww = ww.max(((d + 2) as f64).sqrt().ceil() as i32).min(frame.w);
            wh = wh.max(((d + 2) as f64).sqrt().ceil() as i32).min(frame.h);
        }
        (ww, wh)
    };
    // each scale's grid first (so the windows are allocated once), then the windows
    let sizes: Vec<(i32, i32)> = cfg.scales.iter().map(|&s| size_of(s)).collect();
    let mut grids = Vec::with_capacity(cfg.scales.len());
    for (si, &s) in cfg.scales.iter().enumerate() {
        let (ww, wh) = sizes[si];
        let dup = cfg.scales.iter().enumerate().any(|(sj, &t)| {
            sj != si
                && sizes[sj] == (ww, wh)
                && ((t - 1.0).abs() < (s - 1.0).abs() || ((t - 1.0).abs() == (s - 1.0).abs() && sj < si))
        });
        if dup {
            continue;
        }
        // region for this scale: the search region grown to hold one window, in frame
        let mut r = search;
        if r.w < ww {
            let cx = r.x + r.w / 2;
            r.x = (cx - ww / 2).clamp(0, frame.w - ww);
            r.w = ww;
        }
        if r.h < wh {
            let cy = r.y + r.h / 2;
            r.y = (cy - wh / 2).clamp(0, frame.h - wh);
            r.h = wh;
        }
        let nx = (r.w - ww) / step + 1;
        let ny = (r.h - wh) / step + 1;
        // centre the grid inside the region
        let ox = r.x + (r.w - ww - (nx - 1) * step) / 2;
        let oy = r.y + (r.h - wh - (ny - 1) * step) / 2;
        grids.push((s, ww, wh, nx, ny, ox, oy));
        span = Some(match span {
            None => r,
            Some(s) => s.union(&r),
        });
    }
    let n: usize = grids.iter().map(|g| (g.3 * g.4) as usize).sum();
    let mut windows = Vec::with_capacity(n);
    let mut win_scales = Vec::with_capacity(n);
    for &(s, ww, wh, nx, ny, ox, oy) in &grids {
        for j in 0..ny {
            for i in 0..nx {
                windows.push(IRect::new(ox + i * step, oy + j * step, ww, wh));
            }
        }
        win_scales.extend(std::iter::repeat_n(s, (nx * ny) as usize));
    }
    (span.unwrap(), windows, win_scales)
}

/// Index and value of the smallest finite distance; ties to the lowest index.
pub fn argmin(ds: &[f64]) -> Option<(usize, f64)> {
    let mut best: Option<(usize, f64)> = None;
    for (i, &d) in ds.iter().enumerate() {
        if d.is_nan() {
            continue;
        }
        if best.is_none_or(|(_, b)| d < b) {
            best = Some((i, d));
        }
    }
    best
}

/// State of the reference tracker (the original algorithm, kept bit for bit).
#[derive(Clone)]
pub(crate) struct OriginalState {
    pub(crate) model: Model,
    centres: Vec<(f64, f64)>,
    /// current box size (kept unrounded across scale steps)
    size: (f64, f64),
    pub(crate) bbox: BBox,
}

/// One frame's outcome of the reference tracker.
pub(crate) struct OriginalStep {
    pub(crate) bbox: BBox,
    pub(crate) distance: f64,
    pub(crate) candidates: usize,
}

impl OriginalState {
    /// Builds the model from `init` on the first frame.
    pub(crate) fn new(
        cfg: &TrackerConfig,
        engine: &mut dyn CovEngine,
        frame: &Frame,
        init: BBox,
    ) -> Result<OriginalState> {
        let d = cfg.features.len();
        let r = validate_box(&init, frame, d)?;
        let batch = WindowBatch { region: r, windows: vec![r], sub: cfg.features };
        let cov = engine.covariances(frame, cfg.features, &[batch])?.pop().unwrap().get(0);
        let model = Model::new(cfg.metric, cov);
        let bbox = BBox::from_irect(&r);
        Ok(OriginalState { model, centres: vec![bbox.centre()], size: (r.w as f64, r.h as f64), bbox })
    }

    /// Moves the track to `init` (as [`Self::new`] would place it), keeping the model.
    pub(crate) fn reseat(&mut self, cfg: &TrackerConfig, frame: &Frame, init: BBox) -> Result<()> {
        let r = validate_box(&init, frame, cfg.features.len())?;
        self.bbox = BBox::from_irect(&r);
        self.centres = vec![self.bbox.centre()];
        self.size = (r.w as f64, r.h as f64);
        Ok(())
    }

    /// Tracks one frame.
    pub(crate) fn step(
        &mut self,
        cfg: &TrackerConfig,
        engine: &mut dyn CovEngine,
        frame: &Frame,
    ) -> Result<OriginalStep> {
        let d = cfg.features.len();
        let bounds = frame.bounds();
        let mut c = predict_centre(&self.centres, cfg.predict);
        c.0 = c.0.clamp(1.0, frame.width as f64);
        c.1 = c.1.clamp(1.0, frame.height as f64);
        let (region, windows, scales) = candidate_windows(&bounds, c, self.size, cfg, d);
        let batch = WindowBatch { region, windows, sub: cfg.features };
        let ds = engine.score(frame, cfg.features, &batch, &self.model)?;
        let (bi, bd) = argmin(&ds).ok_or_else(|| Error::Tracking("no candidate window could be scored".into()))?;
        let win = batch.windows[bi];
        // keep the unrounded size of the winning scale
        let (sw, sh) = (self.size.0 * scales[bi], self.size.1 * scales[bi]);
        self.size = (sw.min(bounds.w as f64), sh.min(bounds.h as f64));
        self.bbox = BBox::from_irect(&win);
        self.centres.push(self.bbox.centre());
        if self.centres.len() > 8 {
            self.centres.remove(0);
        }
        Ok(OriginalStep { bbox: self.bbox, distance: bd, candidates: batch.windows.len() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn predictors() {
        let h = [(0.0, 0.0), (1.0, 2.0)];
        assert_eq!(predict_centre(&h, Predict::Linear), (2.0, 4.0));
        assert_eq!(predict_centre(&h, Predict::None), (1.0, 2.0));
        // quadratic motion x = t^2 is extrapolated exactly
        let q: Vec<(f64, f64)> = (0..4).map(|t| ((t * t) as f64, t as f64)).collect();
        let p = predict_centre(&q, Predict::Poly2);
        assert!((p.0 - 16.0).abs() < 1e-9 && (p.1 - 4.0).abs() < 1e-9, "{p:?}");
    }

    #[test]
    fn candidates_inside_region_and_frame() {
        let frame = IRect::new(0, 0, 100, 80);
        let cfg = TrackerConfig::default();
        let (region, ws, sc) = candidate_windows(&frame, (10.0, 10.0), (20.0, 30.0), &cfg, 11);
        assert_eq!(ws.len(), sc.len());
        assert!(!ws.is_empty());
        assert!(frame.contains_rect(&region));
        for w in &ws {
            assert!(region.contains_rect(w), "{w:?} outside {region:?}");
        }
        // three scales present
        let sizes: std::collections::BTreeSet<(i32, i32)> = ws.iter().map(|w| (w.w, w.h)).collect();
        assert_eq!(sizes.len(), 3);
        // a small box: 0.95 and 1.0 round to the same width; searched once, as scale 1
        // (10 x 0.95 = 9.5 rounds to 10, 10 x 1.05 = 10.5 to 11)
        let (_, ws, sc) = candidate_windows(&frame, (50.0, 40.0), (10.0, 10.0), &cfg, 3);
        assert!(ws.iter().any(|w| w.w == 10));
        assert!(ws.iter().zip(&sc).all(|(w, &s)| w.w != 10 || s == 1.0));
        let sizes: std::collections::BTreeSet<(i32, i32)> = ws.iter().map(|w| (w.w, w.h)).collect();
        assert_eq!(sizes.len(), 2, "{sizes:?}");
    }

    #[test]
    fn argmin_ties_to_first() {
        assert_eq!(argmin(&[3.0, 1.0, 1.0, f64::NAN]), Some((1, 1.0)));
        assert_eq!(argmin(&[f64::NAN]), None);
    }
}
