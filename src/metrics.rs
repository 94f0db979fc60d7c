//! Accuracy metrics as the OTB toolkits compute them: centre location error (centre =
//! `x + (w-1)/2`), precision at 20 px (fraction of frames with error <= 20), success
//! AUC (mean over IoU thresholds 0, 0.05, ..., 1 of the fraction of frames with
//! IoU > t), TrackingNet's normalised precision (the centre error divided per axis by the
//! ground-truth box's width and height, its AUC over thresholds 0, 0.01, ..., 0.5 of the
//! fraction of frames within t), plus the original work's "accuracy" (mean centre
//! distance, px). Frames without a label are skipped.

use crate::geometry::BBox;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// labelled frames evaluated
    pub frames: usize,
    /// mean centre location error, px (the original work's "accuracy")
    pub mean_centre_error: f64,
    pub precision_at_20: f64,
    pub success_auc: f64,
    pub mean_iou: f64,
    /// TrackingNet's normalised precision AUC, see [`norm_centre_error`] (0 in reports
    /// written before it existed)
    #[serde(default)]
    pub norm_precision_auc: f64,
}

pub fn centre_error(a: &BBox, b: &BBox) -> f64 {
    let (ax, ay) = a.centre();
    let (bx, by) = b.centre();
    ((ax - bx).powi(2) + (ay - by).powi(2)).sqrt()
}

/// The centre error normalised by the ground-truth box `g`'s size per axis (TrackingNet):
/// the length of `((cx_r - cx_g) / w_g, (cy_r - cy_g) / h_g)`.
pub fn norm_centre_error(r: &BBox, g: &BBox) -> f64 {
    let (rx, ry) = r.centre();
    let (gx, gy) = g.centre();
    (((rx - gx) / g.w).powi(2) + ((ry - gy) / g.h).powi(2)).sqrt()
}

/// Normalised-precision thresholds 0, 0.01, ..., 0.5 (51, as TrackingNet's toolkit).
pub fn norm_precision_thresholds() -> Vec<f64> {
    (0..=50).map(|i| i as f64 / 100.0).collect()
}

/// Success thresholds 0, 0.05, ..., 1.
pub fn success_thresholds() -> Vec<f64> {
    (0..=20).map(|i| i as f64 * 0.05).collect()
}

/// Per labelled frame: centre error, IoU and normalised centre error (a missing or
/// invalid result box is a total miss: infinite errors, IoU 0). What [`evaluate`] and
/// [`curves`] both count.
struct PerFrame {
    errs: Vec<f64>,
    ious: Vec<f64>,
    norm: Vec<f64>,
}

fn per_frame(results: &[Option<BBox>], gt: &[Option<BBox>]) -> PerFrame {
    let mut p = PerFrame { errs: Vec::new(), ious: Vec::new(), norm: Vec::new() };
    for (r, g) in results.iter().zip(gt) {
        let Some(g) = g else { continue };
        match r {
            Some(r) if r.is_valid() => {
                p.errs.push(centre_error(r, g));
                p.ious.push(r.iou(g));
                p.norm.push(norm_centre_error(r, g));
            }
            _ => {
                p.errs.push(f64::INFINITY);
                p.norm.push(f64::INFINITY);
                p.ious.push(0.0);
            }
        }
    }
    p
}

/// Metrics of `results` against `gt` (same length; unlabelled ground truth skipped, and
/// a missing result box counts as a total miss).
pub fn evaluate(results: &[Option<BBox>], gt: &[Option<BBox>]) -> Metrics {
    let PerFrame { errs, ious, norm } = per_frame(results, gt);
    let n = errs.len();
    if n == 0 {
        return Metrics::default();
    }
    let finite: Vec<f64> = errs.iter().copied().filter(|e| e.is_finite()).collect();
    let mean_centre_error =
        if finite.is_empty() { f64::INFINITY } else { finite.iter().sum::<f64>() / finite.len() as f64 };
    let precision_at_20 = errs.iter().filter(|&&e| e <= 20.0).count() as f64 / n as f64;
    let ths = success_thresholds();
    let success_auc =
        ths.iter().map(|&t| ious.iter().filter(|&&v| v > t).count() as f64 / n as f64).sum::<f64>() / ths.len() as f64;
    let nths = norm_precision_thresholds();
    let norm_precision_auc =
        nths.iter().map(|&t| norm.iter().filter(|&&d| d <= t).count() as f64 / n as f64).sum::<f64>()
            / nths.len() as f64;
    Metrics {
        frames: n,
        norm_precision_auc,
        mean_centre_error,
        precision_at_20,
        success_auc,
        mean_iou: ious.iter().sum::<f64>() / n as f64,
    }
}

/// Precision-plot thresholds 0, 1, ..., 50 px (as the OTB toolkits draw the plot).
pub fn precision_thresholds() -> Vec<f64> {
    (0..=50).map(f64::from).collect()
}

/// The curves the OTB plots draw for one sequence: the fraction of labelled frames with
/// IoU > t at each of [`success_thresholds`] (its mean is [`Metrics::success_auc`]) and
/// with centre error <= t px at each of [`precision_thresholds`] (at 20 px:
/// [`Metrics::precision_at_20`]). Frames are counted as [`evaluate`] counts them (a
/// missing or invalid result box is a total miss); empty for no labelled frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Curves {
    pub success: Vec<f64>,
    pub precision: Vec<f64>,
}

pub fn curves(results: &[Option<BBox>], gt: &[Option<BBox>]) -> Curves {
    let PerFrame { errs, ious, .. } = per_frame(results, gt);
    let n = errs.len() as f64;
    if errs.is_empty() {
        return Curves::default();
    }
    Curves {
        success: success_thresholds().iter().map(|&t| ious.iter().filter(|&&v| v > t).count() as f64 / n).collect(),
        precision: precision_thresholds()
            .iter()
            .map(|&t| errs.iter().filter(|&&e| e <= t).count() as f64 / n)
            .collect(),
    }
}

/// The median of `v` (0 for none): the middle value, or the mean of the two middle ones.
pub fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_and_shifted() {
        let g: Vec<Option<BBox>> = (0..10).map(|i| Some(BBox::new(10.0 + i as f64, 10.0, 20.0, 20.0))).collect();
        let m = evaluate(&g, &g);
        assert_eq!(m.frames, 10);
        assert_eq!(m.mean_centre_error, 0.0);
        assert_eq!(m.precision_at_20, 1.0);
        // IoU = 1 > t for all thresholds except t = 1 -> 20/21
        assert!((m.success_auc - 20.0 / 21.0).abs() < 1e-12);
        // shift by 30 px: no overlap, all misses
        let r: Vec<Option<BBox>> = g.iter().map(|b| b.map(|b| BBox::new(b.x + 30.0, b.y, b.w, b.h))).collect();
        let m = evaluate(&r, &g);
        assert_eq!(m.precision_at_20, 0.0);
        assert!((m.mean_centre_error - 30.0).abs() < 1e-12);
        assert!((m.success_auc - 0.0).abs() < 1e-12);
        // unlabelled frames skipped
        let mut g2 = g.clone();
        g2[0] = None;
        assert_eq!(evaluate(&g, &g2).frames, 9);
    }

    #[test]
    fn curves_agree_with_the_metrics() {
        let g: Vec<Option<BBox>> = (0..12).map(|i| Some(BBox::new(10.0 + i as f64, 10.0, 20.0, 20.0))).collect();
        // shifts 0, 3, 6, ... px along x; one frame unlabelled, one result missing
        let mut r: Vec<Option<BBox>> =
            g.iter().enumerate().map(|(i, b)| b.map(|b| BBox::new(b.x + 3.0 * i as f64, b.y, b.w, b.h))).collect();
        r[5] = None;
        let mut g2 = g.clone();
        g2[2] = None;
        let m = evaluate(&r, &g2);
        let c = curves(&r, &g2);
        assert_eq!(c.success.len(), 21);
        assert_eq!(c.precision.len(), 51);
        let mean = c.success.iter().sum::<f64>() / 21.0;
        assert!((mean - m.success_auc).abs() < 1e-12, "{mean} vs {}", m.success_auc);
        assert_eq!(c.precision[20], m.precision_at_20);
        // non-increasing in the overlap threshold, non-decreasing in the error threshold
        assert!(c.success.windows(2).all(|w| w[1] <= w[0]));
        assert!(c.precision.windows(2).all(|w| w[1] >= w[0]));
        // 11 labelled frames, one missing: at most 10/11 within any distance
        assert_eq!(c.precision[50], 10.0 / 11.0);
        assert_eq!(curves(&r, &[None; 12]), Curves::default());
    }

    #[test]
    fn normalised_precision_by_hand() {
        // ground truth 20 x 10; results shifted by (2, 0), (0, 3), (6, 8) px, and one missing:
        // normalised distances 0.1, 0.3, |(0.3, 0.8)| = 0.8544, infinity
        let g = BBox::new(11.0, 21.0, 20.0, 10.0);
        let gt = vec![Some(g); 4];
        let r = vec![
            Some(BBox::new(13.0, 21.0, 20.0, 10.0)),
            Some(BBox::new(11.0, 24.0, 20.0, 10.0)),
            Some(BBox::new(17.0, 29.0, 20.0, 10.0)),
            None,
        ];
        assert!((norm_centre_error(r[2].as_ref().unwrap(), &g) - (0.09f64 + 0.64).sqrt()).abs() < 1e-12);
        let m = evaluate(&r, &gt);
        // thresholds 0.00..0.50: 0.1 is within 41 of the 51 (t >= 0.10), 0.3 within 21
        // (t >= 0.30), the others within none -> (41 + 21) / (4 * 51)
        assert!((m.norm_precision_auc - 62.0 / 204.0).abs() < 1e-12, "{}", m.norm_precision_auc);
        // a perfect result is within every threshold
        assert!((evaluate(&gt, &gt).norm_precision_auc - 1.0).abs() < 1e-12);
        // a report written before the field existed still loads
        let old = r#"{"frames":3,"mean_centre_error":1.0,"precision_at_20":1.0,"success_auc":0.5,"mean_iou":0.6}"#;
        let m: Metrics = serde_json::from_str(old).unwrap();
        assert_eq!(m.norm_precision_auc, 0.0);
    }
}
