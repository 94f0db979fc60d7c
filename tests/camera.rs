//! PTZ camera end to end: the VAPIX client against the simulator over real HTTP on
//! 127.0.0.1 (auth, faults, bad replies, streams), the follow loop, master input,
//! preset planning and the CLI.

mod common;

use covtrack::camera::calibrate::{self_calibrate_focal, settle};
use covtrack::camera::follow::{follow, FollowConfig, Init, Strategy};
use covtrack::camera::geometry::ZoomTable;
use covtrack::camera::master::{run_strict, Mapper};
use covtrack::camera::sim::{self, Clock, Faults, SimConfig, World};
use covtrack::camera::vapix::{Credentials, VapixCamera, VapixConfig};
use covtrack::camera::{Camera, PtzPosition};
use covtrack::geometry::BBox;
use covtrack::image::Frame;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

const PASSWORD: &str = "Sup3r-s3cret-pw";

/// A textured still world: smooth blobs plus a checker, so patches are unique.
fn texture(w: u32, h: u32) -> Frame {
    let mut rgb = Vec::with_capacity((w * h * 3) as usize);
    for y in 0..h {
        for x in 0..w {
            let (xf, yf) = (x as f64, y as f64);
            let a = 127.0
                + 60.0 * (xf / 7.3).sin() * (yf / 11.1).cos()
                + 50.0 * ((xf * 0.013 + yf * 0.021).sin() * 3.0).sin();
            let b = 127.0 + 90.0 * ((xf + 2.0 * yf) / 17.0).sin();
            let c = if ((x / 9) + (y / 13)) % 2 == 0 { 200.0 } else { 60.0 };
            rgb.extend_from_slice(&[a.clamp(0.0, 255.0) as u8, b.clamp(0.0, 255.0) as u8, c as u8]);
        }
    }
    Frame::new(w, h, rgb)
}

fn still_cfg(faults: Faults) -> SimConfig {
    let mut c = SimConfig::new(World::Still {
        frame: Arc::new(texture(320, 240)),
        target: Some(BBox::new(150.0, 100.0, 20.0, 40.0)),
    });
    c.faults = faults;
    c.clock = Clock::Step;
    c
}

fn quick() -> VapixConfig {
    VapixConfig {
        connect_timeout: Duration::from_millis(500),
        read_timeout: Duration::from_millis(800),
        request_timeout: Duration::from_millis(1500),
        retries: 1,
        ..VapixConfig::default()
    }
}

fn creds(pw: &str) -> Option<Credentials> {
    Some(Credentials { user: "operator".into(), password: pw.into() })
}

#[test]
fn vapix_client_against_simulator_with_digest_auth() {
    let mut cfg = still_cfg(Faults::none());
    cfg.auth = Some(("operator".into(), PASSWORD.into()));
    let h = sim::start(cfg, "127.0.0.1:0").unwrap();
    let mut cam = VapixCamera::new(&h.url(), VapixConfig { credentials: creds(PASSWORD), ..quick() }).unwrap();
    assert!(!format!("{cam:?}").contains(PASSWORD));
    let l = cam.limits().unwrap();
    assert_eq!((l.min_zoom, l.max_zoom), (1.0, 9999.0));
    let p0 = cam.position().unwrap();
    // absolute move, finite speed: not there after one frame, there after settling
    cam.absolute(Some(p0.pan + 10.0), Some(-5.0), Some(3000.0)).unwrap();
    cam.snapshot().unwrap();
    let mid = cam.position().unwrap();
    assert!((mid.pan - p0.pan).abs() < 9.0, "moved {} deg in one frame", mid.pan - p0.pan);
    let (_, p) = settle(&mut cam, 200).unwrap();
    assert!(
        (p.pan - (p0.pan + 10.0)).abs() < 1e-3 && (p.tilt + 5.0).abs() < 1e-3 && (p.zoom - 3000.0).abs() < 1.0,
        "{p:?}"
    );
    // relative
    cam.relative(-4.0, 2.0, -1000.0).unwrap();
    let (_, p) = settle(&mut cam, 200).unwrap();
    assert!(
        (p.pan - (p0.pan + 6.0)).abs() < 1e-3 && (p.tilt + 3.0).abs() < 1e-3 && (p.zoom - 2000.0).abs() < 1.0,
        "{p:?}"
    );
    // continuous: moves while on, stops on stop
    cam.continuous(50, 0).unwrap();
    for _ in 0..10 {
        cam.snapshot().unwrap();
    }
    let q = cam.position().unwrap();
    assert!((q.pan - p.pan - 10.0 * 20.0 / 30.0).abs() < 0.05, "continuous pan moved {}", q.pan - p.pan);
    cam.stop().unwrap();
    let (_, q2) = settle(&mut cam, 50).unwrap();
    assert!((q2.pan - q.pan).abs() < 1e-3, "no stop delay configured: {} -> {}", q.pan, q2.pan);
    // presets
    cam.preset_set("door").unwrap();
    cam.absolute(Some(0.0), Some(0.0), Some(1.0)).unwrap();
    settle(&mut cam, 200).unwrap();
    let list = cam.preset_list().unwrap();
    assert_eq!(list.values().collect::<Vec<_>>(), vec!["door"]);
    cam.preset_goto("door").unwrap();
    let (_, g) = settle(&mut cam, 200).unwrap();
    assert!((g.pan - q2.pan).abs() < 1e-3, "preset recalled {g:?} vs {q2:?}");
    let e = cam.preset_goto("nosuch").expect_err("an error").to_string();
    assert!(e.contains("no preset named 'nosuch'"), "{e}");
    cam.preset_remove("door").unwrap();
    assert!(cam.preset_list().unwrap().is_empty());
    assert!(cam.preset_set("bad name!").expect_err("an error").to_string().contains("preset name"));
    // center: the clicked pixel ends up in the middle
    cam.absolute(Some(0.0), Some(0.0), Some(1.0)).unwrap();
    let (f0, _) = settle(&mut cam, 200).unwrap();
    cam.center(240.0, 60.0, 320, 240).unwrap();
    let (f1, _) = settle(&mut cam, 200).unwrap();
    let (dx, dy, ncc) = covtrack::camera::calibrate::match_patch(&f0, &f1, (230, 50, 20), 120).unwrap();
    assert!(
        ncc > 0.8 && (240.0 + dx - 159.5).abs() < 3.0 && (60.0 + dy - 119.5).abs() < 3.0,
        "centre moved pixel by ({dx},{dy}), ncc {ncc}"
    );
    // areazoom doubles the magnification
    let before = cam.position().unwrap();
    cam.area_zoom(160.0, 120.0, 200.0, 320, 240).unwrap();
    let (_, az) = settle(&mut cam, 200).unwrap();
    let mag = |z: f64| covtrack::camera::geometry::magnification(z, 10.0);
    assert!((mag(az.zoom) / mag(before.zoom) - 2.0).abs() < 0.01, "{before:?} -> {az:?}");
    cam.move_dir("home").unwrap();
    assert!(cam.move_dir("sideways").is_err());
    // snapshot with truth; the MJPEG stream
    let s = cam.snapshot().unwrap();
    assert_eq!((s.frame.width, s.frame.height), (320, 240));
    assert!(s.truth.is_some());
    let frames: Vec<_> = cam.stream().unwrap().take(3).collect();
    assert_eq!(frames.len(), 3);
    let ids: Vec<usize> = frames.into_iter().map(|f| f.unwrap().truth.unwrap().frame).collect();
    assert!(ids.iter().all(|&i| i == 0), "still world shows frame 0: {ids:?}");
    // absolute x3, relative, continuous, stop, set, goto x2, remove, center, areazoom, home
    assert_eq!(cam.commands_sent(), 13);
}

#[test]
fn refused_auth_and_basic_only_when_offered() {
    let mut cfg = still_cfg(Faults::none());
    cfg.auth = Some(("operator".into(), PASSWORD.into()));
    let h = sim::start(cfg.clone(), "127.0.0.1:0").unwrap();
    let mut bad = VapixCamera::new(&h.url(), VapixConfig { credentials: creds("wrong-guess-pw"), ..quick() }).unwrap();
    let e = bad.position().expect_err("an error").to_string();
    assert!(e.contains("401") && e.contains("refused") && !e.contains("wrong-guess-pw"), "{e}");
    // credentials in the URL: used, and never echoed
    let url = h.url().replace("http://", "http://operator:wrong-guess-pw@");
    let mut bad2 = VapixCamera::new(&url, quick()).unwrap();
    let e = bad2.snapshot().expect_err("an error").to_string();
    assert!(e.contains("401") && !e.contains("wrong-guess-pw"), "{e}");
    assert!(!format!("{bad2:?}").contains("wrong-guess-pw"));
    let mut none = VapixCamera::new(&h.url(), VapixConfig { credentials: None, ..quick() }).unwrap();
    if std::env::var_os("COVTRACK_CAMERA_USER").is_none() {
        let e = none.position().expect_err("an error").to_string();
        assert!(e.contains("needs credentials"), "{e}");
    }
    let url = h.url().replace("http://", &format!("http://operator:{PASSWORD}@"));
    let mut good = VapixCamera::new(&url, quick()).unwrap();
    good.position().unwrap();
    // Basic, because that is all this server offers
    cfg.basic_auth = true;
    let hb = sim::start(cfg, "127.0.0.1:0").unwrap();
    let mut b = VapixCamera::new(&hb.url(), VapixConfig { credentials: creds(PASSWORD), ..quick() }).unwrap();
    b.position().unwrap();
    b.snapshot().unwrap();
}

#[test]
fn unreachable_slow_truncated_garbled_and_missing() {
    // unreachable: a port nobody listens on
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let mut cam = VapixCamera::new(&format!("http://127.0.0.1:{port}"), quick()).unwrap();
    let t = Instant::now();
    let e = cam.position().expect_err("an error").to_string();
    assert!(e.contains("unreachable") && e.contains("2 tries"), "{e}");
    assert!(t.elapsed() < Duration::from_secs(5));
    // slow: replies take 3 s, the client waits 0.8 s per read, 2 tries
    let mut f = Faults::none();
    f.latency_ms = (3000.0, 3000.0);
    let h = sim::start(still_cfg(f), "127.0.0.1:0").unwrap();
    let mut cam = VapixCamera::new(&h.url(), quick()).unwrap();
    let t = Instant::now();
    let e = cam.position().expect_err("an error").to_string();
    assert!(e.contains("not answering") || e.contains("too slow"), "{e}");
    assert!(t.elapsed() < Duration::from_secs(5), "waited {:?}", t.elapsed());
    // truncated images
    let mut f = Faults::none();
    f.truncate_prob = 1.0;
    let h = sim::start(still_cfg(f), "127.0.0.1:0").unwrap();
    let mut cam = VapixCamera::new(&h.url(), quick()).unwrap();
    let e = match cam.snapshot() {
        Ok(s) => panic!("truncated image accepted ({}x{})", s.frame.width, s.frame.height),
        Err(e) => e.to_string(),
    };
    assert!(e.contains("image.cgi") && (e.contains("truncated") || e.contains("cut short")), "{e}");
    // garbled position
    let mut f = Faults::none();
    f.garble_position = true;
    let h = sim::start(still_cfg(f), "127.0.0.1:0").unwrap();
    let mut cam = VapixCamera::new(&h.url(), quick()).unwrap();
    let e = cam.position().expect_err("an error").to_string();
    assert!(e.contains("query=position") && e.contains("not a number"), "{e}");
    // wrong path: 404
    let mut cam = VapixCamera::new(&format!("{}/nope", h.url()), quick()).unwrap();
    let e = cam.limits().expect_err("an error").to_string();
    assert!(e.contains("404"), "{e}");
}

fn seq_cfg(path: &std::path::Path, faults: Faults, seed: u64) -> SimConfig {
    let mut c = SimConfig::new(World::open(path).unwrap());
    c.faults = faults;
    c.seed = seed;
    c.clock = Clock::Step;
    c
}

fn follow_run(
    path: &std::path::Path,
    strategy: Strategy,
    faults: Faults,
    frames: Option<usize>,
    zoom: Option<f64>,
) -> covtrack::camera::follow::FollowReport {
    let cfg = seq_cfg(path, faults, 7);
    let (w, h) = cfg.out_size();
    let table = ZoomTable::from_zoom_law(cfg.hfov1, w, h, cfg.max_mag, 11);
    let handle = sim::start(cfg, "127.0.0.1:0").unwrap();
    let mut cam = VapixCamera::new(&handle.url(), quick()).unwrap();
    // zoom in first so the target has room to leave the view
    cam.absolute(None, None, Some(900.0)).unwrap();
    settle(&mut cam, 100).unwrap();
    let mut fc = FollowConfig::new(strategy, table);
    fc.frames = frames;
    fc.zoom_target = zoom;
    follow(&mut cam, Init::Truth, &fc).unwrap()
}

#[test]
fn follow_crossing_with_default_faults() {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("testdata/Crossing");
    let servo = follow_run(&p, Strategy::Servo, Faults::default_faults(), None, Some(0.5));
    eprintln!(
        "Crossing servo: {}",
        serde_json::to_string(&covtrack::camera::follow::FollowReport { per_frame: vec![], ..servo.clone() }).unwrap()
    );
    assert!(servo.frames >= 100, "{} frames", servo.frames); // the rest went by while zooming in
    assert!(servo.stopped.contains("end of the simulated world"), "{}", servo.stopped);
    assert!(servo.in_view_fraction.unwrap() >= 0.95, "servo in view {:?}", servo.in_view_fraction);
    assert!(servo.mean_centring_error_rel.unwrap() < 0.25, "{:?}", servo.mean_centring_error_rel);
    assert!(servo.commands > 0);
    let limits = follow_run(&p, Strategy::Limits, Faults::default_faults(), None, Some(0.5));
    eprintln!(
        "Crossing limits: {}",
        serde_json::to_string(&covtrack::camera::follow::FollowReport { per_frame: vec![], ..limits.clone() }).unwrap()
    );
    assert!(limits.frames >= 100);
    assert!(limits.in_view_fraction.unwrap() >= 0.5, "limits in view {:?}", limits.in_view_fraction);
    // same inputs + seed => same result
    let again = follow_run(&p, Strategy::Servo, Faults::default_faults(), Some(40), Some(0.5));
    let again2 = follow_run(&p, Strategy::Servo, Faults::default_faults(), Some(40), Some(0.5));
    let b1: Vec<_> = again.per_frame.iter().map(|f| f.bbox).collect();
    let b2: Vec<_> = again2.per_frame.iter().map(|f| f.bbox).collect();
    assert_eq!(b1, b2);
}

#[test]
fn follow_woman_servo_keeps_target_in_view() {
    let Some(p) = common::dataset("Woman") else { return };
    let servo = follow_run(&p, Strategy::Servo, Faults::default_faults(), None, Some(0.5));
    eprintln!(
        "Woman servo: {}",
        serde_json::to_string(&covtrack::camera::follow::FollowReport { per_frame: vec![], ..servo.clone() }).unwrap()
    );
    assert!(servo.frames >= 580, "{} frames", servo.frames);
    // The target is >= 95%: the loop's tracker (improved mode, one scale, the
    // loop rescaling the box on zoom) measured 0.963; the reference tracker 0.874 and
    // the improved one with its own scale search 0.69.
    assert!(servo.in_view_fraction.unwrap() >= 0.95, "servo in view {:?}", servo.in_view_fraction);
    let limits = follow_run(&p, Strategy::Limits, Faults::default_faults(), None, Some(0.5));
    eprintln!(
        "Woman limits: {}",
        serde_json::to_string(&covtrack::camera::follow::FollowReport { per_frame: vec![], ..limits.clone() }).unwrap()
    );
    assert!(limits.frames >= 580 && limits.in_view_fraction.is_some());
}

#[test]
fn follow_survives_hanging_requests_and_stops_on_stalled_stream() {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("testdata/Crossing");
    // 10% of requests never answered: the loop keeps going and counts the errors
    let mut f = Faults::none();
    f.hang_prob = 0.1;
    let cfg = seq_cfg(&p, f, 3);
    let table = ZoomTable::from_zoom_law(60.0, 360, 240, 10.0, 11);
    let h = sim::start(cfg, "127.0.0.1:0").unwrap();
    let vc = VapixConfig {
        read_timeout: Duration::from_millis(200),
        request_timeout: Duration::from_millis(400),
        retries: 0,
        ..quick()
    };
    let mut cam = VapixCamera::new(&h.url(), vc.clone()).unwrap();
    let mut fc = FollowConfig::new(Strategy::Servo, table.clone());
    fc.frames = Some(25);
    let mut init = None;
    for _ in 0..20 {
        if let Ok(pos) = cam.position() {
            init = Some(pos);
            break;
        }
    }
    assert!(init.is_some());
    let t = Instant::now();
    let r = loop {
        // the first position query may itself hang: retry the whole call a few times
        match follow(&mut cam, Init::Truth, &fc) {
            Ok(r) => break r,
            Err(e) => assert!(e.to_string().contains("not answering"), "{e}"),
        }
    };
    assert_eq!(r.frames, 25);
    assert!(
        r.camera_errors > 0 && r.last_error.as_deref().unwrap_or("").contains("not answering"),
        "{:?}",
        r.last_error
    );
    assert!(t.elapsed() < Duration::from_secs(40));
    // a stream that stalls after 5 frames: clean stop with a summary
    let mut f = Faults::none();
    f.stream_stall_after = Some(5);
    let h = sim::start(seq_cfg(&p, f, 3), "127.0.0.1:0").unwrap();
    let mut cam = VapixCamera::new(&h.url(), vc).unwrap();
    let mut fc = FollowConfig::new(Strategy::Servo, table);
    fc.use_stream = true;
    let t = Instant::now();
    let r = follow(&mut cam, Init::Truth, &fc).unwrap();
    // the last part may sit in the server's chunk buffer when the stream stalls
    assert!((4..=5).contains(&r.frames), "{} frames", r.frames);
    assert!(r.stopped.contains("stalled"), "{}", r.stopped);
    assert!(t.elapsed() < Duration::from_secs(10));
}

#[test]
fn focal_self_calibration_against_simulator() {
    let mut f = Faults::none();
    f.offset_deg = 0.3; // commanded pans are off; the measurement uses reported angles
    let cfg = still_cfg(f);
    let truth: Vec<f64> = [1.0, 2500.0, 5000.0].iter().map(|&z| cfg.intrinsics(z).fx).collect();
    let h = sim::start(cfg, "127.0.0.1:0").unwrap();
    let mut cam = VapixCamera::new(&h.url(), quick()).unwrap();
    // a prior 20% off (only sizes the pans)
    let prior = ZoomTable::from_zoom_law(72.0, 320, 240, 8.0, 5);
    let est = self_calibrate_focal(&mut cam, &[1.0, 2500.0, 5000.0], &prior).unwrap();
    for (e, t) in est.iter().zip(&truth) {
        let rel = (e.fx - t).abs() / t;
        eprintln!("zoom {}: fx {:.1} vs true {:.1} ({:.2}%)", e.zoom, e.fx, t, rel * 100.0);
        assert!(rel < 0.02, "focal error {:.2}% at zoom {}", rel * 100.0, e.zoom);
    }
}

#[test]
fn master_strict_aims_at_world_points() {
    use covtrack::camera::geometry::PtzPose;
    let h = sim::start(still_cfg(Faults::none()), "127.0.0.1:0").unwrap();
    let mut cam = VapixCamera::new(&h.url(), quick()).unwrap();
    // camera at the origin, base frame = world frame
    let pose = PtzPose { r0: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], c: [0.0, 0.0, 0.0] };
    let input = "{\"x\": 1, \"y\": 0, \"z\": 1}\n# comment\nnot json\n{\"x\": 0, \"y\": -1, \"z\": 1}\n";
    let s = run_strict(&mut cam, &Mapper::Pose(pose), input.as_bytes(), "master.jsonl", None).unwrap();
    assert_eq!((s.messages, s.bad_lines, s.commands), (2, 1, 2));
    assert!(s.last_error.as_deref().unwrap().contains("master.jsonl:3"), "{:?}", s.last_error);
    assert!((s.aims[0].0 - 45.0).abs() < 1e-9 && s.aims[0].1.abs() < 1e-9);
    assert!(s.aims[1].0.abs() < 1e-9 && (s.aims[1].1 - 45.0).abs() < 1e-9);
    let (_, p) = settle(&mut cam, 300).unwrap();
    assert_eq!(p, PtzPosition { pan: 0.0, tilt: 45.0_f64.min(30.0), zoom: 1.0 });
    // clamped at MaxTilt
}

#[test]
fn cli_sim_follow_and_presets() {
    use std::io::BufRead;
    let dir = common::tmpdir("camcli");
    let mut sim = std::process::Command::new(common::bin())
        .args([
            "camera-sim",
            "--world",
            concat!(env!("CARGO_MANIFEST_DIR"), "/testdata/Crossing"),
            "--listen",
            "127.0.0.1:0",
            "--clock",
            "step",
            "--auth",
        ])
        .env("COVTRACK_CAMERA_USER", "operator")
        .env("COVTRACK_CAMERA_PASSWORD", PASSWORD)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufReader::new(sim.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let url = line.trim().rsplit(' ').next().unwrap().to_string();
    assert!(url.starts_with("http://127.0.0.1:"), "{line}");
    let json = dir.join("follow.json");
    let out = std::process::Command::new(common::bin())
        .args(["follow", "--camera", &url, "--init", "sim", "--frames", "20", "--json", json.to_str().unwrap()])
        .env("COVTRACK_CAMERA_USER", "operator")
        .env("COVTRACK_CAMERA_PASSWORD", PASSWORD)
        .output()
        .unwrap();
    let bad = std::process::Command::new(common::bin())
        .args([
            "follow",
            "--camera",
            &url.replace("http://", "http://operator:Wr0ngPassw0rd@"),
            "--init",
            "sim",
            "--frames",
            "5",
        ])
        .output()
        .unwrap();
    let _ = sim.kill();
    let _ = sim.wait();
    let so = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{so} {}", String::from_utf8_lossy(&out.stderr));
    assert!(so.contains("20 frames") && so.contains("in view"), "{so}");
    assert!(!so.contains(PASSWORD));
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(r["frames"], 20);
    assert!(!r.to_string().contains(PASSWORD));
    let be = String::from_utf8_lossy(&bad.stderr).to_string() + &String::from_utf8_lossy(&bad.stdout);
    assert!(!bad.status.success() && be.contains("401") && !be.contains("Wr0ngPassw0rd"), "{be}");
    // presets
    let png = dir.join("presets.png");
    let out = std::process::Command::new(common::bin())
        .args([
            "presets-plan",
            "--pan=-170,170",
            "--tilt=-90,0",
            "--zooms",
            "1,2,4,8",
            "--overlap",
            "0.2",
            "--png",
            png.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let so = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{so}");
    assert!(so.contains("total") && so.contains("limit 256"), "{so}");
    let img = image::open(&png).unwrap();
    assert_eq!(img.width(), 4 * 360);
    let out = std::process::Command::new(common::bin()).args(["presets-plan", "--overlap", "2"]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("overlap 2"));
}

#[test]
fn master_hybrid_hands_over_to_the_tracker() {
    use covtrack::camera::geometry::{Intrinsics, PtzPose};
    use covtrack::camera::master::run_hybrid;
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("testdata/Crossing");
    let mut cfg = seq_cfg(&p, Faults::default_faults(), 11);
    let gt0 = BBox::new(205.0, 151.0, 17.0, 50.0); // Crossing frame 1
                                                   // the world is the image plane of a camera at the origin: its ray is the world point
    let wk = Intrinsics::from_hfov(cfg.world_hfov, 360, 240);
    let (cx, cy) = gt0.centre();
    let ray = wk.ray(cx - 1.0, cy - 1.0);
    let (tp, tt) = covtrack::camera::geometry::dir_to_pan_tilt(&ray);
    // looking 2.5 deg away: the target walks ~1 px per frame while the camera turns
    cfg.start = Some(PtzPosition { pan: tp + 2.0, tilt: tt + 1.5, zoom: 1.0 });
    let table = ZoomTable::from_zoom_law(cfg.hfov1, 360, 240, cfg.max_mag, 11);
    let h = sim::start(cfg, "127.0.0.1:0").unwrap();
    let mut cam = VapixCamera::new(&h.url(), quick()).unwrap();
    let pose = PtzPose { r0: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], c: [0.0, 0.0, 0.0] };
    let line = format!("{{\"x\": {}, \"y\": {}, \"z\": {}, \"w\": 17, \"h\": 50}}\n", ray.x, ray.y, ray.z);
    let mut fc = FollowConfig::new(Strategy::Servo, table);
    fc.frames = Some(30);
    let (m, r) = run_hybrid(&mut cam, &Mapper::Pose(pose), line.as_bytes(), "tcp", (20.0, 40.0), &fc).unwrap();
    assert_eq!(m.w, Some(17.0));
    assert_eq!(r.frames, 30);
    // handed over at the image centre onto the target (it walks ~1 px/frame while settling)
    assert!(r.in_view_fraction.unwrap() == 1.0, "{:?}", r.in_view_fraction);
    assert!(r.mean_tracking_error_px.unwrap() < 20.0, "tracking error {:?}", r.mean_tracking_error_px);
}
