//! GPU engine (on lavapipe in CI) against the exact CPU twin of each shader stage
//! (`gpu::twin`, bit for bit on real frames) and the f64 CPU engine: feature images,
//! exact integral tensors, window covariances (bound `REL_FROBENIUS_BOUND` per window
//! size), whole-frame parity, batching of sub-descriptors, errors, backend selection, tracking parity and
//! the optimiser's GPU population pass.
//! Without an adapter every test prints a loud SKIP note, except under `CI=true`, where
//! a missing adapter fails. All tests share the one process-wide device.

mod common;

use covtrack::covariance::{covariance_direct, SymMat};
use covtrack::engine::{CovEngine, CpuEngine, WindowBatch};
use covtrack::features::{compute_features, Feature, FeatureSet};
use covtrack::geometry::IRect;
use covtrack::gpu::{feature_scale, twin, GpuEngine, Stage, MEAN_BOUND, REL_FROBENIUS_BOUND};
use covtrack::image::Frame;
use covtrack::runner::{run_sequence, RunOptions};
use covtrack::sequence::Sequence;
use covtrack::tracker::TrackerConfig;
use covtrack::Error;
use std::path::Path;

fn gpu() -> Option<GpuEngine> {
    match GpuEngine::new() {
        Ok(g) => Some(g),
        Err(e) => skip_or_fail(&e, std::env::var("CI").as_deref() == Ok("true")),
    }
}

/// A GPU start-up error: a missing adapter skips (with a loud note), except under
/// `CI=true`; any other error (a refused device, a rejected shader, no adapter of the
/// name asked for) fails the test.
fn skip_or_fail<T>(e: &Error, ci: bool) -> Option<T> {
    if !covtrack::gpu::is_no_adapter(e) {
        panic!("GPU start-up failed, and not for want of an adapter (so not skipped): {e}");
    }
    if ci {
        panic!("no GPU adapter under CI=true: {e}");
    }
    eprintln!("\n!!!!! SKIP: GPU test not run: {e} !!!!!\n");
    None
}

/// Issue #26 item 14: the helper skipped on any start-up error; only a missing adapter
/// skips now.
#[test]
fn only_a_missing_adapter_is_skipped() {
    let no_adapter = Error::Gpu(format!("{} for backends VULKAN (none)", covtrack::gpu::NO_ADAPTER));
    assert!(skip_or_fail::<()>(&no_adapter, false).is_none());
    assert!(
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| skip_or_fail::<()>(&no_adapter, true))).is_err(),
        "CI=true must fail"
    );
    for other in [
        "device request on 'llvmpipe' failed: limits",
        "shaders/features.wgsl rejected by 'llvmpipe': validation",
        "WGPU_ADAPTER_NAME='nope' matches no adapter (found: llvmpipe)",
    ] {
        let e = Error::Gpu(other.into());
        assert!(
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| skip_or_fail::<()>(&e, false))).is_err(),
            "skipped on '{other}'"
        );
    }
    // the real message of a machine without an adapter is one that skips
    if !cfg!(target_os = "macos") {
        let o = std::process::Command::new(common::bin())
            .args([
                "track",
                concat!(env!("CARGO_MANIFEST_DIR"), "/testdata/Crossing"),
                "--frames",
                "2",
                "--backend",
                "gpu",
            ])
            .env("WGPU_BACKEND", "metal")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        let msg = err.trim().trim_start_matches("error: GPU: ");
        assert!(covtrack::gpu::is_no_adapter(&Error::Gpu(msg.into())), "{err}");
    }
}

fn noise_frame(w: u32, h: u32, seed: u64) -> Frame {
    let mut s = seed;
    let mut rgb = Vec::new();
    for i in 0..w * h * 3 {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        // noise on a ramp, so windows have both texture and large means
        rgb.push((((s >> 58) as u32) + (i / 3 % w) / 2 + 100).min(255) as u8);
    }
    Frame::new(w, h, rgb)
}

fn crossing_frame(i: usize) -> Frame {
    let seq = Sequence::open(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/testdata/Crossing"))).unwrap();
    seq.frame(i).unwrap()
}

#[test]
fn feature_images_match_cpu() {
    let Some(mut g) = gpu() else { return };
    let f = noise_frame(40, 30, 3);
    // one region touching the frame's corner (border clamping), one inside
    for region in [IRect::new(0, 0, 17, 12), IRect::new(21, 9, 19, 21)] {
        let set = FeatureSet::all();
        let q = g.features_q(&f, region, set).unwrap();
        let cpu = compute_features(&f, region, set);
        let (w, h) = (region.w as usize, region.h as usize);
        for (k, feat) in set.features().into_iter().enumerate() {
            let tol = match feat {
                Feature::Mag => 1e-4,
                Feature::Dir => 1e-5,
                _ => 1e-9,
            };
            for y in 0..h {
                for x in 0..w {
                    let gv = q[k * w * h + y * w + x] as f64 / feature_scale(feat);
                    let cv = cpu.pixel(x, y)[k];
                    assert!((gv - cv).abs() <= tol, "{} at ({x},{y}) of {region:?}: gpu {gv} cpu {cv}", feat.name());
                }
            }
        }
    }
}

#[test]
fn integral_tensors_are_exact() {
    let Some(mut g) = gpu() else { return };
    let f = noise_frame(50, 40, 5);
    let region = IRect::new(4, 3, 37, 29);
    let set = FeatureSet::parse("R,X,Ix,Ixx,Dir").unwrap();
    let q = g.features_q(&f, region, set).unwrap();
    let it = g.integral_q(&f, region, set).unwrap();
    let (w, h, d) = (region.w as usize, region.h as usize, set.len());
    let (w1, h1) = (w + 1, h + 1);
    let mut terms: Vec<(usize, Option<usize>)> = (0..d).map(|i| (i, None)).collect();
    for i in 0..d {
        for j in i..d {
            terms.push((i, Some(j)));
        }
    }
    assert_eq!(it.len(), terms.len() * w1 * h1);
    let mut nonzero = 0;
    for (k, (i, j)) in terms.iter().enumerate() {
        // reference: straightforward 2-D prefix sum
        let mut ref_ = vec![0i64; w1 * h1];
        for y in 1..=h {
            for x in 1..=w {
                let a = q[i * w * h + (y - 1) * w + x - 1] as i64;
                let v = match j {
                    None => a,
                    Some(j) => a * q[j * w * h + (y - 1) * w + x - 1] as i64,
                };
                ref_[y * w1 + x] = v + ref_[(y - 1) * w1 + x] + ref_[y * w1 + x - 1] - ref_[(y - 1) * w1 + x - 1];
            }
        }
        for (n, (&a, &b)) in it[k * w1 * h1..(k + 1) * w1 * h1].iter().zip(&ref_).enumerate() {
            assert_eq!(a, b, "term {k} at corner ({}, {})", n % w1, n / w1);
            nonzero += (a != 0) as usize;
        }
    }
    assert!(nonzero > 0);
}

/// Windows of several sizes at several positions of `region`.
fn windows_of(region: IRect, sizes: &[(i32, i32)]) -> Vec<IRect> {
    let mut v = Vec::new();
    for &(ww, wh) in sizes {
        let (ww, wh) = (ww.min(region.w), wh.min(region.h));
        for (fx, fy) in [(0, 0), (1, 3), (2, 1), (3, 3)] {
            let x = region.x + (region.w - ww) * fx / 3;
            let y = region.y + (region.h - wh) * fy / 3;
            v.push(IRect::new(x, y, ww, wh));
        }
    }
    v
}

/// The words of `stage` on the device for `plan`.
fn stage_words(g: &mut GpuEngine, plan: &covtrack::gpu::Plan, stage: Stage) -> Vec<u32> {
    g.execute(plan, stage).unwrap()
}

fn i64s(words: &[u32]) -> Vec<i64> {
    words.chunks_exact(2).map(|p| (p[0] as u64 | (p[1] as u64) << 32) as i64).collect()
}

/// Each kernel against its CPU twin, bit for bit, on real frames: the twin of a stage
/// gets the device's output of the stage before, so each stage is checked on its own;
/// the whole twin pipeline equals the device's end to end.
#[test]
fn every_stage_equals_its_twin_bit_for_bit() {
    let Some(mut g) = gpu() else { return };
    const DIR_QUANTA: i32 = 64;
    let mut dir_off = (0usize, 0usize);
    let mut dir_worst = 0i32;
    for fi in [0, 60, 119] {
        let frame = crossing_frame(fi);
        for (region, set) in [
            (IRect::new(186, 125, 60, 100), "all"),
            (frame.bounds(), "R,G,B,X,Y,Ix,Iy"),
            (IRect::new(0, 0, 90, 70), "X,Y,Ixx,Iyy,Mag"),
        ] {
            let set = FeatureSet::parse(set).unwrap();
            let r2 = IRect::new(region.x + 3, region.y + 5, region.w - 8, region.h - 6);
            let batches = vec![
                WindowBatch {
                    region,
                    windows: windows_of(region, &[(3, 3), (9, 8), (20, 31), (1000, 1000)]),
                    sub: set,
                },
                WindowBatch {
                    region: r2,
                    windows: windows_of(r2, &[(6, 5)]),
                    sub: FeatureSet(set.0 & set.0.wrapping_neg()),
                },
                WindowBatch { region: r2, windows: windows_of(r2, &[(11, 4)]), sub: set },
            ];
            let plan = g.plan(&frame, set, &batches).unwrap();
            let what = format!("Crossing #{fi}, {set}");
            // features: bit for bit except where the device's atan2 rounds Dir to the
            // neighbouring quantum
            let feats: Vec<i32> = stage_words(&mut g, &plan, Stage::Features).iter().map(|&v| v as i32).collect();
            let tf = twin::features(&plan);
            let (w, h) = (region.w as usize, region.h as usize);
            for (k, f) in set.features().into_iter().enumerate() {
                for (n, (a, b)) in feats[k * w * h..(k + 1) * w * h].iter().zip(&tf[k * w * h..]).enumerate() {
                    if f == Feature::Dir {
                        // WGSL leaves atan2's accuracy to the device (Vulkan allows thousands
                        // of ulps); lavapipe's is within a few f32 ulps of Rust's, a quantum
                        // being 2^-21 rad (about 4 ulps at pi/2): allowed DIR_QUANTA quanta
                        assert!((a - b).abs() <= DIR_QUANTA, "{what}: Dir at pixel {n}: device {a}, twin {b}");
                        dir_worst = dir_worst.max((a - b).abs());
                        dir_off.0 += (a != b) as usize;
                        dir_off.1 += 1;
                    } else {
                        assert_eq!(a, b, "{what}: {} at pixel {n}", f.name());
                    }
                }
            }
            let cols = i64s(&stage_words(&mut g, &plan, Stage::ScanCols));
            assert!(cols == twin::scan_cols(&plan, &feats), "{what}: scan_cols differs from its twin");
            let integ = i64s(&stage_words(&mut g, &plan, Stage::ScanRows));
            assert!(integ == twin::scan_rows(&plan, &cols), "{what}: scan_rows differs from its twin");
            let out = stage_words(&mut g, &plan, Stage::WindowCov);
            let tw: Vec<u32> = twin::window_cov(&plan, &integ).iter().map(|v| v.to_bits()).collect();
            let diff = out.iter().zip(&tw).filter(|(a, b)| a != b).count();
            assert!(out == tw, "{what}: window_cov: {diff} of {} values differ from its twin", out.len());
            if !set.contains(Feature::Dir) {
                let all: Vec<u32> = twin::covariances(&plan).iter().map(|v| v.to_bits()).collect();
                assert!(out == all, "{what}: the twin pipeline differs from the device's");
            }
        }
    }
    eprintln!(
        "stage twins: bit for bit; Dir: {} of {} pixels off, at most {dir_worst} quanta (device atan2)",
        dir_off.0, dir_off.1
    );
}

fn direct(frame: &Frame, region: IRect, w: &IRect, set: FeatureSet) -> SymMat {
    let st = compute_features(frame, region, set);
    let r = w.relative_to(&region);
    let samples: Vec<&[f64]> = (r.y..r.y + r.h)
        .flat_map(|y| (r.x..r.x + r.w).map(move |x| (x as usize, y as usize)))
        .map(|(x, y)| st.pixel(x, y))
        .collect();
    let mut c = covariance_direct(&samples);
    c.regularise();
    c
}

#[test]
fn window_covariances_within_bound_for_every_size() {
    let Some(mut g) = gpu() else { return };
    let mut cpu = CpuEngine::new();
    let sizes = [(3, 3), (4, 4), (8, 8), (16, 16), (32, 24), (1000, 1000)];
    for (name, frame, region) in [
        ("noise", noise_frame(120, 90, 9), IRect::new(30, 20, 80, 64)),
        ("Crossing#1", crossing_frame(0), IRect::new(186, 125, 60, 100)),
    ] {
        let set = FeatureSet::all();
        let windows = windows_of(region, &sizes);
        let b = WindowBatch { region, windows: windows.clone(), sub: set };
        let gc = g.covariances(&frame, set, std::slice::from_ref(&b)).unwrap().pop().unwrap();
        let cc = cpu.covariances(&frame, set, std::slice::from_ref(&b)).unwrap().pop().unwrap();
        assert_eq!(gc.len(), windows.len());
        for (si, &(ww, wh)) in sizes.iter().enumerate() {
            let mut worst = 0.0f64;
            #[allow(clippy::needless_range_loop)]
            for k in si * 4..si * 4 + 4 {
                let e = gc.get(k).rel_frobenius(&cc.get(k));
                worst = worst.max(e);
                assert!(e < REL_FROBENIUS_BOUND, "{name}: window {:?}: relative Frobenius error {e:.2e}", windows[k]);
            }
            eprintln!("{name}: windows {ww}x{wh}: worst relative Frobenius error {worst:.2e} (bound {REL_FROBENIUS_BOUND:.0e})");
        }
        // and the CPU path is the two-pass direct covariance (so the GPU is too)
        let w0 = windows[8];
        assert!(cc.get(8).rel_frobenius(&direct(&frame, region, &w0, set)) < 1e-9);
    }
}

#[test]
fn whole_frame_parity() {
    let Some(mut g) = gpu() else { return };
    let mut cpu = CpuEngine::new();
    let frame = crossing_frame(60);
    let region = frame.bounds();
    let set = FeatureSet::parse("R,G,B,X,Y,Ix,Iy").unwrap();
    let mut windows = Vec::new();
    for (ww, wh) in [(18, 50), (36, 100)] {
        for y in (0..=region.h - wh).step_by(23) {
            for x in (0..=region.w - ww).step_by(17) {
                windows.push(IRect::new(x, y, ww, wh));
            }
        }
    }
    let b = WindowBatch { region, windows, sub: set };
    let gc = g.covariances(&frame, set, std::slice::from_ref(&b)).unwrap().pop().unwrap();
    let cc = cpu.covariances(&frame, set, std::slice::from_ref(&b)).unwrap().pop().unwrap();
    assert_eq!((gc.d, gc.len()), (cc.d, cc.len()));
    let worst = (0..gc.len()).map(|i| gc.get(i).rel_frobenius(&cc.get(i))).fold(0.0, f64::max);
    eprintln!("whole 360x240 frame, {} windows: worst relative Frobenius error {worst:.2e}", gc.len());
    assert!(worst < REL_FROBENIUS_BOUND);
}

#[test]
fn batches_of_sub_descriptors_and_regions() {
    let Some(mut g) = gpu() else { return };
    let mut cpu = CpuEngine::new();
    let frame = noise_frame(100, 80, 11);
    let set = FeatureSet::parse("R,G,X,Y,Iy,Ixx,Mag,Dir").unwrap();
    let r1 = IRect::new(10, 10, 40, 30);
    let r2 = IRect::new(45, 35, 50, 40);
    let mk = |region: IRect, sub: &str| WindowBatch {
        region,
        windows: windows_of(region, &[(6, 5), (20, 12)]),
        sub: FeatureSet::parse(sub).unwrap(),
    };
    let batches =
        vec![mk(r1, "R,G,X,Y,Iy,Ixx,Mag,Dir"), mk(r1, "G,Dir"), mk(r2, "X,Iy,Mag"), mk(r2, "R"), mk(r1, "Y,Ixx")];
    let gc = g.covariances(&frame, set, &batches).unwrap();
    let cc = cpu.covariances(&frame, set, &batches).unwrap();
    assert_eq!(gc.len(), batches.len());
    let mut worst_mean = 0.0f64;
    for (bi, (a, b)) in gc.iter().zip(&cc).enumerate() {
        assert_eq!(a.d, batches[bi].sub.len());
        assert_eq!(a.len(), batches[bi].windows.len());
        for i in 0..a.len() {
            let e = a.get(i).rel_frobenius(&b.get(i));
            assert!(e < REL_FROBENIUS_BOUND, "batch {bi} window {i}: {e:.2e}");
            // means: fixed-point features (at most half a quantum off per pixel), f32 out
            for (k, (g, c)) in a.mean(i).iter().zip(b.mean(i)).enumerate() {
                let e = (g - c).abs() / c.abs().max(1.0);
                worst_mean = worst_mean.max(e);
                assert!(e <= MEAN_BOUND, "batch {bi} window {i} mean {k}: GPU {g} CPU {c}");
            }
        }
    }
    eprintln!("window means: worst GPU/CPU error {worst_mean:.2e} relative to max(1, |mean|) (bound {MEAN_BOUND:.0e})");
    // a batch with no windows gives an empty result, not an error
    let empty = WindowBatch { region: r1, windows: vec![], sub: set };
    let r = g.covariances(&frame, set, &[empty]).unwrap();
    assert!(r[0].is_empty());
}

#[test]
fn overlapping_regions_share_one_set_of_sums_with_the_same_values() {
    let Some(mut g) = gpu() else { return };
    let frame = noise_frame(120, 90, 5);
    let set = FeatureSet::all();
    // three overlapping regions (their bounding box has fewer pixels than they have
    // together), windows of odd and even sizes (X, Y means on and between pixels)
    let regions = [IRect::new(20, 15, 60, 50), IRect::new(27, 21, 61, 49), IRect::new(33, 18, 55, 52)];
    let subs = ["all", "X,Y", "R,X,Iy,Dir", "Y,Mag"];
    let mut batches = Vec::new();
    for (i, r) in regions.iter().enumerate() {
        for sub in [subs[i], subs[3]] {
            batches.push(WindowBatch {
                region: *r,
                windows: windows_of(*r, &[(7, 6), (16, 11)]),
                sub: FeatureSet::parse(sub).unwrap(),
            });
        }
    }
    let planned = g.planned_regions(&frame, set, &batches).unwrap();
    assert_eq!(planned, vec![IRect::new(20, 15, 68, 55)], "not merged into the bounding box");
    let together = g.covariances(&frame, set, &batches).unwrap();
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for (bi, (b, t)) in batches.iter().zip(&together).enumerate() {
        assert_eq!(g.planned_regions(&frame, b.sub, std::slice::from_ref(b)).unwrap(), vec![b.region]);
        let alone = g.covariances(&frame, b.sub, std::slice::from_ref(b)).unwrap().pop().unwrap();
        assert_eq!(t.len(), 8);
        assert_eq!(bits(&t.data), bits(&alone.data), "batch {bi} ({}): covariances", b.sub);
        assert_eq!(bits(&t.means), bits(&alone.means), "batch {bi} ({}): means", b.sub);
    }
    // regions far apart stay apart (their bounding box would be larger)
    let far = |r: IRect| WindowBatch { region: r, windows: windows_of(r, &[(7, 6)]), sub: set };
    let apart = [far(IRect::new(0, 0, 20, 20)), far(IRect::new(90, 60, 30, 30))];
    assert_eq!(g.planned_regions(&frame, set, &apart).unwrap().len(), 2);
}

#[test]
fn bad_requests_are_clear_errors() {
    let Some(mut g) = gpu() else { return };
    let frame = noise_frame(60, 40, 1);
    let set = FeatureSet::parse("R,G,B").unwrap();
    let region = IRect::new(5, 5, 30, 20);
    let call =
        |g: &mut GpuEngine, b: WindowBatch, s: FeatureSet| g.covariances(&frame, s, &[b]).unwrap_err().to_string();
    let e = call(&mut g, WindowBatch { region, windows: vec![IRect::new(30, 5, 10, 10)], sub: set }, set);
    assert!(e.contains("window 0") && e.contains("not inside the region"), "{e}");
    let e = call(&mut g, WindowBatch { region, windows: vec![], sub: FeatureSet::parse("X").unwrap() }, set);
    assert!(e.contains("not a non-empty subset"), "{e}");
    let e = call(&mut g, WindowBatch { region: IRect::new(50, 30, 20, 20), windows: vec![], sub: set }, set);
    assert!(e.contains("not inside the 60x40 frame"), "{e}");
    let e = call(&mut g, WindowBatch { region, windows: vec![IRect::new(6, 6, 1, 1)], sub: set }, set);
    assert!(e.contains("fewer than 2 pixels"), "{e}");
    // too large for the device memory allowed: an Error::Gpu naming the sizes
    g.set_memory_cap(Some(1 << 20));
    let big = WindowBatch { region: frame.bounds(), windows: vec![IRect::new(0, 0, 8, 8)], sub: FeatureSet::all() };
    match g.covariances(&frame, FeatureSet::all(), &[big]) {
        Err(Error::Gpu(m)) => assert!(m.contains("integral tensors") && m.contains("MiB"), "{m}"),
        other => panic!("expected a GPU error, got {other:?}"),
    }
    g.set_memory_cap(None);
    // the engine still works after the errors
    let ok = WindowBatch { region, windows: vec![IRect::new(6, 6, 8, 8)], sub: set };
    assert_eq!(g.covariances(&frame, set, &[ok]).unwrap()[0].len(), 1);
}

#[test]
fn auto_backend_picks_real_gpus_only() {
    let Some(g) = gpu() else { return };
    let real = covtrack::gpu::context::is_real_gpu(&g.context().info);
    let e = covtrack::backend::make_engine(covtrack::backend::Backend::Auto).unwrap();
    assert_eq!(e.backend(), if real { "gpu" } else { "cpu" });
    let e = covtrack::backend::make_engine(covtrack::backend::Backend::Gpu).unwrap();
    assert_eq!(e.backend(), "gpu");
    assert!(e.device().contains(&g.context().info.name), "{}", e.device());
}

fn same_boxes(a: &[Option<covtrack::geometry::BBox>], b: &[Option<covtrack::geometry::BBox>]) -> usize {
    a.iter().zip(b).filter(|(x, y)| x == y).count()
}

fn parity_on(seq_path: &Path, frames: Option<usize>) {
    let Some(mut g) = gpu() else { return };
    let mut seq = Sequence::open(seq_path).unwrap();
    if frames.is_some() {
        seq.truncate(0, frames);
    }
    let cfg = TrackerConfig::default();
    let rc = run_sequence(&seq, &cfg, &mut CpuEngine::new(), RunOptions::default()).unwrap();
    let rg = run_sequence(&seq, &cfg, &mut g, RunOptions::default()).unwrap();
    assert!(rc.complete && rg.complete, "{:?} {:?}", rc.error, rg.error);
    let same = same_boxes(&rc.boxes(), &rg.boxes());
    let n = rc.frames;
    eprintln!("{}: gpu and cpu boxes agree on {same}/{n} frames", seq.name);
    assert!(same as f64 >= 0.98 * n as f64, "{}: only {same}/{n} frames agree", seq.name);
}

/// For a CLI test on the GPU: a fresh temp folder named after `tag` and the shipped
/// Crossing; `None` (the test skips, as [`gpu`] says) without an adapter.
fn cli_on_crossing(tag: &str) -> Option<(std::path::PathBuf, &'static str)> {
    gpu()?;
    Some((common::tmpdir(tag), concat!(env!("CARGO_MANIFEST_DIR"), "/testdata/Crossing")))
}

#[test]
fn tracking_parity_crossing_cli() {
    let Some((dir, seq)) = cli_on_crossing("gpu-parity") else { return };
    let mut outs = Vec::new();
    for be in ["cpu", "gpu"] {
        let out = dir.join(format!("{be}.txt"));
        let o = std::process::Command::new(common::bin())
            .args(["track", seq, "--backend", be, "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "track --backend {be}: {}", String::from_utf8_lossy(&o.stderr));
        if be == "gpu" {
            let so = String::from_utf8_lossy(&o.stdout);
            assert!(so.contains("backend gpu"), "{so}");
        }
        outs.push(covtrack::sequence::parse_ground_truth(&out).unwrap());
    }
    assert_eq!(outs[0].len(), 120);
    let same = same_boxes(&outs[0], &outs[1]);
    eprintln!("Crossing (CLI): gpu and cpu boxes agree on {same}/120 frames");
    assert!(same as f64 >= 0.98 * 120.0, "only {same}/120 frames agree");
}

#[test]
fn tracking_parity_shared_prefixes() {
    // Woman is tracked at full size, Dog1 on the frame area-resampled by a real factor
    // (1.3125): the GPU engine gets the same working frames as the CPU one
    for name in ["Woman", "Dog1"] {
        if let Some(p) = common::dataset(name) {
            parity_on(&p, Some(40));
        }
    }
}

/// The optimiser's GPU population pass (every tracker's calls of a round in one GPU
/// call) gives the tracks of scoring each chromosome alone on the GPU, bit for bit.
fn coalesced_equals_alone(path: &Path, frames: usize) {
    use covtrack::optimiser::gpu_pass::track_population_coalesced;
    use covtrack::optimiser::scoring::{load_sequence, track_independent};
    let Some(mut g) = gpu() else { return };
    let seq = load_sequence(path, Some(frames)).unwrap();
    let cfg = TrackerConfig::default();
    let sets: Vec<FeatureSet> =
        ["R,G,B,X,Y", "G,Iy,Iyy", "X,Y,Mag,Dir", "all"].iter().map(|s| FeatureSet::parse(s).unwrap()).collect();
    let alone: Vec<_> = sets.iter().map(|s| track_independent(&seq, &cfg, *s, &mut g).unwrap()).collect();
    // one group (all trackers' calls of a round at once) and two (called in turn)
    for groups in [1, 2] {
        let (pop, stats) = track_population_coalesced(&seq, &cfg, &sets, &mut g, groups).unwrap();
        for ((s, t), alone) in sets.iter().zip(&pop).zip(&alone) {
            assert!(t.error.is_none() && t.boxes.len() == frames, "{s}: {:?}", t.error);
            assert_eq!(t.boxes, alone.boxes, "{}: features {s}, {groups} groups", seq.name);
            assert_eq!(t.work.to_bits(), alone.work.to_bits(), "{}: features {s}", seq.name);
        }
        eprintln!(
            "{}, {groups} groups: {} GPU calls answered {} tracker requests",
            seq.name, stats.calls, stats.requests
        );
        // most rounds answer every tracker of the group (4 or 2) at once
        let ok = if groups == 1 { stats.requests >= 3 * stats.calls } else { stats.requests > stats.calls };
        assert!(ok, "{groups} groups: {stats:?}");
    }
}

#[test]
fn gpu_population_pass_equals_scoring_alone() {
    coalesced_equals_alone(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/testdata/Crossing")), 10);
    // Dog1 is tracked on downscaled working frames (shared by the pass's trackers)
    if let Some(p) = common::dataset("Dog1") {
        coalesced_equals_alone(&p, 6);
    }
}

#[test]
fn optimize_on_the_gpu_pass_equals_independent_gpu_scoring() {
    let Some((dir, seq)) = cli_on_crossing("gpu-optimize") else { return };
    let run = |out: &str, extra: &[&str]| {
        let out = dir.join(out);
        let fixed = [
            seq,
            "--frames",
            "8",
            "--generations",
            "1",
            "--population",
            "6",
            "--elite",
            "2",
            "--backend",
            "gpu",
            "--cost",
            "counted",
            "--no-plots",
            "--out",
            out.to_str().unwrap(),
        ];
        common::optimize(fixed.iter().chain(extra));
        (
            std::fs::read(out.join("gen_000.csv")).unwrap(),
            common::summary(&out)["timing"]["gpu_calls"].as_u64().unwrap(),
        )
    };
    let (pass, calls) = run("pass", &[]);
    let (alone, none) = run("alone", &["--independent"]);
    assert_eq!(String::from_utf8_lossy(&pass), String::from_utf8_lossy(&alone), "the GPU pass changed a record");
    assert!(calls > 0 && none == 0, "GPU calls {calls} (pass), {none} (independent)");
    // passes of 4 chromosomes in 2 groups: the same records, from more calls
    let (shaped, more) = run("shaped", &["--pass-size", "4", "--pass-groups", "2"]);
    assert_eq!(String::from_utf8_lossy(&pass), String::from_utf8_lossy(&shaped), "the pass shape changed a record");
    assert!(more > calls, "GPU calls {more} (4 a pass, 2 groups) vs {calls}");
}

#[test]
fn missing_adapter_is_an_error_under_gpu_and_a_fallback_under_auto() {
    // No adapter can exist for the Metal backend on this platform: runs everywhere.
    if cfg!(target_os = "macos") {
        return;
    }
    let seq = concat!(env!("CARGO_MANIFEST_DIR"), "/testdata/Crossing");
    let run = |be: &str| {
        std::process::Command::new(common::bin())
            .args(["track", seq, "--frames", "3", "--backend", be])
            .env("WGPU_BACKEND", "metal")
            .output()
            .unwrap()
    };
    let o = run("gpu");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("GPU: no GPU adapter found"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let o = run("auto");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("backend cpu"));
    assert!(String::from_utf8_lossy(&o.stderr).contains("using the CPU engine"));
}

/// Issue #26 item 13: `gpu-bench` was never run by a test. A small frame, two regions,
/// two sets: one row each, with positive times and rates; bad options are refused.
#[test]
fn gpu_bench_reports_every_stage() {
    let Some((dir, _)) = cli_on_crossing("gpu-bench") else { return };
    let json = dir.join("bench.json");
    let o = std::process::Command::new(common::bin())
        .args(["gpu-bench", "--frame", "96x64", "--regions", "16,32", "--step", "4", "--repeat", "1"])
        .args(["--sets", "RGBXY,+Dir", "--json", json.to_str().unwrap()])
        .output()
        .unwrap();
    let so = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{so}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(so.contains("gpu-bench:") && so.contains("96x64"), "{so}");
    let rows: Vec<serde_json::Value> = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(rows.len(), 4, "{rows:?}");
    for r in &rows {
        for k in ["end_to_end_ms", "windows_per_s", "integral_gb_s", "copy_gb_s"] {
            assert!(r[k].as_f64().is_some_and(|v| v > 0.0 && v.is_finite()), "{k} in {r}");
        }
        assert!(r["windows"].as_u64().unwrap() > 0, "{r}");
    }
    assert_eq!(rows.iter().filter(|r| r["d"] == 5).count(), 2);
    let o = std::process::Command::new(common::bin()).args(["gpu-bench", "--frame", "2x2"]).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--frame '2x2'"));
}
