//! `covtrack report`: a page from two small result sets (eval-all's own, with its boxes,
//! and a hand-made one) and a tiny optimisation run names every input with the AUCs
//! `eval` computes, is one self-contained file whose SVGs are well-formed, and bad inputs
//! give errors naming the file (and line). With Chromium installed, the page is also
//! screenshotted headless and must log no console error.
mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn testdata() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("testdata")
}

fn run(args: &[&str]) -> (bool, String, String) {
    let o = Command::new(common::bin()).args(args).output().unwrap();
    (o.status.success(), String::from_utf8_lossy(&o.stdout).into(), String::from_utf8_lossy(&o.stderr).into())
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The AUC `covtrack eval` gives for `results` against Crossing's ground truth, first
/// `n` lines of it.
fn eval_auc(dir: &Path, results: &Path, n: usize) -> f64 {
    let gt: Vec<String> = std::fs::read_to_string(testdata().join("Crossing/groundtruth_rect.txt"))
        .unwrap()
        .lines()
        .take(n)
        .map(String::from)
        .collect();
    let g = dir.join(format!("gt{n}.txt"));
    std::fs::write(&g, gt.join("\n") + "\n").unwrap();
    let (ok, out, err) = run(&["eval", "--gt", s(&g), "--results", s(results)]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    v["success_auc"].as_f64().unwrap()
}

/// Crossing's ground truth shifted by `dx` px, with frame 3 a miss (all zeros).
fn shifted(dir: &Path, dx: f64) -> PathBuf {
    let gt = std::fs::read_to_string(testdata().join("Crossing/groundtruth_rect.txt")).unwrap();
    let mut out = String::new();
    for (i, l) in gt.lines().enumerate() {
        let v: Vec<f64> = l.split(',').map(|x| x.trim().parse().unwrap()).collect();
        if i == 2 {
            out.push_str("0,0,0,0\n");
        } else {
            out.push_str(&format!("{},{},{},{}\n", v[0] + dx, v[1], v[2], v[3]));
        }
    }
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join("Crossing.txt");
    std::fs::write(&p, out).unwrap();
    p
}

fn svgs(html: &str) -> Vec<&str> {
    let mut v = Vec::new();
    let mut rest = html;
    while let Some(a) = rest.find("<svg") {
        let b = rest[a..].find("</svg>").expect("an <svg> without </svg>") + a + 6;
        v.push(&rest[a..b]);
        rest = &rest[b..];
    }
    v
}

#[test]
fn report_of_two_result_sets_and_a_run() {
    let dir = common::tmpdir("report");
    let crossing = testdata().join("Crossing");
    // covtrack's own: eval-all on 20 frames, boxes and table into one folder
    let ours = dir.join("ours");
    let (ok, _, err) =
        run(&["eval-all", s(&crossing), "--frames", "20", "--boxes", s(&ours), "--json", s(&ours.join("eval.json"))]);
    assert!(ok, "{err}");
    assert_eq!(std::fs::read_to_string(ours.join("Crossing.txt")).unwrap().lines().count(), 20);
    let table: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ours.join("eval.json")).unwrap()).unwrap();
    // the other: another tracker's OTB result file
    let other = dir.join("other");
    let other_file = shifted(&other, 6.0);
    // a tiny optimisation run
    let opt = dir.join("opt");
    common::optimize([
        s(&crossing),
        "--frames",
        "8",
        "--population",
        "8",
        "--generations",
        "2",
        "--cost",
        "counted",
        "--no-plots",
        "--out",
        s(&opt),
    ]);
    let html_path = dir.join("report.html");
    let (ok, _, err) = run(&[
        "report",
        &format!("covtrack={}", s(&ours)),
        &format!("shifted={}", s(&other)),
        &format!("npga={}", s(&opt)),
        "--data",
        s(&testdata()),
        "--out",
        s(&html_path),
    ]);
    assert!(ok, "{err}");
    let html = std::fs::read_to_string(&html_path).unwrap();
    // both trackers in the legends with the AUC eval computes (and eval-all wrote)
    let a_ours = eval_auc(&dir, &ours.join("Crossing.txt"), 20);
    assert!((a_ours - table["rows"][0]["success_auc"].as_f64().unwrap()).abs() < 1e-12);
    let a_other = eval_auc(&dir, &other_file, 120);
    assert!(html.contains(&format!("covtrack [{a_ours:.3}]")), "no 'covtrack [{a_ours:.3}]' in the report");
    assert!(html.contains(&format!("shifted [{a_other:.3}]")), "no 'shifted [{a_other:.3}]' in the report");
    // the table: the frames/s of eval-all's table
    let fps = table["rows"][0]["fps"].as_f64().unwrap();
    assert!(html.contains(&format!("{fps:.1}")));
    // the run: its section, picks and front
    assert!(html.contains("Optimisation: npga") && html.contains("knee") && html.contains("generation 1"));
    // self-contained: no network reference, no external resource, no script
    for bad in ["http://", "https://", "<script", "<link", " src=", "@import", "url("] {
        assert!(!html.contains(bad), "the report contains '{bad}'");
    }
    // well-formed SVGs, every one closed
    let v = svgs(&html);
    assert_eq!(v.len(), html.matches("<svg").count());
    assert!(v.len() >= 4, "{} plots", v.len());
    for (i, svg) in v.iter().enumerate() {
        if let Err(e) = roxmltree::Document::parse(svg) {
            panic!("SVG {i} is not well-formed XML: {e}");
        }
    }
    // deterministic: the same inputs give the same bytes
    let again = dir.join("again.html");
    let (ok, _, err) = run(&[
        "report",
        &format!("covtrack={}", s(&ours)),
        &format!("shifted={}", s(&other)),
        &format!("npga={}", s(&opt)),
        "--data",
        s(&testdata()),
        "--out",
        s(&again),
    ]);
    assert!(ok, "{err}");
    assert_eq!(std::fs::read(&again).unwrap(), html.as_bytes());
    screenshot(&html_path, &dir);
}

/// With Chromium present: scripts/report-screenshot.sh makes a PNG of the page, and
/// Chromium logs no console error.
fn screenshot(html: &Path, dir: &Path) {
    if !Path::new("/usr/bin/chromium").exists() {
        eprintln!("NOTE: skipping the screenshot: /usr/bin/chromium not found (apt-get install chromium)");
        return;
    }
    let png = dir.join("report.png");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scripts/report-screenshot.sh");
    let o = Command::new("bash").arg(&script).arg(html).arg(&png).output().unwrap();
    assert!(o.status.success(), "{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    let img = image::open(&png).unwrap().to_rgb8();
    assert_eq!((img.width(), img.height()), (1400, 2000));
    // not blank: the plots' lines are drawn in colour
    assert!(img.pixels().any(|p| p.0 == [0x1f, 0x77, 0xb4] || p.0 == [0xd6, 0x27, 0x28]));
}

#[test]
fn bad_inputs_name_the_file() {
    let dir = common::tmpdir("report-bad");
    let data = testdata();
    let out = dir.join("r.html");
    let report = |args: &[&str]| {
        let mut a = vec!["report", "--data", s(&data), "--out", s(&out)];
        a.extend_from_slice(args);
        let (ok, _, err) = run(&a);
        assert!(!ok, "report {args:?} succeeded");
        err
    };
    // a missing input
    let missing = dir.join("nothing-here");
    let err = report(&[&format!("x={}", s(&missing))]);
    assert!(err.contains("nothing-here") && err.contains("no such file"), "{err}");
    // too few lines
    let short = dir.join("short");
    std::fs::create_dir_all(&short).unwrap();
    std::fs::write(short.join("Crossing.txt"), "1,1,10,10\n2,2,10,10\n").unwrap();
    let err = report(&[&format!("x={}", s(&short))]);
    assert!(err.contains("short/Crossing.txt") && err.contains("2 result lines") && err.contains("120"), "{err}");
    // an unknown sequence
    let unknown = dir.join("unknown");
    std::fs::create_dir_all(&unknown).unwrap();
    std::fs::write(unknown.join("NoSuchSeq.txt"), "1,1,10,10\n").unwrap();
    let err = report(&[&format!("x={}", s(&unknown))]);
    assert!(err.contains("unknown/NoSuchSeq.txt") && err.contains("unknown sequence 'NoSuchSeq'"), "{err}");
    // a malformed line: file and line named
    let bad = dir.join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::write(bad.join("Crossing.txt"), "1,1,10,10\n1,2,3\n").unwrap();
    let err = report(&[&format!("x={}", s(&bad))]);
    assert!(err.contains("bad/Crossing.txt:2"), "{err}");
    // a table without boxes, and the same name twice
    let t = dir.join("table.json");
    std::fs::write(&t, r#"{"rows": [{"sequence": "Crossing", "fps": 10}]}"#).unwrap();
    let err = report(&[&format!("x={}", s(&t))]);
    assert!(err.contains("table.json") && err.contains("--boxes"), "{err}");
    let err = report(&[&format!("x={}", s(&short)), &format!("x={}", s(&bad))]);
    assert!(err.contains("'x' is given twice"), "{err}");
}
