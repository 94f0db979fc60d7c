//! The simulated lab school (issue 27, items 1-2): rendering is the same bytes for a seed
//! and any number of threads, depth back-projects to the surfaces the renderer hit, holes
//! are 0 and never a distance, the same-clothes pair crosses and one hides the other, and
//! `lab-sim` writes the documented layout or refuses bad arguments by name. Frames are
//! small (160x120) to keep the suite fast.

use clap::Parser;
use covtrack::lab::render::{Coverage, Renderer};
use covtrack::lab::sensor::kinect_intrinsics;
use covtrack::lab::{default_sensors, DepthModel, World, WorldSettings};
use covtrack::rgbd::SensorCalib;

fn world(seed: u64, frames: usize) -> World {
    World::new(&WorldSettings { seed, frames, people: 4, ..Default::default() }).unwrap()
}

fn sensors(w: &World, n: usize, width: u32, height: u32) -> Vec<SensorCalib> {
    default_sensors(w.settings.room, n, kinect_intrinsics(width, height), &DepthModel::kinect_v1(), 30.0).unwrap()
}

fn key(seed: u64, sensor: usize, frame: usize) -> u64 {
    covtrack::lab::record::frame_key(seed, sensor, frame)
}

#[test]
fn rendering_is_bit_for_bit_deterministic_and_seeded() {
    let model = DepthModel::kinect_v1();
    let shot = |seed: u64, threads: usize| {
        let w = world(seed, 40);
        let c = &sensors(&w, 2, 160, 120)[1];
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let r = Renderer::new(&w, c.intrinsics, c.sensor_from_world);
            let out = r.render_new(&w, &w.bodies(30));
            let (mut rgb, mut depth) = (Vec::new(), Vec::new());
            model.apply(&out, c.intrinsics.fx, key(seed, 1, 30), &mut rgb, &mut depth);
            (out, rgb, depth)
        })
    };
    let a = shot(1, 1);
    let b = shot(1, 3);
    assert!(a == b, "the same seed rendered differently on 1 and 3 threads");
    assert!(a.0.id.iter().any(|&i| i > 0), "no child in view");
    let c = shot(2, 2);
    assert!(a.1 != c.1 && a.2 != c.2, "seeds 1 and 2 gave the same frame");
}

#[test]
fn depth_back_projects_to_the_surfaces_hit() {
    let w = world(3, 30);
    let c = &sensors(&w, 1, 160, 120)[0];
    let r = Renderer::new(&w, c.intrinsics, c.sensor_from_world);
    let bodies = w.bodies(20);
    let out = r.render_new(&w, &bodies);
    let fx = c.intrinsics.fx;
    let (mut rgb, mut clean, mut noisy) = (Vec::new(), Vec::new(), Vec::new());
    let ideal = DepthModel::noise_free();
    ideal.apply(&out, fx, key(3, 0, 20), &mut rgb, &mut clean);
    let kinect = DepthModel { holes: false, ..DepthModel::kinect_v1() };
    kinect.apply(&out, fx, key(3, 0, 20), &mut rgb, &mut noisy);
    let (mut checked, mut on_children, mut chi2, mut n_noisy) = (0, 0, 0.0, 0);
    for v in 0..120 {
        for u in 0..160 {
            let i = v * 160 + u;
            let hit = r.cast(&w, &bodies, u, v);
            assert_eq!(out.depth[i], hit.z as f32, "render and cast disagree at ({u}, {v})");
            assert_eq!(out.id[i], hit.id);
            let ray = r.ray(u as f64, v as f64);
            let len = (ray[0] * ray[0] + ray[1] * ray[1] + ray[2] * ray[2]).sqrt();
            let step = ideal.step(hit.z);
            if let Some(z) = c.metres(clean[i]) {
                let p = c.back_project(u as f64, v as f64, z);
                let e = ((p[0] - hit.point[0]).powi(2) + (p[1] - hit.point[1]).powi(2) + (p[2] - hit.point[2]).powi(2))
                    .sqrt();
                assert!(e <= 0.5 * step * len + 1e-9, "({u}, {v}) at {} m: {e} m off (step {step})", hit.z);
                checked += 1;
                on_children += (hit.id > 0) as usize;
            } else {
                assert!(hit.z < 0.5 + step || hit.z > 4.5 - step, "({u}, {v}) at {} m lost without holes", hit.z);
            }
            if let Some(z) = c.metres(noisy[i]) {
                let s = kinect.sigma(hit.z);
                let e = z - hit.z;
                assert!(e.abs() <= 0.55 * step + 3.47 * s, "({u}, {v}) at {} m: noise {e} m", hit.z);
                chi2 += e * e / (s * s + step * step / 12.0);
                n_noisy += 1;
            }
        }
    }
    assert!(checked > 160 * 120 / 3 && on_children > 50, "{checked} pixels, {on_children} on children");
    let ratio = chi2 / n_noisy as f64;
    assert!((0.7..1.3).contains(&ratio), "noise variance {ratio} x the model's");
}

#[test]
fn holes_are_zero_never_a_distance() {
    let w = world(1, 40);
    let model = DepthModel::kinect_v1();
    let (mut dark, mut dark_lost, mut far, mut shadowed, mut holes, mut n) = (0, 0, 0, 0, 0, 0);
    for (k, c) in sensors(&w, 2, 160, 120).iter().enumerate() {
        let r = Renderer::new(&w, c.intrinsics, c.sensor_from_world);
        let out = r.render_new(&w, &w.bodies(35));
        let (mut rgb, mut depth) = (Vec::new(), Vec::new());
        model.apply(&out, c.intrinsics.fx, key(1, k, 35), &mut rgb, &mut depth);
        for (i, &raw) in depth.iter().enumerate() {
            let z = out.depth[i] as f64;
            n += 1;
            if raw == 0 {
                holes += 1;
                if z > 0.6 && z < 4.4 && out.albedo[i] >= 20 && out.id[i] == 0 {
                    // a lit surface in range: a shadow, an edge or a dropout
                    shadowed += 1;
                }
                continue;
            }
            assert!((500..=4500).contains(&raw), "reading {raw} mm outside the range");
            assert!((raw as f64 / 1000.0 - z).abs() < 0.2, "reading {raw} mm for a surface at {z} m");
            // noise may bring a surface a little beyond the range into it, no more
            assert!(z < 4.75, "a surface at {z} m read as {raw}");
            if out.albedo[i] < 20 {
                dark += 1;
            }
        }
        for (i, &raw) in depth.iter().enumerate() {
            if out.albedo[i] < 20 {
                dark_lost += (raw == 0) as usize;
            }
            if out.depth[i] > 4.75 {
                far += 1;
                assert_eq!(raw, 0);
            }
        }
    }
    assert!(dark_lost > 20 && dark_lost > 4 * dark, "dark surfaces: {dark_lost} lost, {dark} read");
    assert!(far > 0 && shadowed > 0, "far {far}, shadowed {shadowed}");
    let share = holes as f64 / n as f64;
    assert!((0.01..0.6).contains(&share), "hole share {share}");
}

#[test]
fn the_same_clothes_pair_crosses_and_one_hides_the_other() {
    let w = world(1, 150);
    let (a, b) = w.pair;
    assert_eq!(w.child(a).unwrap().clothes, w.child(b).unwrap().clothes);
    let mut closest = (f64::INFINITY, 0);
    for f in 0..150 {
        let (p, q) = (w.state(a, f).unwrap(), w.state(b, f).unwrap());
        let d = ((p.x - q.x).powi(2) + (p.y - q.y).powi(2)).sqrt();
        if d < closest.0 {
            closest = (d, f);
        }
    }
    assert!(closest.0 < 0.6 && closest.0 > 0.25, "closest floor distance {} m at frame {}", closest.0, closest.1);
    let hidden = |cov: &Coverage, by: u16| cov.hidden_by.iter().find(|h| h.0 == by).map_or(0, |h| h.1);
    let mut best = 0.0f64;
    for c in sensors(&w, 2, 160, 120) {
        let r = Renderer::new(&w, c.intrinsics, c.sensor_from_world);
        for f in (closest.1.saturating_sub(30)..(closest.1 + 30).min(150)).step_by(3) {
            let bodies = w.bodies(f);
            let out = r.render_new(&w, &bodies);
            for (x, y) in [(a, b), (b, a)] {
                let cov = r.coverage(&bodies[x as usize - 1], &out);
                assert_eq!(cov.visible + cov.hidden_by.iter().map(|h| h.1).sum::<usize>(), cov.unoccluded);
                if cov.unoccluded > 0 {
                    best = best.max(hidden(&cov, y) as f64 / cov.unoccluded as f64);
                }
            }
        }
    }
    assert!(best > 0.3, "at most {best} of one child hidden by the other");
}

fn cli(args: &[&str]) -> covtrack::Result<()> {
    let cli = covtrack::cli::Cli::try_parse_from(std::iter::once("covtrack").chain(args.iter().copied()))
        .map_err(|e| covtrack::Error::input(e.to_string()))?;
    covtrack::cli::run(cli)
}

#[test]
fn lab_sim_writes_the_layout() {
    let dir = std::env::temp_dir().join(format!("covtrack-lab-sim-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    let base = ["lab-sim", "--people", "2", "--sensors", "1", "--width", "160", "--height", "120", "--out", d];
    cli(&[&base[..], &["--frames", "5", "--png", "--target", "2"]].concat()).unwrap();
    let s = dir.join("sensor0");
    for f in 1..=5 {
        let rgb = image::open(s.join(format!("rgb/{f:04}.png"))).unwrap();
        assert_eq!((rgb.width(), rgb.height()), (160, 120));
        let depth = image::open(s.join(format!("depth/{f:04}.png"))).unwrap();
        let image::DynamicImage::ImageLuma16(depth) = depth else { panic!("depth is not 16-bit grey") };
        assert_eq!(depth.dimensions(), (160, 120));
        assert!(depth.pixels().any(|p| p.0[0] == 0) && depth.pixels().any(|p| (500..=4500).contains(&p.0[0])));
    }
    assert!(!s.join("rgb/0006.png").exists());
    let calib = SensorCalib::load(&s.join("calib.json")).unwrap();
    assert_eq!((calib.intrinsics.width, calib.depth_scale), (160, 0.001));
    let gt = covtrack::sequence::parse_ground_truth(&s.join("groundtruth_rect.txt")).unwrap();
    assert_eq!(gt.len(), 5);
    for b in gt.iter().flatten() {
        assert!(b.x >= 1.0 && b.y >= 1.0 && b.x + b.w - 1.0 <= 160.0 && b.y + b.h - 1.0 <= 120.0, "{b:?}");
    }
    let occ = std::fs::read_to_string(s.join("occlusion.csv")).unwrap();
    assert_eq!(occ.lines().count(), 6);
    let tracks = std::fs::read_to_string(dir.join("world_tracks.csv")).unwrap();
    let lines: Vec<&str> = tracks.lines().collect();
    assert_eq!(lines[0], "frame,id,x,y,z,height");
    assert_eq!(lines.len(), 1 + 5 * 2);
    assert!(lines[1].starts_with("1,1,") && lines[10].starts_with("5,2,"));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("world.json")).unwrap()).unwrap();
    assert_eq!(json["settings"]["seed"], 1);
    assert_eq!(json["target"], 2);
    // JPEG by default
    cli(&[&base[..], &["--frames", "1"]].concat()).unwrap();
    assert!(image::open(s.join("rgb/0001.jpg")).is_ok());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn lab_sim_refuses_bad_arguments_by_name() {
    let dir = std::env::temp_dir().join(format!("covtrack-lab-bad-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    for (args, want) in [
        (vec!["--sensors", "0"], "--sensors 0"),
        (vec!["--frames", "0"], "--frames 0"),
        (vec!["--people", "3", "--target", "4"], "--target 4"),
        (vec!["--target", "0"], "--target 0"),
        (vec!["--people", "1"], "--people 1"),
        (vec!["--width", "8"], "--width 8"),
        (vec!["--fps", "0"], "--fps 0"),
    ] {
        let all = [&["lab-sim", "--out", d][..], &args[..]].concat();
        let err = cli(&all).unwrap_err().to_string();
        assert!(err.contains(want), "{args:?}: {err}");
    }
    assert!(!dir.exists(), "a refused run wrote {d}");
}
