//! Preset planning (the original work's simulation): how many preset positions cover a
//! pan x tilt range at each zoom level with a given overlap, from the field of view at
//! zoom 1 and the zoom law (FOV(m) = 2 atan(tan(FOV1 / 2) / m)); the total against the
//! camera's preset limit; a PNG of the layout (one panel per zoom level, each labelled
//! with its zoom and preset count in the overlays' built-in bitmap font, so no font file
//! is needed).

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PlanInput {
    /// pan range covered, degrees (min, max)
    pub pan: (f64, f64),
    pub tilt: (f64, f64),
    /// horizontal and vertical FOV at zoom 1, degrees
    pub hfov1: f64,
    pub vfov1: f64,
    /// magnifications of the zoom levels
    pub mags: Vec<f64>,
    /// overlap of neighbouring views, fraction of the view
    pub overlap: f64,
    pub limit: usize,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Level {
    pub mag: f64,
    pub hfov: f64,
    pub vfov: f64,
    pub n_pan: usize,
    pub n_tilt: usize,
    pub presets: usize,
    /// view centres (pan, tilt)
    pub centres: Vec<(f64, f64)>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Plan {
    pub levels: Vec<Level>,
    pub total: usize,
    pub limit: usize,
    pub fits: bool,
}

pub fn fov(fov1: f64, mag: f64) -> f64 {
    2.0 * ((fov1.to_radians() / 2.0).tan() / mag).atan().to_degrees()
}

/// Views of width `f` with overlap `o` covering `[a, b]`: count and centres.
fn cover(a: f64, b: f64, f: f64, o: f64) -> Vec<f64> {
    let span = b - a;
    if span <= f {
        return vec![(a + b) / 2.0];
    }
    let step = f * (1.0 - o);
    let n = ((span - f) / step - 1e-9).ceil() as usize + 1;
    // spread evenly so that the first and last views touch the ends
    let first = a + f / 2.0;
    let last = b - f / 2.0;
    (0..n).map(|i| first + (last - first) * i as f64 / (n - 1) as f64).collect()
}

pub fn plan(p: &PlanInput) -> Result<Plan> {
    if !(p.pan.1 > p.pan.0 && p.tilt.1 > p.tilt.0) {
        return Err(Error::input(format!(
            "pan range {:?} and tilt range {:?} must be (min, max) with min < max",
            p.pan, p.tilt
        )));
    }
    if !(p.hfov1 > 0.0 && p.hfov1 < 180.0 && p.vfov1 > 0.0 && p.vfov1 < 180.0) {
        return Err(Error::input(format!("fields of view {} x {} must be in (0, 180) degrees", p.hfov1, p.vfov1)));
    }
    if !(0.0..0.95).contains(&p.overlap) {
        return Err(Error::input(format!("overlap {} must be in [0, 0.95)", p.overlap)));
    }
    if p.mags.is_empty() || p.mags.iter().any(|m| !(*m >= 1.0)) {
        return Err(Error::input(format!("zoom magnifications {:?} must be >= 1", p.mags)));
    }
    let levels: Vec<Level> = p
        .mags
        .iter()
        .map(|&m| {
            let (hf, vf) = (fov(p.hfov1, m), fov(p.vfov1, m));
            let ps = cover(p.pan.0, p.pan.1, hf, p.overlap);
            let ts = cover(p.tilt.0, p.tilt.1, vf, p.overlap);
            let centres = ts.iter().flat_map(|&t| ps.iter().map(move |&q| (q, t))).collect::<Vec<_>>();
            Level { mag: m, hfov: hf, vfov: vf, n_pan: ps.len(), n_tilt: ts.len(), presets: centres.len(), centres }
        })
        .collect();
    let total = levels.iter().map(|l| l.presets).sum();
    Ok(Plan { levels, total, limit: p.limit, fits: total <= p.limit })
}

/// The label of a level's panel: `ZOOM 2X: 12 PRESETS`.
pub fn panel_label(lvl: &Level) -> String {
    format!("ZOOM {}X: {} PRESET{}", lvl.mag, lvl.presets, if lvl.presets == 1 { "" } else { "S" })
}

/// One panel per level (left to right), each view a translucent rectangle, the range
/// in black, the panel's [`panel_label`] above.
pub fn draw_png(p: &PlanInput, plan: &Plan, out: &Path) -> Result<()> {
    use plotters::prelude::*;
    let n = plan.levels.len().max(1) as u32;
    let (pw, ph) = (360u32, 240u32);
    let mut buf = vec![0u8; (pw * n * ph * 3) as usize];
    let err = |e: String| Error::file(out, None, format!("drawing the preset layout: {e}"));
    {
        let root = BitMapBackend::with_buffer(&mut buf, (pw * n, ph)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let panels = root.split_evenly((1, n as usize));
        let margin = 12.0;
        let top = 24.0;
        for (lvl, area) in plan.levels.iter().zip(panels) {
            let (w, h) = (pw as f64 - 2.0 * margin, ph as f64 - top - margin);
            let px0 = p.pan.0 - lvl.hfov;
            let px1 = p.pan.1 + lvl.hfov;
            let ty0 = p.tilt.0 - lvl.vfov;
            let ty1 = p.tilt.1 + lvl.vfov;
            let map = |pan: f64, tilt: f64| -> (i32, i32) {
                ((margin + (pan - px0) / (px1 - px0) * w) as i32, (top + (ty1 - tilt) / (ty1 - ty0) * h) as i32)
            };
            for (i, &(c_p, c_t)) in lvl.centres.iter().enumerate() {
                let a = map(c_p - lvl.hfov / 2.0, c_t + lvl.vfov / 2.0);
                let b = map(c_p + lvl.hfov / 2.0, c_t - lvl.vfov / 2.0);
                let col = Palette99::pick(i).mix(0.25);
                area.draw(&Rectangle::new([a, b], col.filled())).map_err(|e| err(e.to_string()))?;
                area.draw(&Rectangle::new([a, b], BLUE.mix(0.6).stroke_width(1))).map_err(|e| err(e.to_string()))?;
            }
            let a = map(p.pan.0, p.tilt.1);
            let b = map(p.pan.1, p.tilt.0);
            area.draw(&Rectangle::new([a, b], BLACK.stroke_width(2))).map_err(|e| err(e.to_string()))?;
            area.draw(&Rectangle::new(
                [(0, 0), (pw as i32 - 1, ph as i32 - 1)],
                RGBColor(200, 200, 200).stroke_width(1),
            ))
            .map_err(|e| err(e.to_string()))?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    let mut img = image::RgbImage::from_raw(pw * n, ph, buf).ok_or_else(|| err("buffer size".into()))?;
    for (i, lvl) in plan.levels.iter().enumerate() {
        crate::overlay::draw_text(&mut img, (i as u32 * pw) as i32 + 8, 8, &panel_label(lvl), 1, [0, 0, 0]);
    }
    img.save(out).map_err(|e| err(e.to_string()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panels_are_labelled() {
        let p = PlanInput {
            pan: (-90.0, 90.0),
            tilt: (-45.0, 0.0),
            hfov1: 55.0,
            vfov1: 31.0,
            mags: vec![1.0, 4.0],
            overlap: 0.2,
            limit: 256,
        };
        let plan = plan(&p).unwrap();
        assert_eq!(panel_label(&plan.levels[0]), format!("ZOOM 1X: {} PRESETS", plan.levels[0].presets));
        let dir = std::env::temp_dir().join(format!("covtrack-presets-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("p.png");
        draw_png(&p, &plan, &out).unwrap();
        let img = image::open(&out).unwrap().to_rgb8();
        std::fs::remove_dir_all(&dir).ok();
        assert_eq!(img.width(), 720);
        // each panel's label strip (8..15 px from the top, where nothing else is drawn)
        // holds the label's black pixels, as the font draws them
        for (i, lvl) in plan.levels.iter().enumerate() {
            let mut want = image::RgbImage::from_pixel(360, 8, image::Rgb([255, 255, 255]));
            crate::overlay::draw_text(&mut want, 8, 0, &panel_label(lvl), 1, [0, 0, 0]);
            let (tw, _) = crate::overlay::text_size(&panel_label(lvl), 1);
            for y in 0..7 {
                for x in 8..8 + tw {
                    let got = img.get_pixel(i as u32 * 360 + x, 8 + y).0 == [0, 0, 0];
                    let exp = want.get_pixel(x, y).0 == [0, 0, 0];
                    assert_eq!(got, exp, "panel {i} label pixel ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn cover_counts() {
        // 100 deg with 30 deg views and no overlap: ceil(70/30)+1 = 4 views
        assert_eq!(cover(0.0, 100.0, 30.0, 0.0).len(), 4);
        // views no wider than the step leave no gaps
        let c = cover(0.0, 100.0, 30.0, 0.2);
        for w in c.windows(2) {
            assert!(w[1] - w[0] <= 30.0 * 0.8 + 1e-9);
        }
        assert_eq!(cover(0.0, 10.0, 30.0, 0.2), vec![5.0]);
        assert!((fov(60.0, 1.0) - 60.0).abs() < 1e-9);
        assert!((fov(60.0, 2.0) - 2.0 * (30f64.to_radians().tan() / 2.0).atan().to_degrees()).abs() < 1e-9);
    }
}
