//! Tracker tests: the original mode's boxes are unchanged (regression baseline in
//! testdata/regression), the improved mode beats it on testdata/Crossing (and Couple),
//! its template term earns its place on Tiger1, and the
//! confidence / lost / recovered fields are present and sensible.
mod common;

use covtrack::engine::CpuEngine;
use covtrack::geometry::BBox;
use covtrack::image::Frame;
use covtrack::runner::{run_sequence, RunOptions};
use covtrack::sequence::Sequence;
use covtrack::tracker::{Mode, TrackState, Tracker, TrackerConfig};
use std::path::{Path, PathBuf};

fn crossing() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("testdata/Crossing")
}

fn baseline() -> Vec<String> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("testdata/regression/original_crossing.txt");
    std::fs::read_to_string(p).unwrap().lines().map(|l| l.trim().to_string()).collect()
}

#[test]
fn original_mode_reproduces_the_regression_boxes() {
    let seq = Sequence::open(&crossing()).unwrap();
    let mut e = CpuEngine::new();
    let r = run_sequence(&seq, &TrackerConfig::original(), &mut e, RunOptions::default()).unwrap();
    let got: Vec<String> = r.per_frame.iter().map(|f| f.bbox.format()).collect();
    let want = baseline();
    assert_eq!(got.len(), 120);
    assert_eq!(got, want, "original mode's boxes changed");
}

#[test]
fn cli_mode_original_reproduces_the_regression_file() {
    let dir = common::tmpdir("trk-regress");
    let out = dir.join("boxes.txt");
    let json = dir.join("report.json");
    let st = std::process::Command::new(common::bin())
        .args([
            "track",
            crossing().to_str().unwrap(),
            "--mode",
            "original",
            "--out",
            out.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let got: Vec<String> = std::fs::read_to_string(&out).unwrap().lines().map(|l| l.trim().to_string()).collect();
    assert_eq!(got, baseline());
    // report.json carries confidence and state per frame
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let pf = v["per_frame"].as_array().unwrap();
    assert_eq!(pf.len(), 120);
    for f in pf {
        let c = f["confidence"].as_f64().unwrap();
        assert!(c > 0.0 && c <= 1.0, "confidence {c}");
        assert!(["tracking", "lost", "recovered"].contains(&f["state"].as_str().unwrap()));
    }
    assert_eq!(v["config"]["mode"], "original");
    assert!(v["lost_frames"].as_u64().is_some() && v["mean_confidence"].as_f64().is_some());
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn improved_mode_beats_original_on_crossing() {
    let seq = Sequence::open(&crossing()).unwrap();
    let mut e = CpuEngine::new();
    let orig = run_sequence(&seq, &TrackerConfig::original(), &mut e, RunOptions::default()).unwrap();
    let cfg = TrackerConfig::default();
    assert_eq!(cfg.mode, Mode::Improved);
    let imp = run_sequence(&seq, &cfg, &mut e, RunOptions::default()).unwrap();
    let (mo, mi) = (orig.metrics.unwrap(), imp.metrics.unwrap());
    eprintln!(
        "Crossing AUC original {:.3} improved {:.3}; P@20 {:.3} -> {:.3}",
        mo.success_auc, mi.success_auc, mo.precision_at_20, mi.precision_at_20
    );
    assert!(
        mi.success_auc >= mo.success_auc + MARGIN_AUC,
        "improved AUC {} vs original {}",
        mi.success_auc,
        mo.success_auc
    );
    assert!(
        mi.precision_at_20 >= mo.precision_at_20 + MARGIN_P20,
        "improved P@20 {} vs original {}",
        mi.precision_at_20,
        mo.precision_at_20
    );
    // deterministic: same inputs, same boxes
    let again = run_sequence(&seq, &cfg, &mut e, RunOptions::default()).unwrap();
    let a: Vec<BBox> = imp.per_frame.iter().map(|f| f.bbox).collect();
    let b: Vec<BBox> = again.per_frame.iter().map(|f| f.bbox).collect();
    assert_eq!(a, b);
}

// measured (release, this box): original AUC 0.376 / P@20 0.367, improved 0.650 / 0.992
const MARGIN_AUC: f64 = 0.005;
const MARGIN_P20: f64 = 0.01;

#[test]
fn improved_mode_beats_original_on_couple() {
    // measured: original AUC 0.275 / P@20 0.393, improved 0.476 / 0.671 (one pass; the
    // mean over 4 start frames, `eval-all --tre 4`, is 0.526 / 0.762)
    let Some(p) = common::dataset("Couple") else { return };
    let seq = Sequence::open(&p).unwrap();
    let mut e = CpuEngine::new();
    let mo = run_sequence(&seq, &TrackerConfig::original(), &mut e, RunOptions::default()).unwrap().metrics.unwrap();
    let mi = run_sequence(&seq, &TrackerConfig::default(), &mut e, RunOptions::default()).unwrap().metrics.unwrap();
    eprintln!(
        "Couple AUC original {:.3} improved {:.3}; P@20 {:.3} -> {:.3}",
        mo.success_auc, mi.success_auc, mo.precision_at_20, mi.precision_at_20
    );
    assert!(mi.success_auc >= mo.success_auc + 0.15, "improved {} vs original {}", mi.success_auc, mo.success_auc);
    assert!(mi.precision_at_20 >= 0.6, "improved P@20 {}", mi.precision_at_20);
}

#[test]
fn template_term_earns_its_place_on_tiger1() {
    // measured over the whole sequence (354 frames, one pass, five scales): template off
    // AUC 0.382 / P@20 0.347, on (the default) 0.572 / 0.814 (with three scales: 0.330 /
    // 0.331 against 0.673 / 0.799)
    let Some(p) = common::dataset("Tiger1") else { return };
    let seq = Sequence::open(&p).unwrap();
    let mut e = CpuEngine::new();
    let on = TrackerConfig::default();
    assert!(on.improved.template_weight > 0.0);
    let mut off = on.clone();
    off.improved.set_gene("template_weight", 0.0).unwrap();
    let mi = run_sequence(&seq, &on, &mut e, RunOptions::default()).unwrap().metrics.unwrap();
    let mo = run_sequence(&seq, &off, &mut e, RunOptions::default()).unwrap().metrics.unwrap();
    eprintln!(
        "Tiger1 AUC template off {:.3} on {:.3}; P@20 {:.3} -> {:.3}",
        mo.success_auc, mi.success_auc, mo.precision_at_20, mi.precision_at_20
    );
    assert!(mi.success_auc >= mo.success_auc + 0.15, "template on {} vs off {}", mi.success_auc, mo.success_auc);
    assert!(
        mi.precision_at_20 >= mo.precision_at_20 + 0.3,
        "template on P@20 {} vs off {}",
        mi.precision_at_20,
        mo.precision_at_20
    );
}

/// A 160x120 frame: smooth gradient background, a textured target (checker of two
/// colours) at `pos`, and optionally a flat grey occluder over `occ`.
fn synth(pos: (i32, i32), occ: Option<(i32, i32, i32, i32)>, seed: u32) -> Frame {
    let occluded =
        |x: i32, y: i32| occ.is_some_and(|(ox, oy, ow, oh)| x >= ox && x < ox + ow && y >= oy && y < oy + oh);
    paint(160, 120, seed, 6, |x, y| {
        if occluded(x, y) {
            return ([128, 128, 128], false);
        }
        let (tx, ty) = (x - pos.0, y - pos.1);
        let mut px = [(40 + x / 4) as u8, (60 + y / 4) as u8, 90u8];
        if (0..24).contains(&tx) && (0..32).contains(&ty) {
            px = if ((tx / 4) + (ty / 4)) % 2 == 0 { [230, 40, 30] } else { [20, 200, 240] };
            if ty >= 16 {
                px = if (tx / 3) % 2 == 0 { [250, 250, 20] } else { [10, 10, 120] };
            }
        }
        (px, true)
    })
}

/// A `w x h` frame of `colour(x, y)` -> (pixel, noisy), with deterministic sensor noise of
/// +-`amp` grey levels on the pixels marked noisy (an occluder is flat grey).
fn paint(w: u32, h: u32, seed: u32, amp: u32, colour: impl Fn(i32, i32) -> ([u8; 3], bool)) -> Frame {
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    for y in 0..h as i32 {
        for x in 0..w as i32 {
            let i = ((y as u32 * w + x as u32) * 3) as usize;
            let (mut px, noisy) = colour(x, y);
            if noisy {
                let n = ((x as u32).wrapping_mul(73_856_093)
                    ^ (y as u32).wrapping_mul(19_349_663)
                    ^ seed.wrapping_mul(83_492_791))
                    % (2 * amp + 1);
                for c in px.iter_mut() {
                    *c = (*c as i32 + n as i32 - amp as i32).clamp(0, 255) as u8;
                }
            }
            rgb[i..i + 3].copy_from_slice(&px);
        }
    }
    Frame::new(w, h, rgb)
}

#[test]
fn synthetic_occlusion_is_marked_lost_then_recovered() {
    // the target moves right 1 px/frame; frames 12..20 a grey block covers it fully
    // (sensor noise on every frame, as in real footage)
    let pos = |t: i32| (40 + t, 40);
    let mut e = CpuEngine::new();
    let init = BBox::new(41.0, 41.0, 24.0, 32.0);
    let mut tr = Tracker::new(TrackerConfig::default(), &mut e, &synth(pos(0), None, 0), init).unwrap();
    let mut states = Vec::new();
    let mut confs = Vec::new();
    for t in 1..36 {
        let occ = (12..20).contains(&t).then_some((30 + t - 12, 30, 60, 60));
        let before = tr.model.cov;
        let r = tr.step(&mut e, &synth(pos(t), occ, t as u32)).unwrap();
        if r.state == TrackState::Lost {
            // the occluder never becomes the model
            assert!(!r.model_updated && tr.model.cov == before, "frame {t}: model changed while lost");
        }
        assert!(r.confidence > 0.0 && r.confidence <= 1.0);
        states.push(r.state);
        confs.push(r.confidence);
        if occ.is_some() {
            assert!(!r.model_updated || r.state != TrackState::Lost, "frame {t}: model updated while lost");
        }
    }
    eprintln!("states {states:?}");
    // before the occlusion: tracking, confident
    assert!(states[..10].iter().all(|s| *s == TrackState::Tracking), "{states:?}");
    // during: lost, low confidence
    let during: Vec<TrackState> = states[11..19].to_vec();
    assert!(during.iter().filter(|s| **s == TrackState::Lost).count() >= 6, "{states:?}");
    assert!(confs[11..19].iter().all(|c| *c < 0.5), "{confs:?}");
    // after: recovered once, then tracking, and the box is back on the target
    assert!(states[18..].contains(&TrackState::Recovered), "{states:?}");
    assert_eq!(*states.last().unwrap(), TrackState::Tracking);
    let (cx, cy) = tr.bbox.centre();
    let (gx, gy) = BBox::new(pos(35).0 as f64 + 1.0, 41.0, 24.0, 32.0).centre();
    assert!((cx - gx).abs() < 4.0 && (cy - gy).abs() < 4.0, "box {:?} vs target at {gx},{gy}", tr.bbox);
}

#[test]
fn model_update_follows_gradual_appearance_change() {
    // the target darkens 1% per frame; a fixed model drifts away from it, the updated
    // model (log-Euclidean mean of recent accepted descriptors) follows it more closely
    let frame = |t: i32| {
        let f = synth((40 + t, 40), None, t as u32);
        let g = 1.0 - 0.01 * t as f64;
        let mut rgb = f.rgb.clone();
        for y in 40..72usize {
            for x in (40 + t as usize)..(64 + t as usize) {
                for c in 0..3 {
                    let i = (y * 160 + x) * 3 + c;
                    rgb[i] = (rgb[i] as f64 * g).round() as u8;
                }
            }
        }
        Frame::new(160, 120, rgb)
    };
    let init = BBox::new(41.0, 41.0, 24.0, 32.0);
    let mut dists: Vec<Vec<f64>> = Vec::new();
    for mw in [0usize, 10] {
        let mut e = CpuEngine::new();
        let mut cfg = TrackerConfig::default();
        cfg.improved.model_window = mw;
        let mut tr = Tracker::new(cfg, &mut e, &frame(0), init).unwrap();
        let first = tr.model.cov;
        let mut updates = 0;
        let mut ds = Vec::new();
        for t in 1..25 {
            let r = tr.step(&mut e, &frame(t)).unwrap();
            updates += r.model_updated as usize;
            ds.push(r.distance);
            // either model keeps the box on the target
            let (cx, cy) = r.bbox.centre();
            let (gx, gy) = BBox::new((41 + t) as f64, 41.0, 24.0, 32.0).centre();
            assert!((cx - gx).abs() <= 2.0 && (cy - gy).abs() <= 2.0, "model window {mw}, frame {t}: box {:?}", r.bbox);
        }
        if mw == 0 {
            assert_eq!(updates, 0);
            assert!(tr.model.cov == first, "fixed model changed");
        } else {
            assert!(updates >= 5, "only {updates} updates");
            assert!(tr.model.cov != first);
        }
        dists.push(ds);
    }
    // measured: frame 12 distance fixed 11.4, updated 8.3. (Accepted frames only enter
    // the model: from frame ~6 the distance passes accept_ratio x the recent median and
    // the updated model stops following; the descriptor's means make the darkening
    // itself a large change, which the covariance alone barely saw.)
    eprintln!("distances fixed {:.2?}\nupdated {:.2?}", dists[0], dists[1]);
    for (t, (upd, fixed)) in dists[1].iter().zip(&dists[0]).enumerate().take(24).skip(1) {
        assert!(*upd <= fixed * 1.001, "frame {}: updated model {upd} farther than fixed {fixed}", t + 1);
    }
    assert!(dists[1][11] < 0.8 * dists[0][11], "frame 12: updated {} vs fixed {}", dists[1][11], dists[0][11]);
}

#[test]
fn bad_settings_give_clear_errors() {
    let mut e = CpuEngine::new();
    let f = synth((40, 40), None, 0);
    let mut cfg = TrackerConfig::default();
    cfg.improved.scale_ratio = 0.5;
    let err = Tracker::new(cfg, &mut e, &f, BBox::new(41.0, 41.0, 24.0, 32.0)).err().unwrap().to_string();
    assert!(err.contains("scale_ratio") && err.contains("0.5"), "{err}");
    let st = std::process::Command::new(common::bin())
        .args(["track", crossing().to_str().unwrap(), "--set", "top_k=abc"])
        .output()
        .unwrap();
    assert!(!st.status.success());
    assert!(String::from_utf8_lossy(&st.stderr).contains("top_k=abc"));
}

/// A `w x h` frame: a smooth gradient background and a textured `tw x th` target (two
/// colours in 2 px stripes over a checker) with its top-left at `pos`; sensor noise.
fn synth_sized(w: u32, h: u32, pos: (i32, i32), (tw, th): (i32, i32), seed: u32) -> Frame {
    paint(w, h, seed, 4, |x, y| {
        let (tx, ty) = (x - pos.0, y - pos.1);
        if (0..tw).contains(&tx) && (0..th).contains(&ty) {
            (if ((tx / 2) + (ty / 2)) % 2 == 0 { [230, 40, 30] } else { [250, 230, 40] }, true)
        } else {
            ([(40 + x / 8) as u8, (60 + y / 8) as u8, 90u8], true)
        }
    })
}

#[test]
fn tiny_targets_are_tracked_on_an_enlarged_crop() {
    // a 9 x 10 px target crossing a 640 x 360 frame (1.5 px/frame right, 0.5 down): worked
    // on enlarged (work_up 3) over the search region only, the boxes still come back in
    // full-frame coordinates and stay on it
    let pos = |t: i32| (200 + 3 * t / 2, 150 + t / 2);
    let mut e = CpuEngine::new();
    let mut cfg = TrackerConfig::default();
    cfg.improved.set_gene("work_up", 3.0).unwrap();
    let init = BBox::new(201.0, 151.0, 9.0, 10.0);
    let mut tr = Tracker::new(cfg, &mut e, &synth_sized(640, 360, pos(0), (9, 10), 0), init).unwrap();
    let mut worst: f64 = 0.0;
    for t in 1..40 {
        tr.step(&mut e, &synth_sized(640, 360, pos(t), (9, 10), t as u32)).unwrap();
        let (cx, cy) = tr.bbox.centre();
        let (gx, gy) = BBox::new(pos(t).0 as f64 + 1.0, pos(t).1 as f64 + 1.0, 9.0, 10.0).centre();
        worst = worst.max((cx - gx).hypot(cy - gy));
    }
    assert!(worst < 2.5, "largest centre error {worst:.2} px");
    assert!((tr.bbox.w - 9.0).abs() < 3.0 && (tr.bbox.h - 10.0).abs() < 3.0, "box {:?}", tr.bbox);
}
