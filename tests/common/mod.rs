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
