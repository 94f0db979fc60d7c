//! End-to-end tests of the core tracker, its CLI and its handling of bad input.
mod common;

use covtrack::engine::CpuEngine;
use covtrack::runner::{run_sequence, RunOptions};
use covtrack::sequence::Sequence;
use covtrack::tracker::TrackerConfig;
use std::path::{Path, PathBuf};
use std::process::Command;

fn crossing() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("testdata/Crossing")
}

fn run(args: &[&str]) -> (bool, String, String) {
    let o = Command::new(common::bin()).args(args).output().unwrap();
    (o.status.success(), String::from_utf8_lossy(&o.stdout).into(), String::from_utf8_lossy(&o.stderr).into())
}

/// A copy of the first `n` frames of Crossing (with ground truth) to damage in a test.
fn crossing_copy(tag: &str, n: usize) -> PathBuf {
    let dir = common::tmpdir(tag);
    std::fs::create_dir_all(dir.join("img")).unwrap();
    for i in 1..=n {
        let f = format!("{i:04}.jpg");
        std::fs::copy(crossing().join("img").join(&f), dir.join("img").join(&f)).unwrap();
    }
    let gt = std::fs::read_to_string(crossing().join("groundtruth_rect.txt")).unwrap();
    let lines: Vec<&str> = gt.lines().take(n).collect();
    std::fs::write(dir.join("groundtruth_rect.txt"), lines.join("\n") + "\n").unwrap();
    dir
}

#[test]
fn track_cli_writes_boxes_report_and_overlay() {
    let dir = common::tmpdir("track");
    let out = dir.join("boxes.txt");
    let json = dir.join("report.json");
    let ov = dir.join("overlay");
    let seq = crossing_copy("track-seq", 30);
    let (ok, stdout, stderr) = run(&[
        "track",
        seq.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
        "--overlay",
        ov.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("frames/s") && stdout.contains("precision@20"), "{stdout}");
    let boxes = std::fs::read_to_string(&out).unwrap();
    assert_eq!(boxes.lines().count(), 30);
    // first line is the initial box
    assert_eq!(boxes.lines().next().unwrap(), "205,151,17,50");
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for k in ["frames", "fps", "mct_seconds", "decode_seconds", "backend", "per_frame", "metrics"] {
        assert!(r.get(k).is_some(), "report lacks {k}");
    }
    assert_eq!(r["frames"], 30);
    assert_eq!(r["backend"], "cpu");
    assert_eq!(r["complete"], true);
    assert!(r["fps"].as_f64().unwrap() > 0.0);
    assert_eq!(r["per_frame"].as_array().unwrap().len(), 30);
    assert!(r["metrics"]["precision_at_20"].as_f64().unwrap() > 0.5, "tracker lost the target in 30 frames");
    assert_eq!(std::fs::read_dir(&ov).unwrap().count(), 30);
    // eval of the written boxes against the ground truth agrees with the report
    let (ok, stdout, stderr) =
        run(&["eval", "--gt", seq.join("groundtruth_rect.txt").to_str().unwrap(), "--results", out.to_str().unwrap()]);
    assert!(ok, "{stderr}");
    let m: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let auc_eval = m["success_auc"].as_f64().unwrap();
    let auc_report = r["metrics"]["success_auc"].as_f64().unwrap();
    assert!((auc_eval - auc_report).abs() < 1e-9, "{auc_eval} vs {auc_report}");
}

#[test]
fn parallel_equals_single_thread_and_is_deterministic() {
    let seq = Sequence::open(&crossing()).unwrap();
    let cfg = TrackerConfig::default();
    let mut par = CpuEngine::new();
    let a = run_sequence(&seq, &cfg, &mut par, RunOptions::default()).unwrap();
    let mut single = CpuEngine::new();
    single.single_thread = true;
    let b = run_sequence(&seq, &cfg, &mut single, RunOptions::default()).unwrap();
    let c = run_sequence(&seq, &cfg, &mut par, RunOptions { preload: true, ..Default::default() }).unwrap();
    assert_eq!(a.frames, 120);
    let boxes = |r: &covtrack::runner::TrackReport| {
        r.per_frame.iter().map(|f| (f.bbox.x, f.bbox.y, f.bbox.w, f.bbox.h, f.distance.to_bits())).collect::<Vec<_>>()
    };
    assert_eq!(boxes(&a), boxes(&b));
    assert_eq!(boxes(&a), boxes(&c));
}

#[test]
fn predictors_and_distances_all_track() {
    let seq = crossing_copy("variants", 25);
    for extra in [["--distance", "logeuclid"], ["--distance", "airm"], ["--features", "R,G,B,X,Y"]] {
        let (ok, stdout, stderr) = run(&["track", seq.to_str().unwrap(), extra[0], extra[1]]);
        assert!(ok, "{extra:?}: {stderr}");
        assert!(stdout.contains("25 frames"), "{stdout}");
    }
}

#[test]
fn predict_and_scales_act_in_original_mode_and_are_refused_in_improved() {
    // the original mode reads them: each changes its boxes
    let seq = crossing_copy("predict", 40);
    let s = seq.to_str().unwrap();
    let boxes = |extra: &[&str]| {
        let out = common::tmpdir("predict-out").join(format!("{}.txt", extra.join("_").replace(',', "-")));
        let mut args = vec!["track", s, "--mode", "original", "--out", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        let (ok, _, stderr) = run(&args);
        assert!(ok, "{extra:?}: {stderr}");
        std::fs::read_to_string(&out).unwrap()
    };
    let linear = boxes(&[]);
    assert_eq!(linear, boxes(&["--predict", "linear", "--scales", "0.95,1,1.05"]), "the defaults as given");
    assert_ne!(linear, boxes(&["--predict", "none"]), "--predict none changed nothing");
    assert_ne!(linear, boxes(&["--predict", "poly2"]), "--predict poly2 changed nothing");
    assert_ne!(linear, boxes(&["--scales", "1"]), "--scales 1 changed nothing");
    // the improved mode (the default) does not: it says what applies instead
    for (flag, v, hint) in [("--predict", "poly2", "velocity_gain"), ("--scales", "0.9,1,1.1", "--scale-steps")] {
        let (ok, _, stderr) = run(&["track", s, flag, v]);
        assert!(!ok, "{flag} accepted in improved mode");
        assert!(stderr.contains(flag) && stderr.contains("--mode original") && stderr.contains(hint), "{stderr}");
    }
}

#[test]
fn bench_prints_table1_sets() {
    let seq = crossing_copy("bench", 12);
    let (ok, stdout, stderr) = run(&["bench", seq.to_str().unwrap(), "--repeat", "1"]);
    assert!(ok, "{stderr}");
    for set in ["RGBXY", "+Ix,Iy", "+Ixx,Iyy", "+Mag", "+Dir"] {
        assert!(stdout.contains(set), "bench output lacks {set}: {stdout}");
    }
}

#[test]
fn missing_frame_is_named() {
    let seq = crossing_copy("gap", 10);
    std::fs::remove_file(seq.join("img/0005.jpg")).unwrap();
    let (ok, _, stderr) = run(&["track", seq.to_str().unwrap()]);
    assert!(!ok);
    assert!(stderr.contains("frame 5 missing"), "{stderr}");
}

#[test]
fn corrupt_frame_stops_with_partial_report() {
    let seq = crossing_copy("corrupt", 10);
    std::fs::write(seq.join("img/0007.jpg"), b"this is not a jpeg").unwrap();
    let dir = common::tmpdir("corrupt-out");
    let out = dir.join("b.txt");
    let json = dir.join("r.json");
    let (ok, _, stderr) =
        run(&["track", seq.to_str().unwrap(), "--out", out.to_str().unwrap(), "--json", json.to_str().unwrap()]);
    assert!(!ok, "a corrupt frame must fail the run");
    assert!(stderr.contains("0007.jpg"), "error must name the frame: {stderr}");
    // nothing already computed is lost: the 6 good frames are written, marked incomplete
    assert_eq!(std::fs::read_to_string(&out).unwrap().lines().count(), 6);
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(r["complete"], false);
    assert!(r["error"].as_str().unwrap().contains("0007.jpg"));
    // the same with frames decoded in blocks (a block of 32 holds the bad frame)
    let r = run_sequence(
        &Sequence::open(&seq).unwrap(),
        &TrackerConfig::default(),
        &mut CpuEngine::new(),
        RunOptions { preload: true, ..Default::default() },
    )
    .unwrap();
    assert_eq!((r.frames, r.complete), (6, false));
    assert!(r.error.as_deref().unwrap_or("").contains("0007.jpg"), "{:?}", r.error);
}

/// Issue #26 item 1: the decoder greys out a truncated JPEG's missing rows and reports
/// success; the cut frame must fail the run, named.
#[test]
fn truncated_jpeg_is_an_error_naming_the_file() {
    let seq = crossing_copy("cut-jpeg", 10);
    let f = seq.join("img/0006.jpg");
    let bytes = std::fs::read(&f).unwrap();
    std::fs::write(&f, &bytes[..bytes.len() / 3]).unwrap();
    let json = common::tmpdir("cut-jpeg-out").join("r.json");
    let (ok, _, stderr) = run(&["track", seq.to_str().unwrap(), "--json", json.to_str().unwrap()]);
    assert!(!ok, "a truncated frame must fail the run");
    assert!(stderr.contains("0006.jpg") && stderr.contains("truncated JPEG"), "{stderr}");
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!((r["frames"].as_u64(), r["complete"].as_bool()), (Some(5), Some(false)));
    // a whole frame with bytes after its end marker still decodes
    let mut padded = bytes.clone();
    padded.extend_from_slice(b"trailing");
    std::fs::write(&f, &padded).unwrap();
    let (ok, _, stderr) = run(&["track", seq.to_str().unwrap()]);
    assert!(ok, "{stderr}");
}

/// `n` frames of Crossing as an MP4 (`faststart`: the index first, as a download cut short has it).
fn crossing_video(dir: &Path, n: usize) -> PathBuf {
    let vid = dir.join("clip.mp4");
    let st = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-framerate", "25", "-i"])
        .arg(crossing().join("img/%04d.jpg"))
        .args(["-frames:v", &n.to_string(), "-c:v", "libx264", "-pix_fmt", "yuv420p", "-movflags", "+faststart"])
        .arg(&vid)
        .status()
        .unwrap();
    assert!(st.success());
    vid
}

/// Issue #26 item 2: a cut-off video decoded 41 of its 120 frames and exited 0 with no
/// error; the decoded count is now checked against ffprobe's.
#[test]
fn truncated_video_fails_with_a_message() {
    if !common::ffmpeg() {
        return;
    }
    let dir = common::tmpdir("cut-video");
    let vid = crossing_video(&dir, 120);
    let bytes = std::fs::read(&vid).unwrap();
    let cut = dir.join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() * 45 / 100]).unwrap();
    let json = dir.join("r.json");
    let (ok, _, stderr) =
        run(&["track", cut.to_str().unwrap(), "--init", "205,151,17,50", "--json", json.to_str().unwrap()]);
    assert!(!ok, "a truncated video must fail the run");
    assert!(stderr.contains("cut.mp4") && stderr.contains("of the 120 frames ffprobe counts"), "{stderr}");
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(r["complete"], false);
    assert!(r["frames"].as_u64().unwrap() < 120 && r["error"].as_str().unwrap().contains("truncated"));
}

/// Issue #26 item 6: `--frames N` was ignored for video input.
#[test]
fn frames_flag_limits_video_input() {
    if !common::ffmpeg() {
        return;
    }
    let dir = common::tmpdir("video-frames");
    let vid = crossing_video(&dir, 20);
    let (ok, out, e) = run(&["track", vid.to_str().unwrap(), "--init", "205,151,17,50", "--frames", "7"]);
    assert!(ok, "{e}");
    assert!(out.contains("clip: 7 frames"), "{out}");
    let mut seq = Sequence::open(&vid).unwrap();
    assert_eq!(seq.len(), Some(20));
    seq.truncate(3, Some(10));
    assert_eq!(seq.len(), Some(10));
    seq.truncate(8, None);
    assert_eq!(seq.len(), Some(2));
    let frames: Vec<_> = seq.reader().unwrap().collect::<Result<_, _>>().unwrap();
    assert_eq!(frames.len(), 2);
    // frames 11 and 12 of the file, numbered from the cut
    assert_eq!(frames.iter().map(|f| f.index).collect::<Vec<_>>(), [0, 1]);
    let whole: Vec<_> = Sequence::open(&vid).unwrap().reader().unwrap().collect::<Result<_, _>>().unwrap();
    assert_eq!(frames[0].frame.rgb, whole[11].frame.rgb);
}

#[test]
fn bad_ground_truth_is_named_with_line() {
    let seq = crossing_copy("gt-short", 10);
    let gt = seq.join("groundtruth_rect.txt");
    let text = std::fs::read_to_string(&gt).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    std::fs::write(&gt, lines[..8].join("\n")).unwrap();
    let (ok, _, stderr) = run(&["track", seq.to_str().unwrap()]);
    assert!(!ok);
    assert!(
        stderr.contains("groundtruth_rect.txt") && stderr.contains("8 ground-truth lines for 10 frames"),
        "{stderr}"
    );

    let mut bad: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
    bad[3] = "12,abc,4,5".into();
    std::fs::write(&gt, bad.join("\n")).unwrap();
    let (ok, _, stderr) = run(&["track", seq.to_str().unwrap()]);
    assert!(!ok);
    assert!(stderr.contains("groundtruth_rect.txt:4") && stderr.contains("'abc'"), "{stderr}");
}

#[test]
fn bad_boxes_are_rejected_clearly() {
    let seq = crossing_copy("boxes", 5);
    let s = seq.to_str().unwrap();
    let (ok, _, e) = run(&["track", s, "--init", "10,10,0,20"]);
    assert!(!ok && e.contains("zero or negative size"), "{e}");
    // issue #26 item 3: NaN was reported as "zero or negative size"
    let (ok, _, e) = run(&["track", s, "--init", "nan,1,2,3"]);
    assert!(!ok && e.contains("'nan'") && e.contains("is not a number") && !e.contains("size"), "{e}");
    let (ok, _, e) = run(&["track", s, "--init", "1,inf,2,3"]);
    assert!(!ok && e.contains("'inf'") && e.contains("not finite"), "{e}");
    let (ok, _, e) = run(&["track", s, "--init", "1000,1000,20,20"]);
    assert!(!ok && e.contains("outside the 360x240 image"), "{e}");
    let (ok, _, e) = run(&["track", s, "--init", "10,10,3,3"]);
    assert!(!ok && e.contains("too small for a descriptor of 11 features"), "{e}");
    // a box partly outside the image is clipped and tracked
    let (ok, _, e) = run(&["track", s, "--init", "-5,100,30,40"]);
    assert!(ok, "{e}");
    let (ok, _, e) = run(&["track", s, "--features", "R,Foo"]);
    assert!(!ok && e.contains("unknown feature 'Foo'"), "{e}");
}

#[test]
fn missing_inputs_are_named() {
    let (ok, _, e) = run(&["track", "/nonexistent/seq"]);
    assert!(!ok && e.contains("/nonexistent/seq") && e.contains("no such file"), "{e}");
    // a folder of frames without ground truth needs --init
    let dir = common::tmpdir("plain");
    for i in 1..=3 {
        std::fs::copy(crossing().join(format!("img/{i:04}.jpg")), dir.join(format!("{i:04}.jpg"))).unwrap();
    }
    let (ok, _, e) = run(&["track", dir.to_str().unwrap()]);
    assert!(!ok && e.contains("--init"), "{e}");
    let (ok, out, e) = run(&["track", dir.to_str().unwrap(), "--init", "205,151,17,50"]);
    assert!(ok, "{e}");
    assert!(out.contains("3 frames"), "{out}");
}

#[test]
fn video_input_uses_ffmpeg_or_says_it_is_missing() {
    let dir = common::tmpdir("video");
    let has_ffmpeg = Command::new("ffmpeg").arg("-version").output().is_ok();
    let vid = dir.join("clip.mp4");
    if has_ffmpeg {
        let st = Command::new("ffmpeg")
            .args(["-v", "error", "-y", "-framerate", "25", "-i"])
            .arg(crossing().join("img/%04d.jpg"))
            .args(["-frames:v", "15", "-c:v", "libx264", "-pix_fmt", "yuv444p", "-qp", "0"])
            .arg(&vid)
            .status()
            .unwrap();
        assert!(st.success());
        let (ok, out, e) = run(&["track", vid.to_str().unwrap(), "--init", "205,151,17,50"]);
        assert!(ok, "{e}");
        assert!(out.contains("15 frames"), "{out}");
    } else {
        std::fs::write(&vid, b"not really a video").unwrap();
        let (ok, _, e) = run(&["track", vid.to_str().unwrap(), "--init", "205,151,17,50"]);
        assert!(!ok && e.contains("ffprobe") && e.contains("ffmpeg"), "{e}");
    }
}

#[test]
fn interpolation_reports_error_against_dense() {
    let dir = common::tmpdir("interp");
    let out = dir.join("filled.txt");
    let gt = crossing().join("groundtruth_rect.txt");
    let (ok, stdout, e) =
        run(&["annotate-interpolate", "--dense", gt.to_str().unwrap(), "--every", "5", "--out", out.to_str().unwrap()]);
    assert!(ok, "{e}");
    assert_eq!(std::fs::read_to_string(&out).unwrap().lines().count(), 120);
    let j: serde_json::Value = serde_json::from_str(&stdout[stdout.find('{').unwrap()..]).unwrap();
    let mce = j["mean_centre_error"].as_f64().unwrap();
    assert!(mce > 0.0 && mce < 5.0, "interpolating every 5th frame of a walking person: {mce}");
    assert!(j["mean_iou"].as_f64().unwrap() > 0.7);
}

/// Every shared sequence (when present): tracks to the end, metrics over all labelled
/// frames, memory bounded (frames are streamed).
#[test]
fn shared_sequences_track_to_the_end() {
    for name in ["Crossing", "Couple", "Tiger1", "Girl", "Woman", "Dog1", "Subway", "vot15_bag"] {
        let Some(p) = common::dataset(name) else { continue };
        let seq = Sequence::open(&p).unwrap();
        let n = seq.len().unwrap();
        let cfg = TrackerConfig { features: "R,G,B,X,Y,Ix,Iy".parse().unwrap(), ..Default::default() };
        let r = run_sequence(&seq, &cfg, &mut CpuEngine::new(), RunOptions::default()).unwrap();
        assert!(r.complete, "{name}: {:?}", r.error);
        assert_eq!(r.frames, n);
        let m = r.metrics.unwrap();
        let labelled = seq.ground_truth.as_ref().unwrap().iter().filter(|b| b.is_some()).count();
        assert_eq!(m.frames, labelled, "{name}");
        if name == "Dog1" {
            // in its own process, so the peak is this run's alone
            let json = common::tmpdir("dog1").join("r.json");
            let (ok, _, e) = run(&["track", p.to_str().unwrap(), "--json", json.to_str().unwrap()]);
            assert!(ok, "{e}");
            let rep: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
            let rss = rep["peak_rss_mb"].as_f64().unwrap();
            assert!(rss < 200.0, "peak memory {rss:.0} MB on Dog1's {n} frames");
        }
    }
}

#[allow(dead_code)]
fn _uses(_: &Path) {}

// ---- issue #26 item 13: paths never exercised before ----

/// Frames `from..from+n` (0-based) of Crossing as their own OTB folder.
fn crossing_part(tag: &str, from: usize, n: usize) -> PathBuf {
    let dir = common::tmpdir(tag);
    std::fs::create_dir_all(dir.join("img")).unwrap();
    for i in 0..n {
        std::fs::copy(
            crossing().join(format!("img/{:04}.jpg", from + i + 1)),
            dir.join(format!("img/{:04}.jpg", i + 1)),
        )
        .unwrap();
    }
    let gt = std::fs::read_to_string(crossing().join("groundtruth_rect.txt")).unwrap();
    let lines: Vec<&str> = gt.lines().skip(from).take(n).collect();
    std::fs::write(dir.join("groundtruth_rect.txt"), lines.join("\n") + "\n").unwrap();
    dir
}

fn json_of(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// `eval-all` agrees with `track` on the same frames, and `--tre 3` is the mean of the
/// runs from its three starts (each tracked here as its own sequence).
#[test]
fn eval_all_and_tre_agree_with_track_runs() {
    let seq = crossing_part("eval-all", 0, 30);
    let dir = common::tmpdir("eval-all-out");
    let auc_of_track = |s: &Path, tag: &str| {
        let j = dir.join(format!("{tag}.json"));
        let (ok, _, e) = run(&["track", s.to_str().unwrap(), "--json", j.to_str().unwrap()]);
        assert!(ok, "{e}");
        json_of(&j)["metrics"]["success_auc"].as_f64().unwrap()
    };
    let one = dir.join("ope.json");
    let (ok, out, e) = run(&["eval-all", seq.to_str().unwrap(), "--json", one.to_str().unwrap()]);
    assert!(ok, "{e}");
    assert!(out.contains("MEAN"), "{out}");
    let row = &json_of(&one)["rows"][0];
    assert_eq!(row["frames"], 30);
    let ope = auc_of_track(&seq, "whole");
    assert!((row["success_auc"].as_f64().unwrap() - ope).abs() < 1e-12, "{row} vs track's {ope}");
    let tre = dir.join("tre.json");
    let (ok, out, e) = run(&["eval-all", seq.to_str().unwrap(), "--tre", "3", "--json", tre.to_str().unwrap()]);
    assert!(ok, "{e}");
    assert!(out.contains("TRE 3 starts"), "{out}");
    let gt = covtrack::sequence::parse_ground_truth(&seq.join("groundtruth_rect.txt")).unwrap();
    let starts = covtrack::evaluate::tre_starts(&gt, 3);
    assert_eq!(starts, [0, 8, 16]);
    let mean = starts
        .iter()
        .map(|&s| auc_of_track(&crossing_part(&format!("tre{s}"), s, 30 - s), &format!("t{s}")))
        .sum::<f64>()
        / 3.0;
    let got = json_of(&tre)["rows"][0]["success_auc"].as_f64().unwrap();
    assert!((got - mean).abs() < 1e-12, "TRE AUC {got} vs the mean of the three runs {mean}");
}

/// `annotate-interpolate --sparse`: labelled lines kept, the gaps linear, the ends held.
#[test]
fn annotate_interpolate_sparse_fills_linearly() {
    let dir = common::tmpdir("interp-sparse");
    let sparse = dir.join("sparse.txt");
    std::fs::write(&sparse, "0,0,0,0\n10,20,30,40\n0,0,0,0\n0,0,0,0\n14,24,34,44\n0,0,0,0\n").unwrap();
    let out = dir.join("filled.txt");
    let (ok, so, e) =
        run(&["annotate-interpolate", "--sparse", sparse.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(ok, "{e}");
    assert!(so.contains("6 frames, 2 labelled, 4 interpolated"), "{so}");
    let lines: Vec<String> = std::fs::read_to_string(&out).unwrap().lines().map(String::from).collect();
    let boxes: Vec<covtrack::geometry::BBox> = lines.iter().map(|l| covtrack::cli::parse_box(l).unwrap()).collect();
    let want = [
        (10., 20., 30., 40.),
        (10., 20., 30., 40.),
        (11.333, 21.333, 31.333, 41.333),
        (12.667, 22.667, 32.667, 42.667),
        (14., 24., 34., 44.),
        (14., 24., 34., 44.),
    ];
    for (b, w) in boxes.iter().zip(want) {
        for (g, x) in [(b.x, w.0), (b.y, w.1), (b.w, w.2), (b.h, w.3)] {
            assert!((g - x).abs() < 2e-3, "{lines:?}");
        }
    }
    // with nothing labelled: a clear error
    std::fs::write(&sparse, "0,0,0,0\n0,0,0,0\n").unwrap();
    let (ok, _, e) =
        run(&["annotate-interpolate", "--sparse", sparse.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(!ok && e.contains("no labelled frame"), "{e}");
}

/// A corrupt first frame: an error naming it, nothing tracked.
#[test]
fn corrupt_first_frame_is_named() {
    let seq = crossing_copy("corrupt-first", 5);
    std::fs::write(seq.join("img/0001.jpg"), b"\xFF\xD8 not really").unwrap();
    let json = common::tmpdir("corrupt-first-out").join("r.json");
    let (ok, _, e) = run(&["track", seq.to_str().unwrap(), "--json", json.to_str().unwrap()]);
    assert!(!ok && e.contains("0001.jpg"), "{e}");
}

/// `eval` with a results file of another length than the ground truth: refused, naming
/// both counts.
#[test]
fn eval_length_mismatch_is_refused() {
    let dir = common::tmpdir("eval-len");
    let res = dir.join("r.txt");
    std::fs::write(&res, "205,151,17,50\n205,151,17,50\n").unwrap();
    let gt = crossing().join("groundtruth_rect.txt");
    let (ok, _, e) = run(&["eval", "--gt", gt.to_str().unwrap(), "--results", res.to_str().unwrap()]);
    assert!(!ok && e.contains("r.txt") && e.contains("2 result lines for 120 ground-truth lines"), "{e}");
}
