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
