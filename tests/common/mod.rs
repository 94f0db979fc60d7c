//! Shared test support: locating the shared datasets, skipping loudly when absent.
#![allow(dead_code)]
use std::path::PathBuf;

/// `../shared/datasets/NAME` (or `$COVTRACK_DATASETS/NAME`). When missing, prints a note
/// and returns `None`, except under `CI=true`, where a missing dataset fails the test.
pub fn dataset(name: &str) -> Option<PathBuf> {
    let base = std::env::var_os("COVTRACK_DATASETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/datasets"));
    let p = base.join(name);
    if p.join("img").is_dir() {
        return Some(p);
    }
    if std::env::var("CI").as_deref() == Ok("true") {
        panic!("dataset {} missing under CI=true", p.display());
    }
    eprintln!("NOTE: skipping: dataset {} not found (set COVTRACK_DATASETS)", p.display());
    None
}

pub fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_covtrack"))
}

pub fn tmpdir(tag: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("covtrack-test-{}-{}", tag, std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).unwrap();
    p
}

/// Runs `covtrack optimize ARGS`; fails the test, with the run's stderr, unless it
/// succeeds.
pub fn optimize<S: AsRef<std::ffi::OsStr>>(args: impl IntoIterator<Item = S>) -> std::process::Output {
    let args: Vec<std::ffi::OsString> = args.into_iter().map(|a| a.as_ref().to_owned()).collect();
    let o = std::process::Command::new(bin()).arg("optimize").args(&args).output().unwrap();
    assert!(o.status.success(), "optimize {args:?}: {}", String::from_utf8_lossy(&o.stderr));
    o
}

/// The `summary.json` an `optimize` run wrote into `dir`.
pub fn summary(dir: &std::path::Path) -> serde_json::Value {
    let p = dir.join("summary.json");
    serde_json::from_str(&std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
}

/// Whether `ffmpeg` and `ffprobe` run. When not, prints a note and returns false, except
/// under `CI=true`, where their absence fails the test (scripts/setup.sh installs them).
pub fn ffmpeg() -> bool {
    let runs = |exe: &str| std::process::Command::new(exe).arg("-version").output().is_ok_and(|o| o.status.success());
    if runs("ffmpeg") && runs("ffprobe") {
        return true;
    }
    if std::env::var("CI").as_deref() == Ok("true") {
        panic!("ffmpeg/ffprobe missing under CI=true");
    }
    eprintln!("NOTE: skipping: ffmpeg/ffprobe not found on PATH");
    false
}

/// The pose `covtrack calibrate pose --pan 0 --tilt 0` finds from a lab recording's
/// clicked markers (`ptz_markers.csv`, read by the command's own reader).
pub fn lab_calibrated_pose(dir: &std::path::Path) -> covtrack::camera::geometry::PtzPose {
    use covtrack::camera::geometry::{dlt, PtzPose};
    let points = covtrack::cli::calibrate::read_points(&dir.join("ptz_markers.csv")).unwrap();
    let (world, image): (Vec<_>, Vec<_>) = points.into_iter().unzip();
    assert!(world.len() >= 8, "{} markers", world.len());
    PtzPose::from_projection(&dlt(&world, &image).unwrap(), 0.0, 0.0).unwrap()
}

/// Master JSON lines (`{"frame","id","x","y","z","height"}`, one per row) for track rows.
pub fn master_lines(rows: &[covtrack::master::tracks::TrackRow]) -> String {
    rows.iter().map(|r| serde_json::to_string(r).unwrap() + "\n").collect()
}

/// A simulated PTZ camera on 127.0.0.1 looking at `world` (320x240 grabs, stepped clock,
/// the default faults) with the client settings of the camera tests, and its zoom law.
pub fn lab_ptz_camera(
    world: covtrack::camera::sim::World,
) -> (covtrack::camera::vapix::VapixCamera, covtrack::camera::geometry::ZoomTable, covtrack::camera::sim::SimHandle) {
    use covtrack::camera::sim::{self, Clock, Faults, SimConfig};
    use covtrack::camera::vapix::{VapixCamera, VapixConfig};
    use std::time::Duration;
    let mut cfg = SimConfig::new(world);
    cfg.out_size = Some((320, 240));
    cfg.clock = Clock::Step;
    cfg.faults = Faults::default_faults();
    let table = covtrack::camera::geometry::ZoomTable::from_zoom_law(cfg.hfov1, 320, 240, cfg.max_mag, 11);
    let h = sim::start(cfg, "127.0.0.1:0").unwrap();
    let vc = VapixConfig {
        connect_timeout: Duration::from_millis(500),
        read_timeout: Duration::from_millis(800),
        request_timeout: Duration::from_millis(1500),
        retries: 1,
        ..VapixConfig::default()
    };
    (VapixCamera::new(&h.url(), vc).unwrap(), table, h)
}
