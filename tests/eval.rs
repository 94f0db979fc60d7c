//! The evaluation discipline of `covtrack eval-all` (issue #24): SRE's perturbed first boxes,
//! the attribute table and the fixed split (parsers and the shipped files), and an
//! end-to-end evaluation through the library whose per-attribute and per-half means are
//! checked against the rows.

mod common;

use covtrack::engine::CpuEngine;
use covtrack::evaluate::{
    attribute_means, clip_box, dataset_folders, evaluate_all, evaluate_sequence_with, split_means, sre_boxes,
    summarise, Attributes, EvalOptions, EvalRow, Split,
};
use covtrack::geometry::BBox;
use covtrack::runner::{run_sequence, RunOptions};
use covtrack::sequence::Sequence;
use covtrack::tracker::TrackerConfig;
use covtrack::Error;
use std::path::{Path, PathBuf};

fn close(a: &BBox, b: &BBox) -> bool {
    [(a.x, b.x), (a.y, b.y), (a.w, b.w), (a.h, b.h)].iter().all(|(p, q)| (p - q).abs() < 1e-9)
}

#[test]
fn sre_boxes_by_hand() {
    // 20 x 10 box well inside a 100 x 80 image: shifts of 2 px across, 1 px down,
    // scalings about the centre (20.5, 25.5)
    let b = BBox::new(11.0, 21.0, 20.0, 10.0);
    let want = [
        ("left", BBox::new(9.0, 21.0, 20.0, 10.0)),
        ("right", BBox::new(13.0, 21.0, 20.0, 10.0)),
        ("up", BBox::new(11.0, 20.0, 20.0, 10.0)),
        ("down", BBox::new(11.0, 22.0, 20.0, 10.0)),
        ("up-left", BBox::new(9.0, 20.0, 20.0, 10.0)),
        ("up-right", BBox::new(13.0, 20.0, 20.0, 10.0)),
        ("down-left", BBox::new(9.0, 22.0, 20.0, 10.0)),
        ("down-right", BBox::new(13.0, 22.0, 20.0, 10.0)),
        ("scale 0.8", BBox::new(13.0, 22.0, 16.0, 8.0)),
        ("scale 0.9", BBox::new(12.0, 21.5, 18.0, 9.0)),
        ("scale 1.1", BBox::new(10.0, 20.5, 22.0, 11.0)),
        ("scale 1.2", BBox::new(9.0, 20.0, 24.0, 12.0)),
    ];
    let got = sre_boxes(&b, 100, 80);
    assert_eq!(got.len(), 12);
    for ((gl, gb), (wl, wb)) in got.iter().zip(&want) {
        assert_eq!(gl, wl);
        assert!(close(gb, wb), "{gl}: {gb:?}, expected {wb:?}");
    }
    // at the top-left corner: whatever leaves the image is cut off
    let c = BBox::new(1.0, 5.0, 20.0, 10.0);
    let got = sre_boxes(&c, 100, 80);
    assert!(close(&got[0].1, &BBox::new(1.0, 5.0, 18.0, 10.0)), "{:?}", got[0]); // left: x -1 -> 1
    assert!(close(&got[4].1, &BBox::new(1.0, 4.0, 18.0, 10.0)), "{:?}", got[4]); // up-left
                                                                                 // scale 1.2 about (10.5, 9.5): 24 x 12 at (-1, 4), cut to x 1 .. 23
    assert!(close(&got[11].1, &BBox::new(1.0, 4.0, 22.0, 12.0)), "{:?}", got[11]);
    // at the bottom-right corner of a 100 x 80 image (the box ends exactly at its edge)
    let e = BBox::new(85.0, 75.0, 16.0, 6.0);
    let got = sre_boxes(&e, 100, 80);
    assert!(close(&got[1].1, &BBox::new(86.6, 75.0, 14.4, 6.0)), "{:?}", got[1]); // right
    assert!(close(&got[3].1, &BBox::new(85.0, 75.6, 16.0, 5.4)), "{:?}", got[3]); // down
    assert!(close(&got[0].1, &BBox::new(83.4, 75.0, 16.0, 6.0)), "{:?}", got[0]); // left: untouched
    assert!(close(&clip_box(&e, 100, 80), &e));
}

#[test]
fn attribute_table_parses_and_refuses_bad_lines() {
    let p = Path::new("attrs.tsv");
    let a = Attributes::parse("# comment\n\nA\tSV DEF\nB  OCC SV CM\n", p).unwrap();
    assert_eq!(a.tags.len(), 2);
    assert_eq!(a.tags["A"], ["SV", "DEF"]);
    assert_eq!(a.tags["B"], ["OCC", "SV", "CM"]);
    let bad = [
        ("A\tSV\nB\tSV XX\n", "attrs.tsv:2:", "unknown attribute code 'XX'"),
        ("# c\nA\tSV\n\nB\n", "attrs.tsv:4:", "no attribute codes"),
        ("A\tSV\nA\tOCC\n", "attrs.tsv:2:", "first on line 1"),
    ];
    for (text, at, what) in bad {
        let e = Attributes::parse(text, p).unwrap_err();
        assert!(matches!(e, Error::File { .. }), "{e:?}");
        let m = e.to_string();
        assert!(m.starts_with(at) && m.contains(what), "{text:?}: {m}");
    }
    // a file that is not there is an error naming it
    let e = Attributes::load(Path::new("/nonexistent/attrs.tsv")).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/attrs.tsv"), "{e}");
}

#[test]
fn split_parses_and_refuses_bad_lines() {
    let p = Path::new("split.tsv");
    let s = Split::parse("# fixed\ntuning\tA B\nheld_out\tC\n", p).unwrap();
    assert_eq!(s.tuning, ["A", "B"]);
    assert_eq!(s.held_out, ["C"]);
    let bad = [
        ("tuning A\nheldout C\n", "split.tsv:2:", "expected 'tuning' or 'held_out'"),
        ("tuning A B\nheld_out C A\n", "split.tsv:2:", "'A' is already in the split (line 1)"),
        ("tuning A\ntuning B\nheld_out C\n", "split.tsv:2:", "given twice"),
        ("tuning A\n\nheld_out\n", "split.tsv:3:", "no sequence names"),
        ("tuning A\n", "split.tsv:", "no 'held_out' line"),
    ];
    for (text, at, what) in bad {
        let e = Split::parse(text, p).unwrap_err();
        let m = e.to_string();
        assert!(m.starts_with(at) && m.contains(what), "{text:?}: {m}");
    }
}

const SHARED: [&str; 19] = [
    "Couple",
    "Crossing",
    "David",
    "Dog1",
    "DragonBaby",
    "Girl",
    "Gull2",
    "MotorRolling",
    "S0601",
    "Skiing",
    "Subway",
    "Surfer",
    "Surfing06",
    "Tiger1",
    "Woman",
    "ball1",
    "building5",
    "vot15_bag",
    "wakeboard10",
];

#[test]
fn shipped_tables_cover_the_shared_sequences() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let a = Attributes::load(&root.join("eval/attributes.tsv")).unwrap();
    let mut names: Vec<&str> = a.tags.keys().map(String::as_str).collect();
    let mut want = SHARED.to_vec();
    names.sort();
    want.sort();
    assert_eq!(names, want);
    // the brief's OTB-2015 attributes, spot-checked
    assert_eq!(a.tags["Crossing"], ["SV", "DEF", "FM", "OPR", "BC"]);
    assert_eq!(a.tags["Tiger1"], ["IV", "OCC", "DEF", "MB", "FM", "IPR", "OPR"]);
    let s = Split::load(&root.join("eval/split.tsv")).unwrap();
    assert_eq!(
        s.tuning,
        ["Skiing", "Gull2", "Surfing06", "vot15_bag", "David", "Crossing", "Tiger1", "Subway", "S0601"]
    );
    assert_eq!(
        s.held_out,
        [
            "MotorRolling",
            "wakeboard10",
            "Couple",
            "Surfer",
            "DragonBaby",
            "Dog1",
            "Girl",
            "Woman",
            "ball1",
            "building5"
        ]
    );
    let mut both: Vec<&str> = s.tuning.iter().chain(&s.held_out).map(String::as_str).collect();
    both.sort();
    assert_eq!(both, want);
    // and the shared folder, when present, holds exactly these
    if let Some(c) = common::dataset("Crossing") {
        let found = dataset_folders(c.parent().unwrap()).unwrap();
        let mut f: Vec<String> = found.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
        f.sort();
        assert_eq!(f, want);
    }
}

/// A sequence folder `dir/name` of frames `from..from+n` of testdata/Crossing, its ground
/// truth shifted right by `shift` px from its second frame on.
fn make_seq(dir: &Path, name: &str, from: usize, n: usize, shift: f64) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("testdata/Crossing");
    let gt: Vec<String> =
        std::fs::read_to_string(src.join("groundtruth_rect.txt")).unwrap().lines().map(str::to_string).collect();
    let d = dir.join(name);
    std::fs::create_dir_all(d.join("img")).unwrap();
    let mut lines = Vec::new();
    for i in 0..n {
        std::fs::copy(src.join(format!("img/{:04}.jpg", from + i + 1)), d.join(format!("img/{:04}.jpg", i + 1)))
            .unwrap();
        let v: Vec<f64> = gt[from + i].split(',').map(|s| s.trim().parse().unwrap()).collect();
        let dx = if i == 0 { 0.0 } else { shift };
        lines.push(format!("{},{},{},{}", v[0] + dx, v[1], v[2], v[3]));
    }
    std::fs::write(d.join("groundtruth_rect.txt"), lines.join("\n") + "\n").unwrap();
    d
}

fn mean(rows: &[&EvalRow], f: fn(&EvalRow) -> f64) -> f64 {
    rows.iter().map(|r| f(r)).sum::<f64>() / rows.len() as f64
}

#[test]
fn eval_all_means_per_attribute_and_half_are_those_of_the_rows() {
    let dir = common::tmpdir("eval-all");
    make_seq(&dir, "A", 0, 8, 0.0);
    make_seq(&dir, "B", 40, 8, 12.0);
    make_seq(&dir, "C", 80, 8, 4.0);
    std::fs::create_dir_all(dir.join("not-a-sequence")).unwrap();
    let seqs = dataset_folders(&dir).unwrap();
    let names: Vec<String> = seqs.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["A", "B", "C"]);
    let cfg = TrackerConfig::default();
    let mut e = CpuEngine::new();
    let opts = EvalOptions { frames: Some(6), ..Default::default() };
    let mut seen = Vec::new();
    let rows = evaluate_all(&seqs, &cfg, &mut e, &opts, &mut |r| seen.push(r.sequence.clone())).unwrap();
    assert_eq!(seen, names);
    assert!(rows.iter().all(|r| r.frames == 6 && r.runs == 1));
    // the shifted labels make the rows differ, so a mean over the wrong rows shows
    assert!(rows[1].success_auc < rows[0].success_auc, "{rows:?}");
    assert!(rows[1].norm_precision < rows[0].norm_precision, "{rows:?}");
    let attrs = Attributes::parse("A\tSV DEF\nB\tSV OCC\nZ\tIV\n", Path::new("t.tsv")).unwrap();
    let split = Split::parse("tuning A\nheld_out B Z\n", Path::new("s.tsv")).unwrap();
    let mut s = summarise(rows.clone(), &cfg, &e);
    s.attach_attributes(&attrs);
    s.attach_split(&split);
    let rep = s.attributes.as_ref().unwrap();
    let codes: Vec<&str> = rep.per_attribute.iter().map(|m| m.attribute.as_str()).collect();
    assert_eq!(codes, ["SV", "OCC", "DEF"]); // in ATTRIBUTE_CODES order; IV: no evaluated sequence
    assert_eq!(rep.untagged, ["C"]);
    for m in &rep.per_attribute {
        let with: Vec<&EvalRow> =
            rows.iter().filter(|r| attrs.tags.get(&r.sequence).is_some_and(|t| t.contains(&m.attribute))).collect();
        assert_eq!(m.means.sequences, with.len());
        assert_eq!(m.names, with.iter().map(|r| r.sequence.clone()).collect::<Vec<_>>());
        assert!((m.means.mean_success_auc - mean(&with, |r| r.success_auc)).abs() < 1e-12);
        assert!((m.means.mean_precision_at_20 - mean(&with, |r| r.precision_at_20)).abs() < 1e-12);
        assert!((m.means.mean_norm_precision - mean(&with, |r| r.norm_precision)).abs() < 1e-12);
    }
    assert_eq!(rep.per_attribute[0].means.sequences, 2);
    let sp = s.split.as_ref().unwrap();
    assert_eq!((sp.tuning_names.clone(), sp.held_out_names.clone()), (vec!["A".to_string()], vec!["B".to_string()]));
    assert_eq!(sp.not_in_split, ["C"]);
    let d = sp.difference.as_ref().unwrap();
    assert!((d.mean_success_auc - (rows[1].success_auc - rows[0].success_auc)).abs() < 1e-12);
    assert!((d.mean_norm_precision - (rows[1].norm_precision - rows[0].norm_precision)).abs() < 1e-12);
    assert_eq!(split_means(&rows, &split).held_out, sp.held_out);
    assert_eq!(attribute_means(&rows, &attrs).untagged, ["C"]);
    let means = covtrack::evaluate::Means::of(&rows);
    assert!((s.mean_norm_precision - means.mean_norm_precision).abs() < 1e-12);
    // the JSON carries both
    let j: serde_json::Value = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
    assert_eq!(j["attributes"]["per_attribute"][0]["attribute"], "SV");
    assert_eq!(j["attributes"]["per_attribute"][0]["sequences"], 2);
    assert!(j["split"]["difference"]["mean_success_auc"].is_f64());
    assert!(j["rows"][0]["norm_precision"].is_f64());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sre_is_the_mean_of_the_12_perturbed_runs() {
    let dir = common::tmpdir("eval-sre");
    let p = make_seq(&dir, "S", 0, 4, 0.0);
    let cfg = TrackerConfig::default();
    let mut e = CpuEngine::new();
    let row = evaluate_sequence_with(&p, &cfg, &mut e, &EvalOptions { sre: true, ..Default::default() }).unwrap();
    assert_eq!(row.runs, 12);
    let seq = Sequence::open(&p).unwrap();
    let f = seq.frame(0).unwrap();
    let (mut auc, mut pn) = (0.0, 0.0);
    for (_, b) in sre_boxes(&seq.initial_box().unwrap(), f.width, f.height) {
        let r = run_sequence(&seq, &cfg, &mut e, RunOptions { init: Some(b), ..Default::default() }).unwrap();
        let m = r.metrics.unwrap();
        let b0 = r.per_frame[0].bbox; // the run starts from the perturbed box (up to rounding to pixels)
        assert!([(b0.x, b.x), (b0.y, b.y), (b0.w, b.w), (b0.h, b.h)].iter().all(|(p, q)| (p - q).abs() <= 0.5 + 1e-9));
        auc += m.success_auc / 12.0;
        pn += m.norm_precision_auc / 12.0;
    }
    assert!((row.success_auc - auc).abs() < 1e-9, "{} vs {auc}", row.success_auc);
    assert!((row.norm_precision - pn).abs() < 1e-9, "{} vs {pn}", row.norm_precision);
    // one pass from the ground truth differs from the perturbed runs' mean
    let ope = evaluate_sequence_with(&p, &cfg, &mut e, &EvalOptions::default()).unwrap();
    assert!(ope.runs == 1 && (ope.success_auc - row.success_auc).abs() > 1e-6, "{ope:?} {row:?}");
    // SRE and TRE do not combine
    let both = EvalOptions { sre: true, tre: 3, ..Default::default() };
    assert!(matches!(evaluate_sequence_with(&p, &cfg, &mut e, &both), Err(Error::Usage(_))));
    let _ = std::fs::remove_dir_all(&dir);
}
