//! The master system (issue 28): a short simulated lab session (320x240, 2 sensors, 4
//! children, the same-clothes pair crossing) recorded into a temporary folder and run
//! through background subtraction, clouds, clusters and tracking; the tracks are scored
//! against the world's ground truth (CLEAR MOT, IDF1, occupancy), streamed over TCP, and
//! the CLI refuses broken inputs by name.

mod common;

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use covtrack::lab::{record, DepthModel, RecordOptions, RgbFormat, WorldSettings};
use covtrack::master::analytics::{grid_l1, occupancy, AnalyticsConfig};
use covtrack::master::mot::evaluate;
use covtrack::master::tracks::read_tracks;
use covtrack::master::{run_recording, MasterConfig, Recording};

const FRAMES: usize = 240;

/// The recording, made once per test binary.
fn session() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("covtrack-master-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let opts = RecordOptions {
            world: WorldSettings { seed: 1, people: 4, frames: FRAMES, fps: 30.0, ..Default::default() },
            sensors: 2,
            width: 320,
            height: 240,
            target: 1,
            rgb: RgbFormat::Jpeg,
            jpeg_quality: 90,
            model: DepthModel::kinect_v1(),
        };
        record(&opts, &dir, &|_| {}).unwrap();
        dir
    })
}

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_covtrack"));
    c.env("XDG_RUNTIME_DIR", "/tmp");
    c
}

#[test]
fn the_session_is_tracked_with_few_errors_and_kept_identities() {
    let dir = session();
    let rec = Recording::open(dir).unwrap();
    assert_eq!((rec.sensors.len(), rec.frames), (2, FRAMES));
    let cfg = MasterConfig { stride: 1, ..Default::default() };
    let (summary, rows) = run_recording(&rec, cfg.clone(), None, false, &mut |_| Ok(())).unwrap();
    let gt = read_tracks(&dir.join("world_tracks.csv")).unwrap();
    let m = evaluate(&gt, &rows, 0.5);
    eprintln!("{}", serde_json::to_string(&m).unwrap());
    eprintln!("{}", serde_json::to_string(&summary).unwrap());
    let a = AnalyticsConfig { room: rec.room.unwrap(), ..Default::default() };
    let l1 = grid_l1(&occupancy(&rows, &a).total, &occupancy(&gt, &a).total);
    eprintln!("occupancy L1 {l1:.4}");
    assert!(m.mota >= 0.85, "MOTA {}", m.mota);
    assert!(m.idf1 >= 0.80, "IDF1 {}", m.idf1);
    assert!(m.id_switches <= 2, "{} identity switches", m.id_switches);
    assert!(m.motp < 0.2, "MOTP {} m", m.motp);
    assert!(l1 <= 0.15, "occupancy L1 {l1}");
    // the same inputs give the same tracks
    let (_, again) = run_recording(&rec, cfg, None, false, &mut |_| Ok(())).unwrap();
    assert_eq!(rows, again);
}

#[test]
fn targets_stream_over_tcp_as_master_messages_with_ids() {
    let dir = session();
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap();
    let out = std::env::temp_dir().join(format!("covtrack-master-tcp-{}.csv", std::process::id()));
    let mut child = bin()
        .args(["master", dir.to_str().unwrap(), "--frames", "60", "--emit"])
        .arg(format!("tcp:{addr}"))
        .arg("--out")
        .arg(&out)
        .spawn()
        .unwrap();
    let (s, _) = l.accept().unwrap();
    let mut lines = 0;
    let mut frames = std::collections::BTreeSet::new();
    for line in std::io::BufReader::new(s).lines() {
        let line = line.unwrap();
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        assert!(v["id"].as_u64().is_some_and(|i| i > 0), "{line}");
        frames.insert(v["frame"].as_u64().unwrap());
        let msg = covtrack::camera::master::parse_line(&line, lines + 1, "tcp").unwrap().unwrap();
        assert!(msg.x > -0.5 && msg.x < 6.5 && msg.z > 0.0, "{line}");
        lines += 1;
    }
    assert!(child.wait().unwrap().success());
    assert!(lines >= 100, "only {lines} lines");
    assert!(frames.len() >= 50, "targets in only {} frames", frames.len());
    let rows = read_tracks(&out).unwrap();
    assert_eq!(rows.len(), lines);
    // the analytics of those tracks: every picture with its table beside it
    let adir = std::env::temp_dir().join(format!("covtrack-master-an-{}", std::process::id()));
    let o = bin()
        .args(["analytics", out.to_str().unwrap(), "--out", adir.to_str().unwrap(), "--room"])
        .arg(dir.join("world.json"))
        .arg("--gt")
        .arg(dir.join("world_tracks.csv"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["occupancy.png", "occupancy.csv", "activity.png", "activity_minutes.csv", "speed_hist.csv"] {
        assert!(adir.join(f).is_file(), "{f} missing");
    }
    for f in ["proximity.png", "proximity.csv", "returns.csv", "returns.json", "analytics.json", "occupancy_gt.png"] {
        assert!(adir.join(f).is_file(), "{f} missing");
    }
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(adir.join("analytics.json")).unwrap()).unwrap();
    assert!(j["occupancy_l1_vs_gt"].as_f64().is_some());
    // mot-eval prints the metrics as JSON
    let o = bin()
        .args(["mot-eval", "--gt", dir.join("world_tracks.csv").to_str().unwrap(), "--tracks", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(j["mota"].as_f64().is_some() && j["idf1"].as_f64().is_some());
    // and the track id each child got, the same pairing as the library's
    let gt = read_tracks(&dir.join("world_tracks.csv")).unwrap();
    let want = covtrack::master::mot::id_mapping(&gt, &rows, 0.5);
    assert!(!want.is_empty());
    for (g, h) in &want {
        assert_eq!(j["track_id_of"][g.to_string()].as_u64(), Some(*h as u64), "{}", j["track_id_of"]);
    }
    let _ = std::fs::remove_dir_all(&adir);
    let _ = std::fs::remove_file(&out);
}

#[test]
fn broken_inputs_are_refused_by_name() {
    let base = std::env::temp_dir().join(format!("covtrack-master-bad-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    std::fs::create_dir_all(base.join("sensor0/rgb")).unwrap();
    std::fs::create_dir_all(base.join("sensor0/depth")).unwrap();
    let o = bin().arg("master").arg(&base).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("calib.json"), "{e}");
    // two sensors with different frame counts
    let src = session();
    for s in ["sensor0", "sensor1"] {
        let d = base.join("mm").join(s);
        for sub in ["rgb", "depth"] {
            std::fs::create_dir_all(d.join(sub)).unwrap();
        }
        std::fs::copy(src.join(s).join("calib.json"), d.join("calib.json")).unwrap();
        let n = if s == "sensor0" { 3 } else { 2 };
        for f in 1..=n {
            let name = format!("{f:04}");
            std::fs::copy(src.join(s).join(format!("rgb/{name}.jpg")), d.join(format!("rgb/{name}.jpg"))).unwrap();
            std::fs::copy(src.join(s).join(format!("depth/{name}.png")), d.join(format!("depth/{name}.png"))).unwrap();
        }
    }
    let o = bin().arg("master").arg(base.join("mm")).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("sensor1") && e.contains("frames"), "{e}");
    // a malformed track line
    let bad = base.join("bad.csv");
    std::fs::write(&bad, "frame,id,x,y,z,height\n1,1,1.0,1.0,0.5,1.0\n2,1,1.0\n").unwrap();
    let o = bin().args(["mot-eval", "--gt"]).arg(&bad).arg("--tracks").arg(&bad).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("bad.csv") && e.contains('3'), "{e}");
    let _ = std::fs::remove_dir_all(&base);
}

/// The whole chain of the lab school: the master system's own tracks (depth images in,
/// not the world's truth) steer the simulated PTZ camera, calibrated from the clicked
/// markers, to the child a researcher picked (world child 1, under whatever id the master
/// gave it); the simulator renders the lab from the head's pose and says whether that
/// child is in the picture.
#[test]
fn the_master_tracks_steer_the_ptz_camera_to_the_picked_child() {
    use covtrack::camera::follow::{FollowConfig, Strategy};
    use covtrack::camera::master::{run_hybrid, run_strict, Mapper, StrictOptions, ZoomAim};
    use covtrack::camera::sim::{LabScene, World};
    use covtrack::master::mot::id_mapping;
    use std::sync::Arc;

    let dir = session();
    let rec = Recording::open(dir).unwrap();
    let cfg = MasterConfig { stride: 1, ..Default::default() };
    let (_, rows) = run_recording(&rec, cfg, None, false, &mut |_| Ok(())).unwrap();
    let gt = read_tracks(&dir.join("world_tracks.csv")).unwrap();
    let k = *id_mapping(&gt, &rows, 0.5).get(&1).expect("child 1 has a master track");
    let lines = common::master_lines(&rows);
    let pose = common::lab_calibrated_pose(dir);

    // a fresh simulated camera per mode, looking at the session with child 1 as its truth
    let scene = Arc::new(LabScene::open(dir, Some(1)).unwrap());
    let camera = || common::lab_ptz_camera(World::Lab(scene.clone()));

    // strict: every master point of child K becomes an absolute move
    let (mut cam, table, _h) = camera();
    let zoom = ZoomAim { target: 0.5, table, frame_height: 240, pose: pose.clone() };
    let opts = StrictOptions { target_id: Some(k), observe: true, zoom: Some(zoom), ..Default::default() };
    let s = run_strict(&mut cam, &Mapper::Pose(pose.clone()), lines.as_bytes(), "master", &opts).unwrap();
    eprintln!(
        "chain: master id {k}, {} aims, in view {:?}, height {:?}",
        s.messages, s.in_view_fraction, s.mean_height_fraction
    );
    assert!(s.frames_with_truth >= 150, "{} frames observed", s.frames_with_truth);
    assert!(s.in_view_fraction.unwrap() >= 0.95, "in view {:?}", s.in_view_fraction);
    let hf = s.mean_height_fraction.unwrap();
    assert!((0.25..0.75).contains(&hf), "the child fills {hf:.2} of the frame height, asked 0.5");

    // hybrid: the first master point of child K aims the camera, the tracker goes on
    let (mut cam, table, _h) = camera();
    let mut fc = FollowConfig::new(Strategy::Servo, table);
    fc.frames = Some(150);
    fc.zoom_target = Some(0.5);
    let (m, r) =
        run_hybrid(&mut cam, &Mapper::Pose(pose), lines.as_bytes(), "master", (20.0, 40.0), Some(k), &fc).unwrap();
    eprintln!(
        "chain hybrid: in view {:?}, height {:?}, tracking error {:?} px",
        r.in_view_fraction, r.mean_height_fraction, r.mean_tracking_error_px
    );
    assert_eq!((m.id, r.frames), (Some(k), 150));
    assert!(r.in_view_fraction.unwrap() >= 0.95, "in view {:?}", r.in_view_fraction);
}
