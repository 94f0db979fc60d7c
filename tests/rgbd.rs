//! RGB-D sequences (issue #27): the folder layout read as frames with depth, its errors
//! naming the file, the depth features against f64 references computed here, the
//! validity channel (a window's covariance over its valid depth pixels only), the GPU's
//! refusal of depth features, and the optimiser's longer chromosome. Fixtures are small
//! folders written here: a textured colour image over a plane at known depth.
mod common;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use covtrack::covariance::SymMat;
use covtrack::features::{compute_features, surface_normal, Feature, FeatureSet};
use covtrack::geometry::IRect;
use covtrack::image::{DepthPlane, Frame};
use covtrack::integral::IntegralTensor;
use covtrack::rgbd::{Extrinsics, Intrinsics, SensorCalib};
use covtrack::sequence::Sequence;

const W: u32 = 48;
const H: u32 = 40;

fn calib() -> SensorCalib {
    SensorCalib {
        name: "test".into(),
        intrinsics: Intrinsics { width: W, height: H, fx: 60.0, fy: 62.0, cx: 23.5, cy: 19.5 },
        depth_scale: 0.001,
        depth_min: 0.3,
        depth_max: 6.0,
        fps: 30.0,
        sensor_from_world: Extrinsics::look_at([0.4, 1.3, -2.0], [0.0, 0.8, 1.0], [0.0, 1.0, 0.0]).unwrap(),
    }
}

/// Depth in millimetres of pixel (u, v) of frame `i`: a tilted plane (integer slopes, so
/// Sobel derivatives are exact), a box 0.6 m nearer under the moving target, and holes
/// (0) in a 6 x 8 block.
fn depth_mm(u: u32, v: u32, i: u32) -> u16 {
    let (bx, by) = (10 + 2 * i, 12);
    if (30..36).contains(&u) && (4..12).contains(&v) {
        return 0;
    }
    let plane = 1800 + 4 * u + 2 * v;
    if (bx..bx + 12).contains(&u) && (by..by + 12).contains(&v) {
        (plane - 600) as u16
    } else {
        plane as u16
    }
}

fn colour(u: u32, v: u32, i: u32) -> [u8; 3] {
    let (bx, by) = (10 + 2 * i, 12);
    if (bx..bx + 12).contains(&u) && (by..by + 12).contains(&v) {
        [200, (40 + 9 * (u - bx)) as u8, (30 + 7 * (v - by)) as u8]
    } else {
        [((u * 37 + v * 11) % 97) as u8, ((u * 5 + v * 23) % 89) as u8 + 60, 90]
    }
}

/// Writes an RGB-D folder of `n` frames; returns it.
fn fixture(tag: &str, n: u32) -> PathBuf {
    let dir = common::tmpdir(tag);
    std::fs::create_dir_all(dir.join("rgb")).unwrap();
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    let mut gt = String::new();
    for i in 0..n {
        let rgb = image::RgbImage::from_fn(W, H, |u, v| image::Rgb(colour(u, v, i)));
        rgb.save(dir.join(format!("rgb/{:04}.png", i + 1))).unwrap();
        let d =
            image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(W, H, |u, v| image::Luma([depth_mm(u, v, i)]));
        d.save(dir.join(format!("depth/{:04}.png", i + 1))).unwrap();
        gt += &format!("{},{},12,12\n", 11 + 2 * i, 13);
    }
    std::fs::write(dir.join("groundtruth_rect.txt"), gt).unwrap();
    calib().save(&dir.join("calib.json")).unwrap();
    dir
}

fn frame(i: u32) -> Frame {
    let rgb: Vec<u8> = (0..H).flat_map(|v| (0..W).flat_map(move |u| colour(u, v, i))).collect();
    let raw: Vec<u16> = (0..H).flat_map(|v| (0..W).map(move |u| depth_mm(u, v, i))).collect();
    Frame::new(W, H, rgb).with_depth(DepthPlane::new(W, H, raw, Arc::new(calib())))
}

fn open_err(p: &Path) -> String {
    Sequence::open(p).and_then(|s| s.frame(0).map(|_| s)).map(|_| ()).unwrap_err().to_string()
}

#[test]
fn rgbd_folders_read_as_frames_with_depth_and_bad_ones_are_named() {
    let dir = fixture("rgbd-read", 4);
    let seq = Sequence::open(&dir).unwrap();
    assert!(seq.has_depth());
    assert_eq!(seq.len(), Some(4));
    assert_eq!(seq.ground_truth.as_ref().map(|g| g.len()), Some(4));
    let f = seq.frame(2).unwrap();
    let d = f.depth.as_ref().expect("depth plane");
    assert_eq!((d.width, d.height), (W, H));
    assert_eq!(d.raw[(5 * W + 7) as usize], depth_mm(7, 5, 2));
    assert_eq!(d.calib.intrinsics, calib().intrinsics);
    // the reader thread and the block reader give the same frames
    let a: Vec<_> = seq.reader().unwrap().map(|r| r.unwrap().frame.depth.unwrap().raw.clone()).collect();
    let b: Vec<_> = seq.block_reader(3).unwrap().map(|r| r.unwrap().frame.depth.unwrap().raw.clone()).collect();
    assert_eq!(a.len(), 4);
    assert_eq!(a, b);

    // a missing depth frame
    let dir = fixture("rgbd-missing", 4);
    std::fs::remove_file(dir.join("depth/0004.png")).unwrap();
    let e = open_err(&dir);
    assert!(e.contains("0004") && e.contains("no depth frame"), "{e}");
    // one more depth frame than colour frames
    let dir = fixture("rgbd-extra", 3);
    std::fs::copy(dir.join("depth/0003.png"), dir.join("depth/0004.png")).unwrap();
    let e = open_err(&dir);
    assert!(e.contains("0004.png") && e.contains("3 colour, 4 depth"), "{e}");
    // an 8-bit depth frame
    let dir = fixture("rgbd-8bit", 3);
    image::GrayImage::new(W, H).save(dir.join("depth/0001.png")).unwrap();
    let e = open_err(&dir);
    assert!(e.contains("depth/0001.png") && e.contains("16-bit"), "{e}");
    // a depth frame of another size
    let dir = fixture("rgbd-size", 3);
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(W / 2, H).save(dir.join("depth/0001.png")).unwrap();
    let e = open_err(&dir);
    assert!(e.contains("depth/0001.png") && e.contains("24x40"), "{e}");
    // a bad calib.json, and none
    let dir = fixture("rgbd-calib", 3);
    std::fs::write(dir.join("calib.json"), "{\"intrinsics\": 3}").unwrap();
    let e = open_err(&dir);
    assert!(e.contains("calib.json"), "{e}");
    std::fs::remove_file(dir.join("calib.json")).unwrap();
    let e = open_err(&dir);
    assert!(e.contains("calib.json"), "{e}");
    // rgb/ without depth/
    let dir = fixture("rgbd-nodepth", 3);
    std::fs::remove_dir_all(dir.join("depth")).unwrap();
    let e = open_err(&dir);
    assert!(e.contains("depth"), "{e}");
}

/// Sobel of a plane of f64 values (the header's formulas), borders clamped.
fn sobel(z: &dyn Fn(i32, i32) -> f64, x: i32, y: i32) -> [f64; 4] {
    let p = |dx: i32, dy: i32| z((x + dx).clamp(0, W as i32 - 1), (y + dy).clamp(0, H as i32 - 1));
    let zx = ((p(1, -1) + 2.0 * p(1, 0) + p(1, 1)) - (p(-1, -1) + 2.0 * p(-1, 0) + p(-1, 1))) / 8.0;
    let zy = ((p(-1, 1) + 2.0 * p(0, 1) + p(1, 1)) - (p(-1, -1) + 2.0 * p(0, -1) + p(1, -1))) / 8.0;
    let dxx = |dy: i32| p(-1, dy) - 2.0 * p(0, dy) + p(1, dy);
    let dyy = |dx: i32| p(dx, -1) - 2.0 * p(dx, 0) + p(dx, 1);
    let zxx = (dxx(-1) + 2.0 * dxx(0) + dxx(1)) / 4.0;
    let zyy = (dyy(-1) + 2.0 * dyy(0) + dyy(1)) / 4.0;
    [zx, zy, zxx, zyy]
}

#[test]
fn depth_features_match_f64_references() {
    let f = frame(0);
    let k = calib();
    let set = FeatureSet::full();
    assert_eq!(set.len(), 22);
    let region = IRect::new(2, 14, 40, 24);
    let st = compute_features(&f, region, set);
    assert_eq!(st.d, 23, "22 features and the validity channel");
    let z = |x: i32, y: i32| depth_mm(x as u32, y as u32, 0) as f64 * 0.001;
    let col = |f: Feature| set.stored().features().iter().position(|&g| g == f).unwrap();
    let mut checked = 0;
    for y in 0..region.h {
        for x in 0..region.w {
            let (u, v) = (region.x + x, region.y + y);
            let near_hole_or_edge = (-1..=1).any(|j| (-1..=1).any(|i| z(u + i, v + j) == 0.0));
            let px = st.pixel(x as usize, y as usize);
            if near_hole_or_edge {
                assert!(px.iter().all(|&p| p == 0.0), "pixel ({u},{v}) by a hole is zeroed");
                continue;
            }
            assert_eq!(px[col(Feature::Valid)], 1.0);
            assert!((px[col(Feature::Z)] - z(u, v)).abs() < 1e-12);
            let g = sobel(&z, u, v);
            for (f, r) in [(Feature::Zx, g[0]), (Feature::Zy, g[1]), (Feature::Zxx, g[2]), (Feature::Zyy, g[3])] {
                assert!((px[col(f)] - r).abs() < 1e-12, "{} at ({u},{v}): {} vs {r}", f.name(), px[col(f)]);
            }
            assert!((px[col(Feature::GradZ)] - g[0].hypot(g[1])).abs() < 1e-12);
            let w = k.back_project(u as f64, v as f64, z(u, v));
            for (i, f) in [Feature::Xw, Feature::Yw, Feature::Zw].into_iter().enumerate() {
                assert!((px[col(f)] - w[i]).abs() < 1e-12, "{} at ({u},{v})", f.name());
            }
            // inside the plane (away from the box's edges) the derivatives are the slopes
            let flat = (-1..=1).all(|j| (-1..=1).all(|i| (z(u + i, v + j) - z(u, v)).abs() < 0.1));
            if flat {
                assert!((px[col(Feature::Zx)] - 0.004).abs() < 1e-12 && (px[col(Feature::Zy)] - 0.002).abs() < 1e-12);
                // the normal against the cross product of central differences of the
                // back-projected points (exact here: z linear in u, v)
                let p = |i: i32, j: i32| k.unproject((u + i) as f64, (v + j) as f64, z(u + i, v + j));
                let tu: Vec<f64> = (0..3).map(|c| (p(1, 0)[c] - p(-1, 0)[c]) / 2.0).collect();
                let tv: Vec<f64> = (0..3).map(|c| (p(0, 1)[c] - p(0, -1)[c]) / 2.0).collect();
                let n = [tu[1] * tv[2] - tu[2] * tv[1], tu[2] * tv[0] - tu[0] * tv[2], tu[0] * tv[1] - tu[1] * tv[0]];
                let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                let s = if n[2] > 0.0 { -1.0 } else { 1.0 } / len;
                assert!((px[col(Feature::Nx)] - n[0] * s).abs() < 1e-9, "Nx at ({u},{v})");
                assert!((px[col(Feature::Ny)] - n[1] * s).abs() < 1e-9, "Ny at ({u},{v})");
                let m = surface_normal(&k, [1.0, 0.0, 1.0, 0.0], u as f64, v as f64, z(u, v), 0.004, 0.002);
                assert!((m[0] * m[0] + m[1] * m[1] + m[2] * m[2] - 1.0).abs() < 1e-12 && m[2] < 0.0);
                checked += 1;
            }
        }
    }
    assert!(checked > 300, "{checked} plane pixels checked");
}

/// The regularised covariance of `samples` computed directly in f64 (two-pass).
fn direct(samples: &[Vec<f64>]) -> SymMat {
    let d = samples[0].len();
    let n = samples.len() as f64;
    let mean: Vec<f64> = (0..d).map(|i| samples.iter().map(|s| s[i]).sum::<f64>() / n).collect();
    let mut c = SymMat::zeros(d);
    for i in 0..d {
        for j in i..d {
            let v: f64 = samples.iter().map(|s| (s[i] - mean[i]) * (s[j] - mean[j])).sum::<f64>() / (n - 1.0);
            c.set(i, j, if i == j { v * (1.0 + 1e-4) + 1e-6 } else { v });
        }
    }
    c
}

#[test]
fn a_window_half_holes_has_the_covariance_of_its_valid_half() {
    let f = frame(0);
    let k = calib();
    let set = FeatureSet::parse("R,X,Y,Z,Xw,Zw").unwrap();
    let region = IRect::new(20, 0, 24, 20);
    let it = IntegralTensor::build(&compute_features(&f, region, set));
    // the hole block is u 30..36, v 4..12: this window is half holes
    let win = IRect::new(24, 4, 12, 8);
    let mut c = SymMat::zeros(6);
    it.covariance(&win.relative_to(&region), &mut c);
    let mut samples = Vec::new();
    for v in win.y..win.y + win.h {
        for u in win.x..win.x + win.w {
            let raw = depth_mm(u as u32, v as u32, 0);
            if raw == 0 {
                continue;
            }
            let z = raw as f64 * 0.001;
            let w = k.back_project(u as f64, v as f64, z);
            let r = colour(u as u32, v as u32, 0)[0] as f64;
            samples.push(vec![r, (u - region.x) as f64, (v - region.y) as f64, z, w[0], w[2]]);
        }
    }
    assert_eq!(samples.len(), 48, "half of the 96 pixels are valid");
    let want = direct(&samples);
    assert!(c.rel_frobenius(&want) < 1e-9, "{:?} vs {:?}", c, want);
    // a window of holes only: the regularisation alone, never NaN
    let holes = IRect::new(30, 4, 6, 8);
    it.covariance(&holes.relative_to(&region), &mut c);
    for i in 0..6 {
        for j in 0..6 {
            assert_eq!(c.get(i, j), if i == j { 1e-6 } else { 0.0 });
        }
    }
    // colour-only descriptors store and compute exactly what a colour frame gives
    let colour_set = FeatureSet::all();
    assert_eq!(colour_set.stored(), colour_set);
    let a = compute_features(&f, region, colour_set);
    let b = compute_features(&Frame::new(W, H, f.rgb.clone()), region, colour_set);
    assert_eq!(a.d, 11);
    assert_eq!(a.data[..a.region.w as usize * a.region.h as usize * 11], b.data[..b.data.len()]);
}

#[test]
fn the_gpu_refuses_depth_features_by_name() {
    let f = frame(0);
    let set = FeatureSet::parse("R,G,Z,Xw").unwrap();
    let batch = covtrack::engine::WindowBatch {
        region: IRect::new(0, 0, 20, 20),
        windows: vec![IRect::new(0, 0, 8, 8)],
        sub: set,
    };
    let e = covtrack::gpu::plan::Plan::new(&f, set, &[batch], 1 << 30, "test").err().unwrap().to_string();
    assert!(e.contains("Z,Xw") && e.contains("GPU"), "{e}");
}

fn run(args: &[&str]) -> (bool, String, String) {
    let o = std::process::Command::new(common::bin()).args(args).output().unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn track_and_optimise_an_rgbd_sequence() {
    let dir = fixture("rgbd-track", 6);
    let seq = dir.to_str().unwrap();
    let json = dir.join("r.json");
    let (ok, _, err) = run(&[
        "track",
        seq,
        "--features",
        "R,G,B,X,Y,Z,Zx,Zy,Xw",
        "--backend",
        "cpu",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!((r["frames"].as_u64(), r["complete"].as_bool()), (Some(6), Some(true)));
    assert!(r["metrics"]["mean_iou"].as_f64().unwrap() > 0.3, "{}", r["metrics"]);
    // the original mode too
    let (ok, _, err) = run(&["track", seq, "--features", "rgbd", "--mode", "original", "--backend", "cpu"]);
    assert!(ok, "{err}");

    // a depth feature on a colour-only sequence is a usage error naming the features
    let colour = common::tmpdir("rgbd-colour");
    std::fs::create_dir_all(colour.join("img")).unwrap();
    for i in 1..=3 {
        std::fs::copy(dir.join(format!("rgb/{i:04}.png")), colour.join(format!("img/{i:04}.png"))).unwrap();
    }
    let (ok, _, err) = run(&["track", colour.to_str().unwrap(), "--init", "11,13,12,12", "--features", "R,Z,Zx"]);
    assert!(!ok && err.contains("Z,Zx") && err.contains("RGB-D"), "{err}");

    // exhaustive scoring of the 22 features is refused with the count
    let out = dir.join("ex");
    let o = std::process::Command::new(common::bin())
        .args(["optimize", seq, "--algorithm", "exhaustive", "--cost", "counted", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("4194303") && err.contains("22"), "{err}");

    // a GA over the 22 genes reports the share of the space it visited
    let out = dir.join("ga");
    common::optimize([
        seq,
        "--generations",
        "2",
        "--population",
        "6",
        "--cost",
        "counted",
        "--no-plots",
        "--out",
        out.to_str().unwrap(),
    ]);
    let s = common::summary(&out);
    assert_eq!(s["genes"].as_u64(), Some(22));
    assert_eq!(s["space"].as_u64(), Some((1 << 22) - 1));
    let ev = s["evaluations"].as_f64().unwrap();
    assert!(ev >= 6.0);
    assert!((s["visited"].as_f64().unwrap() - ev / ((1u64 << 22) - 1) as f64).abs() < 1e-15);
    let front = std::fs::read_to_string(out.join("front.csv")).unwrap();
    let bits = front.lines().nth(1).unwrap().split(',').next().unwrap().to_string();
    assert_eq!(bits.len(), 22, "{front}");
}
