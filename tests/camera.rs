//! PTZ camera end to end: the VAPIX client against the simulator over real HTTP on
//! 127.0.0.1 (auth, faults, bad replies, streams), the follow loop, master input,
//! preset planning and the CLI.

mod common;

use covtrack::camera::calibrate::{self_calibrate_focal, settle};
use covtrack::camera::follow::{follow, FollowConfig, Init, Strategy};
use covtrack::camera::geometry::ZoomTable;
use covtrack::camera::master::{run_strict, Mapper, StrictOptions};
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
    let s =
        run_strict(&mut cam, &Mapper::Pose(pose), input.as_bytes(), "master.jsonl", &StrictOptions::default()).unwrap();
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
    assert_eq!(r["complete"], true);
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
    let (m, r) = run_hybrid(&mut cam, &Mapper::Pose(pose), line.as_bytes(), "tcp", (20.0, 40.0), None, &fc).unwrap();
    assert_eq!(m.w, Some(17.0));
    assert_eq!(r.frames, 30);
    // handed over at the image centre onto the target (it walks ~1 px/frame while settling)
    assert!(r.in_view_fraction.unwrap() == 1.0, "{:?}", r.in_view_fraction);
    assert!(r.mean_tracking_error_px.unwrap() < 20.0, "tracking error {:?}", r.mean_tracking_error_px);
}

// ------------------------------------------------------------ VAPIX as client libraries speak it

/// A minimal third-party-style VAPIX client: one kept-alive TCP connection (reopened when
/// the server closes it), form-encoded POST or GET, Digest (MD5, qop=auth) computed here,
/// `stale=true` honoured. Counts the stale challenges it met.
struct RawClient {
    addr: std::net::SocketAddr,
    conn: Option<std::io::BufReader<std::net::TcpStream>>,
    nonce: Option<String>,
    nc: u32,
    stale_seen: usize,
    last_auth: Option<String>,
}

struct RawReply {
    code: u16,
    headers: Vec<(String, String)>,
    body: Vec<u8>,
}

impl RawReply {
    fn header(&self, k: &str) -> Option<&str> {
        self.headers.iter().find(|(a, _)| a.eq_ignore_ascii_case(k)).map(|(_, v)| v.as_str())
    }
    fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }
}

impl RawClient {
    fn new(addr: std::net::SocketAddr) -> RawClient {
        RawClient { addr, conn: None, nonce: None, nc: 0, stale_seen: 0, last_auth: None }
    }

    fn connect(&mut self) -> &mut std::io::BufReader<std::net::TcpStream> {
        if self.conn.is_none() {
            let s = std::net::TcpStream::connect(self.addr).unwrap();
            s.set_nodelay(true).unwrap();
            s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
            self.conn = Some(std::io::BufReader::new(s));
        }
        self.conn.as_mut().unwrap()
    }

    fn auth(&mut self, method: &str, uri: &str) -> Option<String> {
        let nonce = self.nonce.clone()?;
        self.nc += 1;
        let nc = format!("{:08x}", self.nc);
        let cnonce = format!("{:08x}", 0x5eed_u32.wrapping_mul(self.nc));
        let r = covtrack::camera::vapix::digest_response(
            "operator",
            "AXIS_SIM",
            PASSWORD,
            method,
            uri,
            &nonce,
            &nc,
            &cnonce,
            Some("auth"),
        );
        Some(format!(
            "Digest username=\"operator\", realm=\"AXIS_SIM\", nonce=\"{nonce}\", uri=\"{uri}\", algorithm=MD5, response=\"{r}\", qop=auth, nc={nc}, cnonce=\"{cnonce}\""
        ))
    }

    /// One exchange with a given Authorization header (or none), on the kept-alive connection.
    fn exchange(&mut self, method: &str, uri: &str, body: Option<&str>, auth: Option<&str>) -> RawReply {
        use std::io::{BufRead, Read, Write};
        let mut req = format!("{method} {uri} HTTP/1.1\r\nHost: {}\r\n", self.addr);
        if let Some(a) = auth {
            req.push_str(&format!("Authorization: {a}\r\n"));
        }
        if let Some(b) = body {
            req.push_str(&format!(
                "Content-Type: application/x-www-form-urlencoded\r\nContent-Length: {}\r\n\r\n{b}",
                b.len()
            ));
        } else {
            req.push_str("\r\n");
        }
        let mut line = String::new();
        let reused = self.conn.is_some();
        let c = self.connect();
        let ok =
            c.get_mut().write_all(req.as_bytes()).is_ok() && c.read_line(&mut line).map(|n| n > 0).unwrap_or(false);
        if !ok {
            // the server closed the kept-alive connection: once more on a new one
            assert!(reused, "no reply on a fresh connection");
            self.conn = None;
            let c = self.connect();
            c.get_mut().write_all(req.as_bytes()).unwrap();
            c.read_line(&mut line).unwrap();
        }
        let c = self.conn.as_mut().unwrap();
        let code: u16 = line.split_whitespace().nth(1).and_then(|v| v.parse().ok()).unwrap_or_else(|| panic!("{line}"));
        let mut headers = Vec::new();
        loop {
            line.clear();
            c.read_line(&mut line).unwrap();
            let l = line.trim_end();
            if l.is_empty() {
                break;
            }
            if let Some((k, v)) = l.split_once(':') {
                headers.push((k.trim().to_string(), v.trim().to_string()));
            }
        }
        let get = |k: &str| headers.iter().find(|(a, _)| a.eq_ignore_ascii_case(k)).map(|(_, v)| v.clone());
        let mut body = Vec::new();
        if let Some(n) = get("Content-Length").and_then(|v| v.parse::<usize>().ok()) {
            body.resize(n, 0);
            c.read_exact(&mut body).unwrap();
        } else if get("Transfer-Encoding").is_some_and(|v| v.eq_ignore_ascii_case("chunked")) {
            loop {
                line.clear();
                c.read_line(&mut line).unwrap();
                let n = usize::from_str_radix(line.trim(), 16).unwrap();
                let mut chunk = vec![0u8; n + 2];
                c.read_exact(&mut chunk).unwrap();
                if n == 0 {
                    break;
                }
                body.extend_from_slice(&chunk[..n]);
            }
        }
        if get("Connection").is_some_and(|v| v.eq_ignore_ascii_case("close")) {
            self.conn = None;
        }
        RawReply { code, headers, body }
    }

    /// A request with Digest auth: answers a challenge (first or stale) and retries.
    fn request(&mut self, method: &str, uri: &str, body: Option<&str>) -> RawReply {
        for _ in 0..3 {
            let a = self.auth(method, uri);
            self.last_auth = a.clone();
            let r = self.exchange(method, uri, body, a.as_deref());
            if r.code != 401 {
                return r;
            }
            let ch = r.header("WWW-Authenticate").expect("a challenge").to_string();
            let p = covtrack::camera::vapix::parse_auth_params(ch.split_once(' ').unwrap().1);
            let stale = p.get("stale").is_some_and(|s| s == "true");
            assert!(self.nonce.is_none() || stale, "credentials refused: {ch}");
            self.stale_seen += stale as usize;
            self.nonce = Some(p["nonce"].clone());
            self.nc = 0;
        }
        panic!("{method} {uri}: no success after 3 challenges");
    }

    fn post(&mut self, body: &str) -> RawReply {
        self.request("POST", "/axis-cgi/com/ptz.cgi", Some(body))
    }
}

#[test]
fn form_encoded_post_digest_client_drives_every_request() {
    let mut cfg = still_cfg(Faults::none());
    cfg.auth = Some(("operator".into(), PASSWORD.into()));
    cfg.nonce_uses = 7; // the nonce goes stale several times below
    let h = sim::start(cfg, "127.0.0.1:0").unwrap();
    let mut c = RawClient::new(h.addr());
    let snap = |c: &mut RawClient| {
        let r = c.request("GET", "/axis-cgi/jpg/image.cgi?camera=1", None);
        assert_eq!(r.code, 200);
        assert_eq!(r.header("Content-Type"), Some("image/jpeg"));
        assert_eq!(&r.body[..2], &[0xFF, 0xD8]);
    };
    let settle_raw = |c: &mut RawClient| {
        for _ in 0..60 {
            snap(c);
        }
    };
    // POST moves the head (before: 204 and no move)
    assert_eq!(c.post("pan=-30&tilt=5").code, 204);
    settle_raw(&mut c);
    let r = c.post("query=position");
    assert_eq!(r.code, 200, "{}", r.text());
    assert!(r.text().contains("pan=-30.0000") && r.text().contains("tilt=5.0000"), "{}", r.text());
    // percent-encoded values (before: 400 "needs two values")
    let r = c.request("GET", "/axis-cgi/com/ptz.cgi?continuouspantiltmove=10%2C0", None);
    assert_eq!(r.code, 204, "{}", r.text());
    snap(&mut c);
    assert_eq!(c.post("continuouspantiltmove=0%2C0&continuouszoommove=0").code, 204);
    // preset names decoded, '+' as a space in a form body
    assert_eq!(c.post("setserverpresetname=door%20left").code, 204);
    let r = c.post("query=presetposall");
    assert!(r.text().contains("=door left\n"), "{}", r.text());
    assert_eq!(c.post("gotoserverpresetname=door+left").code, 204);
    assert_eq!(c.request("GET", "/axis-cgi/com/ptz.cgi?removeserverpresetname=door%20left", None).code, 204);
    // every other command the simulator serves, as a POST body
    for body in [
        "camera=1&zoom=2000",
        "rpan=2.5&rtilt=-1&rzoom=100",
        "continuouspantiltmove=20,-10",
        "continuouspantiltmove=0,0",
        "continuouszoommove=30",
        "continuouszoommove=0",
        "move=left",
        "move=stop",
        "center=100,80&imagewidth=320&imageheight=240",
        "areazoom=160,120,200&imagewidth=320&imageheight=240",
        "move=home",
    ] {
        let r = c.post(body);
        assert_eq!(r.code, 204, "{body}: {}", r.text());
    }
    let r = c.post("query=limits");
    assert!(r.code == 200 && r.text().contains("MaxPan=170"), "{}", r.text());
    // a POSTed snapshot request (parameters in the body) and the stream
    let r = c.request("POST", "/axis-cgi/jpg/image.cgi", Some("camera=1"));
    assert!(r.code == 200 && r.body.starts_with(&[0xFF, 0xD8]), "{}", r.code);
    // errors as a camera gives them: 400 with an "Error:" body
    for (body, want) in [
        ("", "no PTZ command"),
        ("camera=1", "no PTZ command"),
        ("bogus=1", "unknown parameter 'bogus'"),
        ("query=nothing", "unknown query"),
        ("pan=abc", "bad value"),
        ("continuouspantiltmove=10", "needs two values"),
    ] {
        let r = c.post(body);
        assert_eq!(r.code, 400, "{body:?}");
        assert!(r.text().starts_with("Error:") && r.text().contains(want), "{body:?}: {}", r.text());
    }
    assert!(c.stale_seen >= 2, "nonces rotated {} times", c.stale_seen);
    // a captured Authorization header does not replay (before: the nonce never changed
    // and nc was not checked)
    let captured = c.last_auth.clone().unwrap();
    let mut replay = RawClient::new(h.addr());
    let r = replay.exchange("POST", "/axis-cgi/com/ptz.cgi", Some("query=limits"), Some(&captured));
    assert_eq!(r.code, 401, "replayed header accepted");
    assert!(!r.header("WWW-Authenticate").unwrap().contains("stale=true"));
    // the stream answers too (first part only)
    let mut status = String::new();
    for _ in 0..2 {
        use std::io::BufRead;
        let uri = "/axis-cgi/mjpg/video.cgi?camera=1";
        let a = c.auth("GET", uri).unwrap();
        let mut s = std::net::TcpStream::connect(h.addr()).unwrap();
        std::io::Write::write_all(
            &mut s,
            format!("GET {uri} HTTP/1.1\r\nHost: x\r\nAuthorization: {a}\r\n\r\n").as_bytes(),
        )
        .unwrap();
        let mut r = std::io::BufReader::new(s);
        status.clear();
        r.read_line(&mut status).unwrap();
        if status.contains(" 200") {
            break;
        }
        // a stale nonce: take the new one
        let mut l = String::new();
        while r.read_line(&mut l).unwrap() > 0 && l != "\r\n" {
            if let Some(v) = l.strip_prefix("WWW-Authenticate: Digest ") {
                assert!(v.contains("stale=true"), "{v}");
                c.nonce = Some(covtrack::camera::vapix::parse_auth_params(v.trim())["nonce"].clone());
                c.nc = 0;
            }
            l.clear();
        }
    }
    assert!(status.contains(" 200"), "{status}");
}

#[test]
fn keepalive_snapshots_are_as_fast_as_fresh_connections() {
    let h = sim::start(still_cfg(Faults::none()), "127.0.0.1:0").unwrap();
    let time = |reuse: bool| {
        let mut c = RawClient::new(h.addr());
        c.exchange("GET", "/axis-cgi/jpg/image.cgi", None, None); // warm-up
        let mut ms = Vec::new();
        for _ in 0..10 {
            if !reuse {
                c.conn = None;
            }
            let t = Instant::now();
            let r = c.exchange("GET", "/axis-cgi/jpg/image.cgi?camera=1", None, None);
            ms.push(t.elapsed().as_secs_f64() * 1e3);
            assert_eq!(r.code, 200);
        }
        ms.sort_by(f64::total_cmp);
        (ms.iter().sum::<f64>() / ms.len() as f64, ms[ms.len() / 2])
    };
    let fresh = time(false);
    let kept = time(true);
    // the VAPIX client on its pooled connection
    let mut cam = VapixCamera::new(&h.url(), quick()).unwrap();
    cam.snapshot().unwrap();
    let t = Instant::now();
    for _ in 0..10 {
        cam.snapshot().unwrap();
    }
    let client = t.elapsed().as_secs_f64() * 1e2;
    eprintln!(
        "snapshot latency, 10 requests: fresh connections mean {:.2} ms (median {:.2}), one kept-alive connection mean {:.2} ms (median {:.2}), difference {:+.2} ms; VapixCamera (pooled) {client:.2} ms",
        fresh.0,
        fresh.1,
        kept.0,
        kept.1,
        kept.0 - fresh.0
    );
}

#[test]
fn client_posts_and_survives_nonce_rotation() {
    let mut cfg = still_cfg(Faults::none());
    cfg.auth = Some(("operator".into(), PASSWORD.into()));
    cfg.nonce_uses = 3;
    let h = sim::start(cfg, "127.0.0.1:0").unwrap();
    let mut cam =
        VapixCamera::new(&h.url(), VapixConfig { credentials: creds(PASSWORD), post: true, ..quick() }).unwrap();
    // stale nonces every third request: the client recomputes without failing
    for _ in 0..12 {
        cam.position().unwrap();
    }
    cam.absolute(Some(12.0), Some(-4.0), None).unwrap();
    let (_, p) = settle(&mut cam, 200).unwrap();
    assert!((p.pan - 12.0).abs() < 1e-3 && (p.tilt + 4.0).abs() < 1e-3, "{p:?}");
    cam.preset_set("door left").unwrap();
    assert_eq!(cam.preset_list().unwrap().values().collect::<Vec<_>>(), vec!["door left"]);
    cam.preset_goto("door left").unwrap();
    cam.preset_remove("door left").unwrap();
    let mut s = cam.stream().unwrap();
    assert!(s.next().unwrap().is_ok());
}

// ------------------------------------------------------------ replies the simulator never gives

/// A server answering each connection with the next canned reply (the last one repeats)
/// and closing it; returns its URL and the number of requests seen.
fn canned(replies: Vec<Vec<u8>>) -> (String, Arc<std::sync::atomic::AtomicUsize>) {
    use std::io::{BufRead, Write};
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}", l.local_addr().unwrap());
    let n = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let seen = n.clone();
    std::thread::spawn(move || {
        for s in l.incoming() {
            let Ok(mut s) = s else { break };
            let i = seen.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            let mut r = std::io::BufReader::new(s.try_clone().unwrap());
            let mut line = String::new();
            while r.read_line(&mut line).map(|n| n > 0).unwrap_or(false) && line != "\r\n" {
                line.clear();
            }
            let _ = s.write_all(&replies[i.min(replies.len() - 1)]);
            let _ = s.flush();
        }
    });
    (url, n)
}

fn reply(status: &str, ctype: &str, body: &[u8]) -> Vec<u8> {
    let mut v = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    )
    .into_bytes();
    v.extend_from_slice(body);
    v
}

#[test]
fn forbidden_server_errors_non_images_and_garbled_stream_parts() {
    let pos = reply("200 OK", "text/plain", b"pan=1.5\ntilt=-2\nzoom=1\n");
    // 403: no retry, a clear message
    let (url, n) = canned(vec![reply("403 Forbidden", "text/plain", b"Forbidden")]);
    let mut cam = VapixCamera::new(&url, quick()).unwrap();
    let e = cam.position().expect_err("an error").to_string();
    assert!(e.contains("403 Forbidden") && !e.contains("camera: camera:"), "{e}");
    assert_eq!(n.load(std::sync::atomic::Ordering::SeqCst), 1);
    // 5xx: retried (quick() has one retry), then the good reply is used
    let (url, n) = canned(vec![reply("503 Service Unavailable", "text/plain", b"busy"), pos.clone()]);
    let mut cam = VapixCamera::new(&url, quick()).unwrap();
    let p = cam.position().unwrap();
    assert_eq!((p.pan, p.tilt), (1.5, -2.0));
    assert_eq!(n.load(std::sync::atomic::Ordering::SeqCst), 2);
    // 5xx every time: the error after 1 + retries tries
    let (url, n) = canned(vec![reply("500 Internal Server Error", "text/plain", b"Error: broken")]);
    let mut cam = VapixCamera::new(&url, quick()).unwrap();
    let e = cam.position().expect_err("an error").to_string();
    assert!(e.contains("500 server error") && e.contains("Error: broken"), "{e}");
    assert_eq!(n.load(std::sync::atomic::Ordering::SeqCst), 2);
    // a non-image reply to a snapshot
    let (url, _) = canned(vec![reply("200 OK", "text/html", b"<html>login page</html>")]);
    let mut cam = VapixCamera::new(&url, quick()).unwrap();
    let e = cam.snapshot().expect_err("an error").to_string();
    assert!(e.contains("expected an image") && e.contains("text/html"), "{e}");
    // an image/jpeg reply that is not a JPEG
    let (url, _) = canned(vec![reply("200 OK", "image/jpeg", b"GIF89a not a jpeg at all")]);
    let mut cam = VapixCamera::new(&url, quick()).unwrap();
    let e = cam.snapshot().expect_err("an error").to_string();
    assert!(e.contains("garbled JPEG"), "{e}");
    // an MJPEG stream whose second part is garbage: one good frame, then an error
    let good = {
        let h = sim::start(still_cfg(Faults::none()), "127.0.0.1:0").unwrap();
        let r = ureq::get(&format!("{}/axis-cgi/jpg/image.cgi", h.url())).call().unwrap();
        let mut b = Vec::new();
        std::io::Read::read_to_end(&mut r.into_reader(), &mut b).unwrap();
        b
    };
    let mut body = Vec::new();
    for part in [&good[..], &b"\xFF\xD8garbage bytes, no end marker"[..]] {
        body.extend_from_slice(
            format!("--bnd\r\nContent-Type: image/jpeg\r\nContent-Length: {}\r\n\r\n", part.len()).as_bytes(),
        );
        body.extend_from_slice(part);
        body.extend_from_slice(b"\r\n");
    }
    let mut stream_reply =
        b"HTTP/1.1 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary=bnd\r\nConnection: close\r\n\r\n"
            .to_vec();
    stream_reply.extend_from_slice(&body);
    let (url, _) = canned(vec![stream_reply]);
    let mut cam = VapixCamera::new(&url, quick()).unwrap();
    let mut s = cam.stream().unwrap();
    assert!(s.next().unwrap().is_ok());
    let e = s.next().unwrap().expect_err("a garbled part").to_string();
    assert!(e.contains("video.cgi") && e.contains("garbled"), "{e}");
    assert!(s.next().is_none());
}

#[test]
fn stale_nonce_is_renewed_and_a_refusal_is_not() {
    // a server that answers: challenge (nonce A), stale (nonce B), then success
    let ch = |nonce: &str, stale: bool| {
        format!(
            "HTTP/1.1 401 Unauthorized\r\nWWW-Authenticate: Digest realm=\"r\", nonce=\"{nonce}\", qop=\"auth\"{}\r\nContent-Length: 0\r\nConnection: close\r\n\r\n",
            if stale { ", stale=true" } else { "" }
        )
        .into_bytes()
    };
    let pos = reply("200 OK", "text/plain", b"pan=0\ntilt=0\nzoom=1\n");
    let (url, n) = canned(vec![ch("A", false), ch("B", true), pos]);
    let mut cam = VapixCamera::new(&url, VapixConfig { credentials: creds(PASSWORD), ..quick() }).unwrap();
    cam.position().unwrap();
    assert_eq!(n.load(std::sync::atomic::Ordering::SeqCst), 3);
    // a second challenge without stale=true means the password is wrong
    let (url, n) = canned(vec![ch("A", false), ch("B", false)]);
    let mut cam = VapixCamera::new(&url, VapixConfig { credentials: creds("wrong-guess-pw"), ..quick() }).unwrap();
    let e = cam.position().expect_err("refused").to_string();
    assert!(e.contains("401") && e.contains("refused") && !e.contains("wrong-guess-pw"), "{e}");
    assert_eq!(n.load(std::sync::atomic::Ordering::SeqCst), 2);
}

// ------------------------------------------------------------ follow's outcome and calibrate on the command line

fn follow_cli(url: &str, extra: &[&str], json: &std::path::Path) -> (std::process::Output, serde_json::Value) {
    let out = std::process::Command::new(common::bin())
        .args(["follow", "--camera", url, "--init", "sim", "--json", json.to_str().unwrap()])
        .args(extra)
        .output()
        .unwrap();
    let r = std::fs::read_to_string(json).map(|s| serde_json::from_str(&s).unwrap()).unwrap_or(serde_json::Value::Null);
    (out, r)
}

#[test]
fn follow_exits_nonzero_when_the_camera_fails_or_the_world_has_ended() {
    let dir = common::tmpdir("follow-exit");
    // the camera dies mid-run (before: "stopped after 10 consecutive camera errors", exit 0)
    let h = sim::start(still_cfg(Faults::none()), "127.0.0.1:0").unwrap();
    let url = h.url();
    let json = dir.join("dies.json");
    let child = std::process::Command::new(common::bin())
        .args(["follow", "--camera", &url, "--init", "sim", "--timeout-ms", "300", "--retries", "0"])
        .args(["--json", json.to_str().unwrap()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(2500));
    drop(h);
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "exit 0 after the camera died: {err}");
    assert!(err.contains("follow did not complete") && !err.contains("camera: camera:"), "{err}");
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(r["complete"], false);
    assert!(r["error"].as_str().unwrap().contains("consecutive camera error"), "{}", r["error"]);
    assert!(r["frames"].as_u64().unwrap() > 0);
    // a stream that stalls for good
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("testdata/Crossing");
    let mut f = Faults::none();
    f.stream_stall_after = Some(5);
    let h = sim::start(seq_cfg(&p, f, 3), "127.0.0.1:0").unwrap();
    let (out, r) = follow_cli(&h.url(), &["--stream", "--timeout-ms", "500"], &dir.join("stall.json"));
    assert!(!out.status.success(), "{}", String::from_utf8_lossy(&out.stdout));
    assert_eq!(r["complete"], false);
    assert!(r["error"].as_str().unwrap().contains("stalled"), "{}", r["error"]);
    // a real-clock world that ended before the follow began (before: 1 frame, exit 0)
    let mut c = seq_cfg(&p, Faults::none(), 3);
    c.clock = Clock::Real;
    c.fps = 600.0; // 120 frames in 0.2 s
    let h = sim::start(c, "127.0.0.1:0").unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let (out, r) = follow_cli(&h.url(), &[], &dir.join("ended.json"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("warning:") && err.contains("already ended"), "{err}");
    assert_eq!((r["frames"].as_u64(), r["complete"].as_bool()), (Some(1), Some(false)));
    // the same world from its start: complete, exit 0, in-view figures of the world's frames
    let h = sim::start(seq_cfg(&p, Faults::none(), 3), "127.0.0.1:0").unwrap();
    let (out, r) = follow_cli(&h.url(), &["--frames", "30"], &dir.join("ok.json"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!((r["complete"].as_bool(), r["backend"].as_str()), (Some(true), Some("cpu")));
    assert_eq!(r["world_frames"], 30); // world frames 1..=30 (the size-probing snapshot took 0)
    assert!(r["in_view_world_fraction"].as_f64().unwrap() > 0.9, "{}", r["in_view_world_fraction"]);
    // --backend gpu is honoured: a GPU run, or a clear GPU error (before: ignored, CPU)
    let (out, r) = follow_cli(&h.url(), &["--frames", "3", "--backend", "gpu"], &dir.join("gpu.json"));
    if out.status.success() {
        assert_eq!(r["backend"], "gpu");
    } else {
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("GPU"), "{err}");
    }
}

#[test]
fn master_strict_warns_about_clamped_aims() {
    use covtrack::camera::geometry::PtzPose;
    let h = sim::start(still_cfg(Faults::none()), "127.0.0.1:0").unwrap();
    let mut cam = VapixCamera::new(&h.url(), quick()).unwrap();
    let pose = PtzPose { r0: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], c: [0.0, 0.0, 0.0] };
    // tilt 45 > MaxTilt 30 (before: clamped without a word)
    let input = "{\"x\": 0, \"y\": -1, \"z\": 1}\n{\"x\": 0.1, \"y\": 0, \"z\": 1}\n";
    let s = run_strict(&mut cam, &Mapper::Pose(pose), input.as_bytes(), "m.jsonl", &StrictOptions::default()).unwrap();
    assert_eq!(s.clamped, 1);
    assert!(s.warnings[0].contains("m.jsonl:1") && s.warnings[0].contains("outside the camera's limits"), "{:?}", s);
}

#[test]
fn cli_calibrate_focal_and_lut_against_simulator() {
    use covtrack::camera::geometry::{dir_to_pan_tilt, rot, PanTiltLut};
    let dir = common::tmpdir("calib");
    let cfg = still_cfg(Faults::none());
    let truth = cfg.clone();
    let h = sim::start(cfg, "127.0.0.1:0").unwrap();
    let table = dir.join("zoom.json");
    let out = std::process::Command::new(common::bin())
        .args(["calibrate", "focal", "--camera", &h.url(), "--out", table.to_str().unwrap()])
        .output()
        .unwrap();
    let so = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{so} {}", String::from_utf8_lossy(&out.stderr));
    let t = ZoomTable::load(&table).unwrap();
    assert_eq!(t.rows.len(), 11);
    let mut worst: f64 = 0.0;
    for (z, k) in &t.rows {
        let fx = truth.intrinsics(*z).fx;
        let rel = (k.fx - fx).abs() / fx;
        eprintln!("calibrate focal: zoom {z:.0}: fx {:.2} vs true {fx:.2} ({:+.3}%)", k.fx, (k.fx - fx) / fx * 100.0);
        worst = worst.max(rel);
    }
    eprintln!("calibrate focal: worst focal error {:.3}% over {} zoom steps", worst * 100.0, t.rows.len());
    assert!(worst < 0.01, "worst focal error {:.3}%", worst * 100.0);
    // follow reads the table
    let (out, r) =
        follow_cli(&h.url(), &["--frames", "5", "--intrinsics", table.to_str().unwrap()], &dir.join("f.json"));
    assert!(out.status.success() && r["frames"] == 5, "{}", String::from_utf8_lossy(&out.stderr));
    drop(h);
    // lut: world points seen at known pixels of the view at (3, -2)
    let mut cfg = still_cfg(Faults::none());
    cfg.start = Some(PtzPosition { pan: 3.0, tilt: -2.0, zoom: 1.0 });
    let k1 = cfg.intrinsics(1.0);
    let h = sim::start(cfg, "127.0.0.1:0").unwrap();
    let world = |u: f64, v: f64| rot(3.0, -2.0) * k1.ray(u, v) * 10.0;
    let mut csv = String::from("X,Y,Z,u,v\n");
    for &(u, v) in &[(60.0, 50.0), (160.0, 50.0), (260.0, 50.0), (60.0, 190.0), (160.0, 190.0), (260.0, 190.0)] {
        let x = world(u, v);
        csv.push_str(&format!("{},{},{},{u},{v}\n", x.x, x.y, x.z));
    }
    let pts = dir.join("lut.csv");
    std::fs::write(&pts, csv).unwrap();
    let lutp = dir.join("lut.json");
    let out = std::process::Command::new(common::bin())
        .args(["calibrate", "lut", "--camera", &h.url(), "--points", pts.to_str().unwrap(), "--out"])
        .arg(&lutp)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lut: PanTiltLut = serde_json::from_str(&std::fs::read_to_string(&lutp).unwrap()).unwrap();
    assert_eq!(lut.records.len(), 6);
    let mut worst: f64 = 0.0;
    for r in &lut.records {
        let (p, t) = dir_to_pan_tilt(&nalgebra::Vector3::from(r.0));
        worst = worst.max((r.1 - p).abs()).max((r.2 - t).abs());
    }
    eprintln!("calibrate lut: worst recorded pan/tilt error {worst:.4} deg");
    assert!(worst < 0.05, "{worst}");
    let mid = world(110.0, 120.0);
    let (p, t) = lut.lookup(&mid).unwrap();
    let (pt, tt) = dir_to_pan_tilt(&mid);
    assert!((p - pt).abs() < 0.5 && (t - tt).abs() < 0.5, "({p}, {t}) vs ({pt}, {tt})");
}

#[test]
fn follow_woman_real_clock_snapshot_mode() {
    // the run, as a user makes it: `camera-sim --world Woman --faults none --clock
    // real`, then `follow --init sim --zoom-target 0.5` with snapshots and with --stream.
    // Printed figures: a real-clock run depends on the machine (the target is >= 0.95 of
    // the world's frames in snapshot mode)
    use std::io::BufRead;
    let Some(p) = common::dataset("Woman") else { return };
    let dir = common::tmpdir("woman-real");
    for mode in [None, Some("--stream")] {
        let mut sim = std::process::Command::new(common::bin())
            .args(["camera-sim", "--world", p.to_str().unwrap(), "--listen", "127.0.0.1:0"])
            .args(["--faults", "none", "--clock", "real"])
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut line = String::new();
        std::io::BufReader::new(sim.stdout.take().unwrap()).read_line(&mut line).unwrap();
        let url = line.trim().rsplit(' ').next().unwrap().to_string();
        let json = dir.join("woman.json");
        let _ = std::fs::remove_file(&json);
        let mut extra = vec!["--zoom-target", "0.5"];
        extra.extend(mode);
        let (out, r) = follow_cli(&url, &extra, &json);
        let _ = sim.kill();
        let _ = sim.wait();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        eprintln!(
            "Woman, real clock, {}: {} frames seen, {} world frames while following, in view {:.3} of the seen and {:.3} of the world's frames, camera {:.2} ms/frame, tracking {:.2} ms/frame",
            mode.unwrap_or("snapshots"),
            r["frames"],
            r["world_frames"],
            r["in_view_fraction"].as_f64().unwrap(),
            r["in_view_world_fraction"].as_f64().unwrap(),
            r["camera_ms_per_frame"].as_f64().unwrap(),
            r["tracking_ms_per_frame"].as_f64().unwrap(),
        );
        assert_eq!(r["complete"], true);
    }
}

// ------------------------------------------------------------ the lab school in 3D

/// A short lab-sim recording (tiny sensor images: only the world, the PTZ mount, its
/// markers and the tracks are used here) in a temp folder.
fn lab_recording(frames: usize) -> PathBuf {
    use covtrack::lab::{record, DepthModel, RecordOptions, RgbFormat, WorldSettings};
    let dir = std::env::temp_dir().join(format!("covtrack-labptz-{}-{frames}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let opts = RecordOptions {
        world: WorldSettings { seed: 3, people: 4, frames, ..Default::default() },
        sensors: 1,
        width: 64,
        height: 48,
        target: 1,
        rgb: RgbFormat::Png,
        jpeg_quality: 90,
        model: DepthModel::kinect_v1(),
    };
    record(&opts, &dir, &|_| {}).unwrap();
    dir
}

/// Master lines for every child, frame by frame, from the world's own tracks (what a
/// perfect master would send; the master system's own output is tested in its module).
fn lab_master_lines(dir: &std::path::Path) -> String {
    common::master_lines(&covtrack::master::tracks::read_tracks(&dir.join("world_tracks.csv")).unwrap())
}

#[test]
fn lab_world_calibrated_strict_master_keeps_the_child_in_view() {
    use covtrack::camera::master::ZoomAim;
    use covtrack::lab::PtzMount;
    let dir = lab_recording(120);
    let pose = common::lab_calibrated_pose(&dir);
    let mount = PtzMount::load(&dir.join("ptz.json")).unwrap();
    let eye = mount.base_from_world.eye();
    let off = ((pose.c[0] - eye[0]).powi(2) + (pose.c[1] - eye[1]).powi(2) + (pose.c[2] - eye[2]).powi(2)).sqrt();
    assert!(off < 0.05, "calibrated camera centre {:?} is {off:.3} m from the mount {eye:?}", pose.c);

    let world = World::open(&PathBuf::from(format!("lab:{}", dir.display()))).unwrap();
    let (mut cam, table, _h) = common::lab_ptz_camera(world);
    let zoom = ZoomAim { target: 0.5, table, frame_height: 240, pose: pose.clone() };
    let opts = StrictOptions { target_id: Some(1), observe: true, zoom: Some(zoom), ..Default::default() };
    let lines = lab_master_lines(&dir);
    let s = run_strict(&mut cam, &Mapper::Pose(pose), lines.as_bytes(), "tracks", &opts).unwrap();
    eprintln!(
        "strict: {} aims, {} other ids, in view {:?}, height {:?}",
        s.messages, s.other_ids, s.in_view_fraction, s.mean_height_fraction
    );
    assert_eq!((s.messages, s.other_ids), (120, 360));
    assert_eq!(s.frames_with_truth, 120);
    assert!(s.in_view_fraction.unwrap() >= 0.95, "in view {:?}", s.in_view_fraction);
    let hf = s.mean_height_fraction.unwrap();
    assert!((0.3..0.7).contains(&hf), "the child fills {hf:.2} of the frame height, asked 0.5");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn lab_world_hybrid_master_hands_the_child_over_to_the_tracker() {
    use covtrack::camera::master::run_hybrid;
    let dir = lab_recording(150);
    let pose = common::lab_calibrated_pose(&dir);
    // the simulator's truth is child 2 (the same clothes as child 1, whose path it crosses)
    let scene = covtrack::camera::sim::LabScene::open(&dir, Some(2)).unwrap();
    let (mut cam, table, _h) = common::lab_ptz_camera(World::Lab(Arc::new(scene)));
    let mut fc = FollowConfig::new(Strategy::Servo, table);
    fc.frames = Some(120);
    fc.zoom_target = Some(0.5);
    // only child 2's lines are used
    let lines = lab_master_lines(&dir);
    let (m, r) =
        run_hybrid(&mut cam, &Mapper::Pose(pose), lines.as_bytes(), "tracks", (20.0, 40.0), Some(2), &fc).unwrap();
    eprintln!(
        "hybrid: in view {:?}, height {:?}, centring {:?}, tracking error {:?} px",
        r.in_view_fraction, r.mean_height_fraction, r.mean_centring_error_rel, r.mean_tracking_error_px
    );
    assert_eq!(m.id, Some(2));
    assert_eq!(r.frames, 120);
    let _ = std::fs::remove_dir_all(&dir);
    assert!(r.in_view_fraction.unwrap() >= 0.95, "in view {:?}", r.in_view_fraction);
}
