//! Calibration on synthetic cameras with noise: normalised DLT -> K, R, C; world point ->
//! pan/tilt from the recovered pose; the look-up-table alternative.

mod common;

use covtrack::camera::geometry::{decompose, dlt, reprojection_error, rot, PanTiltLut, PtzPose};
use nalgebra::{Matrix3, Matrix3x4, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn gauss(r: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = r.gen_range(1e-12..1.0);
    let u2: f64 = r.gen();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// A PTZ camera at C, base frame rotated by `base` from the world, looking at (pan, tilt).
struct Synth {
    k: Matrix3<f64>,
    r: Matrix3<f64>,
    c: Vector3<f64>,
    base: Matrix3<f64>,
}

fn synth(pan: f64, tilt: f64) -> Synth {
    let k = Matrix3::new(820.0, 0.0, 322.0, 0.0, 815.0, 238.0, 0.0, 0.0, 1.0);
    let base = rot(12.0, -3.0).transpose(); // base-from-world
    let r = rot(pan, tilt).transpose() * base; // camera-from-world
    Synth { k, r, c: Vector3::new(1.5, -3.0, -10.0), base }
}

fn project(s: &Synth, x: &Vector3<f64>) -> Vector2<f64> {
    let p = s.k * s.r * (x - s.c);
    Vector2::new(p.x / p.z, p.y / p.z)
}

fn angle_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let r = a.transpose() * b;
    (((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0)).acos().to_degrees()
}

#[test]
fn dlt_recovers_k_r_c_with_noise() {
    let s = synth(8.0, -6.0);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut w = Vec::new();
    let mut im = Vec::new();
    while w.len() < 100 {
        // points in a 6 x 4 x 6 m volume in front of the camera
        let x = Vector3::new(rng.gen_range(-2.0..5.0), rng.gen_range(-6.0..0.0), rng.gen_range(-5.0..8.0));
        let u = project(&s, &x);
        if u.x > 0.0 && u.x < 640.0 && u.y > 0.0 && u.y < 480.0 {
            w.push(x);
            im.push(u + Vector2::new(gauss(&mut rng), gauss(&mut rng)) * 0.5); // 0.5 px noise
        }
    }
    let p = dlt(&w, &im).unwrap();
    let (k, r, c) = decompose(&p).unwrap();
    let fx_err = (k[(0, 0)] - 820.0).abs() / 820.0;
    let c_err = (c - s.c).norm();
    let r_err = angle_between(&r, &s.r);
    eprintln!(
        "DLT: fx error {:.3}%, centre error {:.3} m, rotation error {:.3} deg, K = {:.1?}",
        fx_err * 100.0,
        c_err,
        r_err,
        k.as_slice()
    );
    // stated recovered errors with 0.5 px noise, 100 points in a deep volume
    assert!(fx_err < 0.01, "fx {}", k[(0, 0)]);
    assert!(
        (k[(1, 1)] - 815.0).abs() / 815.0 < 0.01
            && (k[(0, 2)] - 322.0).abs() < 10.0
            && (k[(1, 2)] - 238.0).abs() < 10.0,
        "{k}"
    );
    assert!(c_err < 0.1, "centre {c}"); // camera 10 m from the points
    assert!(r_err < 1.0, "rotation error {r_err}");
    // reprojection of the noisy points: close to the noise level
    let rms = (w
        .iter()
        .zip(&im)
        .map(|(x, u)| {
            let q = p * x.push(1.0);
            (Vector2::new(q.x / q.z, q.y / q.z) - u).norm_squared()
        })
        .sum::<f64>()
        / w.len() as f64)
        .sqrt();
    assert!(rms < 1.0, "reprojection rms {rms}");
    // world point -> pan/tilt from the recovered pose vs the true pose
    let pose = PtzPose::from_projection(&p, 8.0, -6.0).unwrap();
    let mut worst: f64 = 0.0;
    for _ in 0..50 {
        let x = Vector3::new(rng.gen_range(-5.0..8.0), rng.gen_range(-6.0..0.0), rng.gen_range(0.0..10.0));
        let (pa, ta) = pose.world_to_pan_tilt(&x);
        let d = s.base * (x - s.c);
        let (pt, tt) = covtrack::camera::geometry::dir_to_pan_tilt(&d);
        worst = worst.max((pa - pt).abs()).max((ta - tt).abs());
    }
    eprintln!("pose: worst pan/tilt error {worst:.3} deg");
    assert!(worst < 1.0, "worst pan/tilt error {worst}"); // dominated by the principal-point / rotation trade-off of the DLT
}

#[test]
fn dlt_rejects_bad_input() {
    let w = vec![Vector3::new(0.0, 0.0, 1.0); 5];
    let i = vec![Vector2::new(0.0, 0.0); 5];
    assert!(dlt(&w, &i).unwrap_err().to_string().contains("at least 6"));
    let w6 = vec![Vector3::new(0.0, 0.0, 1.0); 6];
    assert!(dlt(&w6, &i).unwrap_err().to_string().contains("6 world points but 5"));
    // a noise-free exact camera is recovered to numerical precision
    let s = synth(0.0, 0.0);
    let w: Vec<Vector3<f64>> =
        (0..8).map(|i| Vector3::new((i % 2) as f64, ((i / 2) % 2) as f64, (i / 4) as f64 + 0.3 * i as f64)).collect();
    let im: Vec<Vector2<f64>> = w.iter().map(|x| project(&s, x)).collect();
    let (k, _, c) = decompose(&dlt(&w, &im).unwrap()).unwrap();
    assert!((k[(0, 0)] - 820.0).abs() < 1e-6 && (c - s.c).norm() < 1e-8, "{k} {c}");
    let _: Matrix3x4<f64> = Matrix3x4::zeros();
}

#[test]
fn lookup_table_interpolates_ground_points() {
    let s = synth(0.0, 0.0);
    let truth = |x: &Vector3<f64>| covtrack::camera::geometry::dir_to_pan_tilt(&(s.base * (x - s.c)));
    // records on a 1 m grid of the ground plane y = 0 (what an operator would collect)
    let mut lut = PanTiltLut::default();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for gx in -5..=5 {
        for gz in 0..=10 {
            let x = Vector3::new(gx as f64, 0.0, gz as f64);
            let (p, t) = truth(&x);
            lut.add(x, p + 0.02 * gauss(&mut rng), t + 0.02 * gauss(&mut rng)); // 0.02 deg recording noise
        }
    }
    let mut worst: f64 = 0.0;
    for _ in 0..100 {
        let x = Vector3::new(rng.gen_range(-4.5..4.5), 0.0, rng.gen_range(0.5..9.5));
        let (p, t) = lut.lookup(&x).unwrap();
        let (pt, tt) = truth(&x);
        worst = worst.max((p - pt).abs()).max((t - tt).abs());
    }
    eprintln!("LUT: worst pan/tilt error between grid points {worst:.3} deg");
    assert!(worst < 0.3, "LUT worst error {worst}");
    assert!(PanTiltLut::default().lookup(&Vector3::zeros()).is_err());
}

/// Noiseless correspondences of `synth(8, -6)`: points in a deep volume, in view.
fn noiseless(n: usize, seed: u64) -> (Synth, Vec<Vector3<f64>>, Vec<Vector2<f64>>) {
    let s = synth(8.0, -6.0);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut w, mut im) = (Vec::new(), Vec::new());
    while w.len() < n {
        let x = Vector3::new(rng.gen_range(-2.0..5.0), rng.gen_range(-6.0..0.0), rng.gen_range(-5.0..8.0));
        let u = project(&s, &x);
        if u.x > 0.0 && u.x < 640.0 && u.y > 0.0 && u.y < 480.0 {
            w.push(x);
            im.push(u);
        }
    }
    (s, w, im)
}

#[test]
fn dlt_noiseless_reprojection_and_scale_invariant_degeneracy() {
    let (s, w, im) = noiseless(30, 21);
    let p = dlt(&w, &im).unwrap();
    let (rms, max) = reprojection_error(&p, &w, &im);
    eprintln!("DLT, 30 noiseless points: reprojection RMS {rms:.2e} px, max {max:.2e} px");
    assert!(rms < 0.5 && max < 0.5, "{rms} {max}");
    // the same scene in other units (km, um) and far from the origin: the degeneracy
    // test must not depend on the scale (before: |det M| < 1e-15 refused the km case)
    for (scale, offset) in [(1e-6, 0.0), (1e6, 0.0), (1.0, 1e5)] {
        let ws: Vec<Vector3<f64>> = w.iter().map(|x| x * scale + Vector3::repeat(offset)).collect();
        let ps = dlt(&ws, &im).unwrap_or_else(|e| panic!("scale {scale}, offset {offset}: {e}"));
        let (rms, _) = reprojection_error(&ps, &ws, &im);
        let (k, _, c) = decompose(&ps).unwrap();
        assert!(rms < 0.5, "scale {scale}: rms {rms}");
        assert!((k[(0, 0)] - 820.0).abs() < 0.5, "scale {scale}: fx {}", k[(0, 0)]);
        let ct = s.c * scale + Vector3::repeat(offset);
        assert!((c - ct).norm() < 1e-4 * scale, "scale {scale}: centre {c} vs {ct}");
    }
    // coplanar points (a floor) are refused with a clear message, at any scale
    for scale in [1e-3, 1.0, 1e3] {
        let plane: Vec<Vector3<f64>> =
            (0..12).map(|i| Vector3::new((i % 4) as f64, 0.0, (i / 4) as f64 + 2.0)).collect();
        let pim: Vec<Vector2<f64>> = plane.iter().map(|x| project(&s, x)).collect();
        let ps: Vec<Vector3<f64>> = plane.iter().map(|x| x * scale).collect();
        let e = dlt(&ps, &pim).expect_err("coplanar accepted").to_string();
        assert!(e.contains("coplanar"), "{e}");
    }
    // a tilted plane far from the axes: still a plane
    let n = Vector3::new(0.3, 0.8, -0.52).normalize();
    let (a, b) = (n.cross(&Vector3::x()).normalize(), n.cross(&n.cross(&Vector3::x())).normalize());
    let tilted: Vec<Vector3<f64>> =
        (0..10).map(|i| Vector3::new(1.0, -3.0, 2.0) + a * (i % 5) as f64 + b * (i / 5) as f64 * 2.0).collect();
    let tim: Vec<Vector2<f64>> = tilted.iter().map(|x| project(&s, x)).collect();
    assert!(dlt(&tilted, &tim).expect_err("tilted plane accepted").to_string().contains("coplanar"));
    // too few
    assert!(dlt(&w[..5], &im[..5]).unwrap_err().to_string().contains("at least 6"));
}

#[test]
fn decompose_refuses_a_singular_projection() {
    // before: the identity stood in for the inverse, and a made-up centre came back
    let p = Matrix3x4::new(1.0, 2.0, 3.0, 4.0, 2.0, 4.0, 6.0, 1.0, 0.0, 0.0, 0.0, 1.0);
    let e = decompose(&p).expect_err("singular accepted").to_string();
    assert!(e.contains("singular"), "{e}");
    assert!(PtzPose::from_projection(&p, 0.0, 0.0).is_err());
    assert!(decompose(&Matrix3x4::zeros()).is_err());
}

#[test]
fn cli_calibrate_pose_from_csv() {
    let dir = common::tmpdir("calpose");
    let (s, w, im) = noiseless(20, 4);
    let mut csv = String::from("X,Y,Z,u,v\n# noiseless synthetic points\n");
    for (x, u) in w.iter().zip(&im) {
        csv.push_str(&format!("{},{},{},{},{}\n", x.x, x.y, x.z, u.x, u.y));
    }
    let pts = dir.join("pts.csv");
    std::fs::write(&pts, &csv).unwrap();
    let pose_path = dir.join("pose.json");
    let out = std::process::Command::new(common::bin())
        .args(["calibrate", "pose", "--points", pts.to_str().unwrap(), "--pan", "8", "--tilt=-6", "--out"])
        .arg(&pose_path)
        .output()
        .unwrap();
    let so = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{so} {}", String::from_utf8_lossy(&out.stderr));
    eprintln!("{so}");
    let rms: f64 = so.split("RMS ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
    assert!(rms < 0.5, "{so}");
    // follow --pose reads it; it aims like the true pose
    let pose = PtzPose::load(&pose_path).unwrap();
    let x = Vector3::new(1.0, -2.0, 3.0);
    let (p, t) = pose.world_to_pan_tilt(&x);
    let (pt, tt) = covtrack::camera::geometry::dir_to_pan_tilt(&(s.base * (x - s.c)));
    assert!((p - pt).abs() < 1e-4 && (t - tt).abs() < 1e-4, "({p}, {t}) vs ({pt}, {tt})");
    // coplanar and too few: refused with a clear message
    let flat: String = (0..10)
        .map(|i| {
            let x = Vector3::new((i % 5) as f64, -1.0, (i / 5) as f64 + 3.0);
            let u = project(&s, &x);
            format!("{},{},{},{},{}\n", x.x, x.y, x.z, u.x, u.y)
        })
        .collect();
    for (name, body, want) in [
        ("flat.csv", flat.clone(), "coplanar"),
        ("few.csv", flat.lines().take(4).map(|l| format!("{l}\n")).collect::<String>(), "at least 6"),
    ] {
        let p = dir.join(name);
        std::fs::write(&p, body).unwrap();
        let out = std::process::Command::new(common::bin())
            .args(["calibrate", "pose", "--points", p.to_str().unwrap(), "--out"])
            .arg(dir.join("x.json"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(want), "{name}: {err}");
    }
}
