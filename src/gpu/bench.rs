//! GPU figures (`covtrack gpu-bench`) per feature set and region size on a synthetic
//! frame: per-stage kernel times, upload/readback, windows/s, end-to-end frames/s, and
//! the achieved bandwidth of the integral pass as a fraction of a plain device buffer
//! copy. (Tracking throughput per backend is `covtrack bench --backend gpu`.)

use super::engine::{GpuEngine, StageTimes};
use crate::engine::{CovEngine, WindowBatch};
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use crate::geometry::IRect;
use crate::image::Frame;
use std::time::{Duration, Instant};

/// What `gpu-bench` measures: frame size `WxH`, region sides, grid step, repetitions
/// (the best is reported), Table 1 set names (all when `None`), JSON output.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// Frame size WxH (synthetic, deterministic noise + gradients).
    pub frame: String,
    /// Region sides in px (square search regions = 2x the box), comma separated.
    pub regions: String,
    /// Candidate grid step, px.
    pub step: u32,
    /// Repetitions per case (best is reported).
    pub repeat: usize,
    /// Only these feature sets (Table 1 names, comma separated); default all five.
    pub sets: Option<String>,
    pub json: Option<std::path::PathBuf>,
}

/// Deterministic test frame: smooth gradients plus hashed noise.
pub fn synthetic_frame(w: u32, h: u32, seed: u64) -> Frame {
    let mut rgb = Vec::with_capacity((w * h * 3) as usize);
    let mut s = seed;
    for y in 0..h {
        for x in 0..w {
            for c in 0..3u32 {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let noise = (s >> 59) as u32; // 0..31
                let base = (x * (c + 1) + y * (3 - c)) % 224;
                rgb.push((base + noise) as u8);
            }
        }
    }
    Frame::new(w, h, rgb)
}

/// Every window of a 3-scale step-`step` grid of boxes half the region's side.
pub fn region_windows(region: IRect, step: u32) -> Vec<IRect> {
    let mut v = Vec::new();
    let step = step.max(1) as i32;
    for s in [0.95, 1.0, 1.05] {
        let ww = ((region.w as f64 / 2.0) * s).round().max(2.0) as i32;
        let wh = ((region.h as f64 / 2.0) * s).round().max(2.0) as i32;
        let mut y = 0;
        while y + wh <= region.h {
            let mut x = 0;
            while x + ww <= region.w {
                v.push(IRect::new(region.x + x, region.y + y, ww, wh));
                x += step;
            }
            y += step;
        }
    }
    v
}

#[derive(serde::Serialize)]
struct Row {
    set: String,
    d: usize,
    region: String,
    windows: usize,
    upload_ms: f64,
    features_ms: f64,
    integral_ms: f64,
    windows_ms: f64,
    readback_ms: f64,
    end_to_end_ms: f64,
    frames_per_s: f64,
    windows_per_s: f64,
    integral_gb_s: f64,
    copy_gb_s: f64,
    integral_fraction_of_copy: f64,
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

pub fn run(a: &BenchOptions) -> Result<()> {
    let (fw, fh) = a
        .frame
        .split_once('x')
        .and_then(|(w, h)| Some((w.trim().parse::<u32>().ok()?, h.trim().parse::<u32>().ok()?)))
        .filter(|(w, h)| *w >= 4 && *h >= 4)
        .ok_or_else(|| Error::input(format!("--frame '{}' must be WxH, at least 4x4", a.frame)))?;
    let sides = a
        .regions
        .split(',')
        .map(|s| {
            s.trim()
                .parse::<i32>()
                .ok()
                .filter(|v| *v >= 4)
                .ok_or_else(|| Error::input(format!("bad region side '{s}' in --regions (>= 4)")))
        })
        .collect::<Result<Vec<_>>>()?;
    let mut sets = FeatureSet::table1();
    if let Some(want) = &a.sets {
        let names: Vec<&str> = want.split(',').map(str::trim).collect();
        sets.retain(|(n, _)| names.iter().any(|w| w.eq_ignore_ascii_case(n)));
        if sets.is_empty() {
            return Err(Error::input(format!("--sets '{want}' names none of RGBXY,+Ix,Iy,+Ixx,Iyy,+Mag,+Dir")));
        }
    }
    let frame = synthetic_frame(fw, fh, 1);
    let mut eng = GpuEngine::new()?;
    println!("gpu-bench: {} on a {fw}x{fh} frame, step {}, scales 0.95,1,1.05", eng.device(), a.step);
    println!(
        "{:<9} {:>2} {:>8} {:>7} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>8} {:>10} {:>8} {:>8} {:>6}",
        "set",
        "d",
        "region",
        "windows",
        "upl ms",
        "feat ms",
        "integ ms",
        "win ms",
        "read ms",
        "e2e ms",
        "fr/s",
        "windows/s",
        "int GB/s",
        "cpy GB/s",
        "frac"
    );
    let mut rows = Vec::new();
    for &side in &sides {
        let side_w = side.min(fw as i32);
        let side_h = side.min(fh as i32);
        let region = IRect::new((fw as i32 - side_w) / 2, (fh as i32 - side_h) / 2, side_w, side_h);
        let windows = region_windows(region, a.step);
        for (name, set) in &sets {
            let batch = WindowBatch { region, windows: windows.clone(), sub: *set };
            let mut best = StageTimes { upload: Duration::MAX, ..Default::default() };
            eng.set_profiling(true);
            for _ in 0..a.repeat.max(1) {
                eng.covariances(&frame, *set, std::slice::from_ref(&batch))?;
                if eng.last_times.total() < best.total() {
                    best = eng.last_times;
                }
            }
            eng.set_profiling(false);
            let mut e2e = Duration::MAX;
            for _ in 0..a.repeat.max(1) {
                let t = Instant::now();
                eng.covariances(&frame, *set, std::slice::from_ref(&batch))?;
                e2e = e2e.min(t.elapsed());
            }
            let ibytes = GpuEngine::integral_pass_bytes(region, set.len());
            let s = (set.len() + set.len() * (set.len() + 1) / 2) as u64;
            let sums = 8 * s * (region.w as u64 + 1) * (region.h as u64 + 1);
            let ct = eng.copy_time(sums, a.repeat)?;
            let copy_bw = 2.0 * sums as f64 / ct.as_secs_f64();
            let int_bw = ibytes as f64 / best.integral.as_secs_f64();
            let r = Row {
                set: name.to_string(),
                d: set.len(),
                region: format!("{}x{}", region.w, region.h),
                windows: windows.len(),
                upload_ms: ms(best.upload),
                features_ms: ms(best.features),
                integral_ms: ms(best.integral),
                windows_ms: ms(best.windows),
                readback_ms: ms(best.readback),
                end_to_end_ms: ms(e2e),
                frames_per_s: 1.0 / e2e.as_secs_f64(),
                windows_per_s: windows.len() as f64 / e2e.as_secs_f64(),
                integral_gb_s: int_bw / 1e9,
                copy_gb_s: copy_bw / 1e9,
                integral_fraction_of_copy: int_bw / copy_bw,
            };
            println!(
                "{:<9} {:>2} {:>8} {:>7} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>9.3} {:>8.1} {:>10.3e} {:>8.2} {:>8.2} {:>6.2}",
                r.set, r.d, r.region, r.windows, r.upload_ms, r.features_ms, r.integral_ms, r.windows_ms, r.readback_ms, r.end_to_end_ms,
                r.frames_per_s, r.windows_per_s, r.integral_gb_s, r.copy_gb_s, r.integral_fraction_of_copy
            );
            rows.push(r);
        }
    }
    println!("(stage times: each stage submitted and awaited alone; e2e: one submission incl. upload and readback)");
    if let Some(p) = &a.json {
        let s = serde_json::to_string_pretty(&rows)?;
        std::fs::write(p, s).map_err(|e| Error::io(p, e))?;
    }
    Ok(())
}
