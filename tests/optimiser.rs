//! Optimiser tests: population-parallel scoring equals independent runs, determinism,
//! resume == uninterrupted, shard + merge == one run, table I/O, comparison mode, CLI.
mod common;

use covtrack::engine::CpuEngine;
use covtrack::features::FeatureSet;
use covtrack::optimiser::algorithms::exhaustive;
use covtrack::optimiser::algorithms::npga::NpgaParams;
use covtrack::optimiser::chromosome::{all_descriptors, MIN_GENES};
use covtrack::optimiser::objectives::{AccuracyKind, CostMode, MctSource, Objectives, Record};
use covtrack::optimiser::problem::Scorer;
use covtrack::optimiser::scoring::{load_sequence, track_independent, track_population, Cache};
use covtrack::optimiser::study::Study;
use covtrack::optimiser::{checkpoint, run_ga, table, Algorithm, GaOptions, Settings};
use covtrack::tracker::TrackerConfig;
use std::path::{Path, PathBuf};

fn crossing() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("testdata/Crossing")
}

fn counted() -> Objectives {
    Objectives { accuracy: AccuracyKind::Iou, cost: CostMode::Counted }
}

fn study_settings(alg: Algorithm, n: usize, gens: usize, frames: usize, seed: u64) -> Settings {
    let mut s = Settings::for_table(
        alg,
        NpgaParams { population: n, elite: 2, ..Default::default() },
        gens,
        seed,
        counted(),
        Path::new("unused"),
    );
    s.table = None;
    s.seqs = vec![crossing()];
    s.frames = Some(frames);
    s
}

fn sets(names: &[&str]) -> Vec<FeatureSet> {
    names.iter().map(|n| FeatureSet::parse(n).unwrap()).collect()
}

#[test]
fn population_pass_equals_independent_runs() {
    let seq = load_sequence(&crossing(), Some(25)).unwrap();
    let cfg = TrackerConfig::default();
    // enough trackers that together they would compute more than a whole frame's
    // pixels: the pass then computes the features once over the frame (14 x a ~60x160
    // region of a 360x240 frame); the single-tracker pass below uses region images
    let ss = sets(&[
        "all",
        "R,G,B,X,Y",
        "G,Iy,Iyy",
        "X,Y,Mag",
        "R,Ix,Dir",
        "B,Y,Ixx,Iyy,Mag",
        "R,G,B",
        "X,Y,Ix,Iy",
        "G,Ixx,Dir",
        "R,B,Y,Mag",
        "Ix,Iy,Ixx,Iyy",
        "R,G,X,Dir",
        "B,X,Iyy",
        "G,Y,Ix,Mag,Dir",
    ]);
    let pop = track_population(&seq, &cfg, &ss).unwrap();
    let mut cpu = CpuEngine::new();
    for (s, t) in ss.iter().zip(&pop) {
        let alone = track_independent(&seq, &cfg, *s, &mut cpu).unwrap();
        assert_eq!(t.boxes.len(), 25);
        // bit-identical boxes (tracks) and identical counted work
        assert_eq!(t.boxes, alone.boxes, "features {s}");
        assert_eq!(t.work.to_bits(), alone.work.to_bits(), "features {s}");
        assert!(t.work > 0.0);
    }
    // a chromosome's track does not depend on which others share its pass
    let single = track_population(&seq, &cfg, &ss[2..3]).unwrap();
    assert_eq!(single[0].boxes, pop[2].boxes);
    // the sequence keeps its working frames and whole-frame images between passes
    // (as between a GA's generations), and a pass that reads them gives the same tracks
    let kept = seq.prep.bytes();
    assert!(kept > 0, "nothing kept between passes");
    let again = track_population(&seq, &cfg, &ss).unwrap();
    for (a, b) in again.iter().zip(&pop) {
        assert_eq!(a.boxes, b.boxes, "features {}", a.set);
    }
    assert_eq!(seq.prep.bytes(), kept, "a second pass computed its frames again");
}

#[test]
fn same_seed_same_result_and_resume_equals_uninterrupted() {
    let s = study_settings(Algorithm::Npga, 6, 3, 8, 7);
    let timed = |o: GaOptions| {
        let mut sc = s.scorer().unwrap();
        let r = run_ga(&s, sc.as_mut(), o).unwrap();
        (r, sc.timing().unwrap())
    };
    let run = |o: GaOptions| timed(o).0;
    let (a, ta) = timed(GaOptions::default());
    let b = run(GaOptions::default());
    assert_eq!(table::to_csv(&a.cache.records()), table::to_csv(&b.cache.records()));
    assert_eq!(a.population, b.population);
    assert_eq!(a.generations, 3);
    // interrupted after generation 0, then resumed
    let dir = common::tmpdir("opt-resume");
    let _ = run(GaOptions { out: Some(&dir), stop_after: Some(0), ..Default::default() });
    let (cp, cache) = checkpoint::load(&dir).unwrap();
    assert_eq!(cp.generation, 0);
    assert!(!cp.finished);
    assert!(dir.join("gen_000.csv").is_file());
    let first = cp.timing.expect("the checkpoint records the timing");
    assert!(first.chromosome_frames > 0 && first.chromosome_frames < ta.chromosome_frames, "{first:?} vs {ta:?}");
    let (r, tr) = timed(GaOptions { out: Some(&dir), resume: Some((cp, cache)), ..Default::default() });
    // the resumed run counts on from its checkpoint: the uninterrupted run's counts
    assert_eq!(tr.chromosome_frames, ta.chromosome_frames);
    assert!(tr.track_s >= first.track_s);
    assert_eq!(table::to_csv(&r.cache.records()), table::to_csv(&a.cache.records()));
    assert_eq!(r.population, a.population);
    assert_eq!(r.history, a.history);
    let (cp, _) = checkpoint::load(&dir).unwrap();
    assert!(cp.finished);
    assert_eq!(cp.generation, 2);
}

/// A deterministic synthetic scorer: cost grows with d, accuracy from a hash of the bits.
struct Synthetic;
impl Scorer for Synthetic {
    fn score(&mut self, sets: &[FeatureSet], progress: &mut dyn FnMut(u64)) -> covtrack::Result<Vec<Record>> {
        progress(sets.len() as u64);
        Ok(sets
            .iter()
            .map(|s| {
                let h = (s.0 as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40;
                Record {
                    set: *s,
                    mct_ms: f64::NAN,
                    mct_src: MctSource::None,
                    work: (s.len() * s.len()) as f64 + (s.0 % 5) as f64,
                    cle: 1.0 + (h % 1000) as f64 / 7.0,
                    p20: 0.5,
                    auc: (h % 997) as f64 / 997.0,
                    collapsed: h.is_multiple_of(3),
                    final_area_ratio: 0.1 * (h % 13) as f64,
                }
            })
            .collect())
    }
}

#[test]
fn shards_merge_to_the_one_run_table() {
    let s = Settings::for_table(Algorithm::Exhaustive, NpgaParams::default(), 1, 0, counted(), Path::new("x"));
    let whole = common::tmpdir("opt-whole");
    let one =
        exhaustive::run(&s, exhaustive::Shard::whole(), &mut Synthetic, Cache::default(), Some(&whole), 100, false)
            .unwrap();
    assert_eq!(one.len(), 1981);
    let mut dirs = Vec::new();
    for i in 0..3 {
        let d = common::tmpdir(&format!("opt-shard{i}"));
        let part = exhaustive::run(
            &s,
            exhaustive::Shard::parse(&format!("{i}/3")).unwrap(),
            &mut Synthetic,
            Cache::default(),
            Some(&d),
            100,
            false,
        )
        .unwrap();
        assert!(part.len() >= 660 && part.len() <= 661);
        dirs.push(d);
    }
    // a missing shard is refused
    assert!(exhaustive::merge(&dirs[..2]).unwrap_err().to_string().contains("missing"));
    let (_, merged) = exhaustive::merge(&dirs).unwrap();
    assert_eq!(table::to_csv(&merged), table::to_csv(&one));
    assert_eq!(table::to_csv(&merged), std::fs::read_to_string(whole.join("objectives.csv")).unwrap());
    assert!(exhaustive::Shard::parse("3/3").is_err());
}

#[test]
fn table_round_trip_and_errors() {
    let recs = Synthetic.score(&all_descriptors(MIN_GENES)[..50], &mut |_| {}).unwrap();
    let csv = table::to_csv(&recs);
    let back = table::parse(&csv, Path::new("t.csv")).unwrap();
    // NaN != NaN: compare the text form
    assert_eq!(table::to_csv(&back), csv);
    assert_eq!(back.len(), 50);
    let bad = csv.replacen(",0.5,", ",zero,", 1);
    let e = table::parse(&bad, Path::new("t.csv")).unwrap_err().to_string();
    assert!(e.contains("t.csv:2") && e.contains("zero"), "{e}");
    let e = table::parse("nope\n", Path::new("t.csv")).unwrap_err().to_string();
    assert!(e.contains("t.csv:1"), "{e}");
    // tables written before the mct_src column: a number was measured, NaN none
    let old = format!(
        "{}\n11100000000,R+G+B,3,1.5,10,1,1,0.5,0,1\n11010000000,R+G+X,3,NaN,10,1,1,0.5,0,1\n",
        table::HEADER_V1
    );
    let v1 = table::parse(&old, Path::new("old.csv")).unwrap();
    assert_eq!((v1[0].mct_src, v1[1].mct_src), (MctSource::Measured, MctSource::None));
    let e = table::parse(&csv.replacen(",none", ",guessed", 1), Path::new("t.csv")).unwrap_err().to_string();
    assert!(e.contains("t.csv:2") && e.contains("guessed"), "{e}");
}

/// `covtrack optimize` on the first 6 frames of Crossing, population `n` (elite 2),
/// `gens` generations, with `extra` arguments.
fn small_study(n: usize, gens: usize, extra: &[&str]) -> std::process::Output {
    let (n, gens) = (n.to_string(), gens.to_string());
    std::process::Command::new(common::bin())
        .args([
            "optimize",
            crossing().to_str().unwrap(),
            "--frames",
            "6",
            "--population",
            &n,
            "--elite",
            "2",
            "--generations",
            &gens,
        ])
        .args(extra)
        .output()
        .unwrap()
}

/// `--cost calibrated`: the first genotypes and then one in `every` are measured, the
/// others predicted (finite, positive); every front member ends up measured; the
/// summary and console report the model and its errors.
#[test]
fn cli_calibrated_cost_measures_some_and_the_whole_front() {
    let dir = common::tmpdir("opt-calibrated");
    let out = small_study(
        8,
        3,
        &[
            "--cost",
            "calibrated",
            "--mct-first",
            "5",
            "--mct-every",
            "3",
            "--mct-samples",
            "2",
            "--mct-repeats",
            "1",
            "--no-plots",
            "--out",
            dir.to_str().unwrap(),
        ],
    );
    let so = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{so}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(so.contains("MCT cost model: measured"), "{so}");
    let cache = table::read(&dir.join("cache.csv")).unwrap();
    let front: Vec<String> =
        std::fs::read_to_string(dir.join("front.csv")).unwrap().lines().skip(1).map(|l| l.to_string()).collect();
    assert!(!front.is_empty());
    for l in &front {
        assert!(l.ends_with(",measured"), "front member not measured: {l}");
    }
    let (mut modelled, mut picks) = (0, 0);
    for (i, r) in cache.iter().enumerate() {
        let picked = i < 5 || (i - 5) % 3 == 0;
        picks += picked as u64;
        // a genotype not picked may be measured too: it was on the front at some point
        // of the final confirmation (a measured member may then drop off the front)
        match r.mct_src {
            MctSource::Measured => {}
            MctSource::Model => {
                assert!(!picked, "genotype {i} was to be measured");
                assert!(r.mct_ms.is_finite() && r.mct_ms > 0.0, "{r:?}");
                modelled += 1;
            }
            MctSource::None => panic!("genotype {i} has no MCT: {r:?}"),
        }
    }
    assert!(modelled > 0, "nothing was predicted: {cache:?}");
    let sm = common::summary(&dir);
    let cm = &sm["cost_model"];
    assert_eq!(cm["scored"].as_u64().unwrap() as usize, cache.len(), "{cm}");
    // the model is fitted to the picked genotypes only
    assert_eq!(cm["measured"].as_u64().unwrap(), picks, "{cm}");
    assert!(cm["coefficients_ms"]["d^2"].is_number(), "{cm}");
    // where the time went: every scored genotype's frames tracked, the measurements timed
    let t = &sm["timing"];
    assert!(t["chromosome_frames"].as_u64().unwrap() >= 5 * cache.len() as u64, "{t}");
    assert!(t["mct_measurements"].as_u64().unwrap() >= picks && t["mct_s"].as_f64().unwrap() > 0.0, "{t}");
    assert!(so.contains("tracking: ") && so.contains("chromosome-frames"), "{so}");
    // the exhaustive front measures every descriptor: refused with a reason
    let out = std::process::Command::new(common::bin())
        .args(["optimize", crossing().to_str().unwrap(), "--algorithm", "exhaustive", "--cost", "calibrated"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--cost calibrated"));
}

#[test]
fn comparison_on_a_table() {
    let dir = common::tmpdir("opt-compare");
    let tpath = dir.join("objectives.csv");
    let recs = Synthetic.score(&all_descriptors(MIN_GENES), &mut |_| {}).unwrap();
    table::write(&tpath, &recs).unwrap();
    let s = Settings::for_table(
        Algorithm::Npga,
        NpgaParams { population: 30, elite: 8, ..Default::default() },
        20,
        0,
        counted(),
        &tpath,
    );
    let (rows, exact_hv, _rp, nfront) = covtrack::optimiser::compare::compare(&s, 2).unwrap();
    assert!(nfront >= 1 && exact_hv > 0.0);
    assert_eq!(rows.len(), 8);
    for r in &rows {
        assert!(r.hypervolume_fraction > 0.0 && r.hypervolume_fraction <= 1.0 + 1e-12, "{r:?}");
        assert!(r.evaluations <= 30 * 40);
        if let Some(k) = r.evaluations_to_full_front {
            assert!(k <= r.evaluations && r.front_found == nfront);
        }
    }
    // the exact front's hypervolume, computed here another way (issue #26 item 11: it was
    // checked against the same function on the same table): the reference point is the
    // table's worst cost and worst error; the area under the staircase
    // min { error : cost <= x } is integrated between consecutive distinct costs
    let pts: Vec<[f64; 2]> = recs.iter().map(|r| [r.work, 1.0 - r.auc]).collect();
    let r = [pts.iter().map(|p| p[0]).fold(f64::MIN, f64::max), pts.iter().map(|p| p[1]).fold(f64::MIN, f64::max)];
    let mut xs: Vec<f64> = pts.iter().map(|p| p[0]).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    let mut area = 0.0;
    for w in xs.windows(2).chain(std::iter::once(&[*xs.last().unwrap(), r[0]][..])) {
        let best = pts.iter().filter(|p| p[0] <= w[0]).map(|p| p[1]).fold(r[1], f64::min);
        area += (w[1] - w[0]) * (r[1] - best);
    }
    assert!(area > 0.0);
    assert!((exact_hv - area).abs() < 1e-9 * area, "compare's exact HV {exact_hv} vs {area} integrated");
    // and the front's size by brute force
    let on_front =
        (0..pts.len()).filter(|&i| !pts.iter().any(|q| q[0] <= pts[i][0] && q[1] <= pts[i][1] && q != &pts[i])).count();
    assert_eq!(nfront, on_front);
}

/// The 2-D hypervolume of a small front, by hand: (1,5), (2,3), (4,1) against (6,6)
/// dominate 5x1 + 4x2 + 2x2 = 17; a dominated point, a repeated one and one beyond the
/// reference point add nothing.
#[test]
fn hypervolume_of_a_small_front_by_hand() {
    use covtrack::optimiser::indicators::hypervolume;
    let front = [[1.0, 5.0], [2.0, 3.0], [4.0, 1.0]];
    assert!((hypervolume(&front, [6.0, 6.0]) - 17.0).abs() < 1e-12);
    let more = [[4.0, 1.0], [2.0, 4.0], [1.0, 5.0], [2.0, 3.0], [7.0, 0.0], [2.0, 3.0], [6.0, 0.5]];
    assert!((hypervolume(&more, [6.0, 6.0]) - 17.0).abs() < 1e-12);
}

/// Two different sequences (issue #26 item 12: with two copies of one, a mean could not
/// be told from a max or from the first): each objective of the pair is the mean of the
/// two sequences' own.
#[test]
fn study_objectives_are_means_over_sequences() {
    let first = || load_sequence(&crossing(), Some(6)).unwrap();
    // frames 50-57 of Crossing, with their ground truth: another sequence
    let later = || {
        let dir = common::tmpdir("study-later");
        std::fs::create_dir_all(dir.join("img")).unwrap();
        for i in 50..58 {
            std::fs::copy(crossing().join(format!("img/{i:04}.jpg")), dir.join(format!("img/{:04}.jpg", i - 49)))
                .unwrap();
        }
        let gt = std::fs::read_to_string(crossing().join("groundtruth_rect.txt")).unwrap();
        let lines: Vec<&str> = gt.lines().skip(49).take(8).collect();
        std::fs::write(dir.join("groundtruth_rect.txt"), lines.join("\n") + "\n").unwrap();
        load_sequence(&dir, None).unwrap()
    };
    let ss = sets(&["R,G,B", "X,Y,Ix,Iy", "R,Y,Mag"]);
    let score = |seqs| {
        Study::new(seqs, TrackerConfig::default(), covtrack::backend::Backend::Cpu, false)
            .score(&ss, &mut |_| {})
            .unwrap()
    };
    let (a, b, ab) = (score(vec![first()]), score(vec![later()]), score(vec![first(), later()]));
    let mut differ = false;
    for ((x, y), m) in a.iter().zip(&b).zip(&ab) {
        for (name, fx, fy, fm) in
            [("auc", x.auc, y.auc, m.auc), ("cle", x.cle, y.cle, m.cle), ("work", x.work, y.work, m.work)]
        {
            let mean = (fx + fy) / 2.0;
            assert!(
                fm == mean || (fm - mean).abs() <= 1e-9 * fm.abs().max(1.0),
                "{name} of {}: {fm} vs {fx}, {fy}",
                m.set
            );
            differ |= (fx - fy).abs() > 1e-6 * fx.abs().max(1.0);
        }
        assert!(m.mct_ms.is_nan());
    }
    assert!(differ, "the two sequences score alike: the test cannot tell a mean from the first");
}

#[test]
fn cli_optimize_writes_reports() {
    let dir = common::tmpdir("opt-cli");
    let out = small_study(
        6,
        2,
        &["--cost", "counted", "--out", dir.to_str().unwrap(), "--eval", crossing().to_str().unwrap()],
    );
    let so = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{so}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(so.contains("Pareto front") && so.contains("pick (knee)") && so.contains("evaluation set"), "{so}");
    for f in [
        "gen_000.csv",
        "gen_001.csv",
        "gen_000.png",
        "front.csv",
        "front.png",
        "summary.json",
        "checkpoint.json",
        "cache.csv",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let g = std::fs::read_to_string(dir.join("gen_001.csv")).unwrap();
    assert_eq!(g.lines().count(), 7);
    // bad input: a clear error, no panic
    let out = std::process::Command::new(common::bin())
        .args(["optimize", crossing().to_str().unwrap(), "--pc", "1.5"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--pc 1.5"));
    let out = std::process::Command::new(common::bin())
        .args(["optimize", "--objectives-table", "/nonexistent.csv"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent.csv"));
}

#[test]
fn cli_exhaustive_shards_merge_to_the_one_run_table() {
    let base = common::tmpdir("opt-cli-exh");
    let run = |extra: &[&str], out: &Path| {
        let seq = crossing();
        let fixed = [
            seq.to_str().unwrap(),
            "--algorithm",
            "exhaustive",
            "--frames",
            "2",
            "--cost",
            "counted",
            "--no-plots",
            "--out",
            out.to_str().unwrap(),
        ];
        let o = common::optimize(fixed.iter().chain(extra));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let so = run(&[], &base.join("one"));
    assert!(so.contains("1981 descriptors"), "{so}");
    run(&["--shard", "0/2"], &base.join("s0"));
    run(&["--shard", "1/2"], &base.join("s1"));
    let o = std::process::Command::new(common::bin())
        .args(["merge"])
        .arg(base.join("s1"))
        .arg(base.join("s0"))
        .arg("--out")
        .arg(base.join("merged"))
        .arg("--no-plots")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let one = std::fs::read_to_string(base.join("one/objectives.csv")).unwrap();
    let merged = std::fs::read_to_string(base.join("merged/objectives.csv")).unwrap();
    assert_eq!(one.lines().count(), 1982);
    assert_eq!(merged, one);
    assert_eq!(
        std::fs::read_to_string(base.join("merged/front.csv")).unwrap(),
        std::fs::read_to_string(base.join("one/front.csv")).unwrap()
    );
}

/// An exhaustive run resumed from its checkpoint keeps its records and its timing: the
/// summary counts what the run tracked before, not only this process's work.
#[test]
fn resumed_exhaustive_run_keeps_its_timing() {
    let dir = common::tmpdir("opt-exh-resume");
    let run = |extra: &[&str]| {
        // on resume the run's own settings are used (giving them again is refused)
        let fixed: &[&str] = if extra[0] == "--resume" {
            &[]
        } else {
            &["--algorithm", "exhaustive", "--cost", "counted", "--no-plots"]
        };
        common::optimize(fixed.iter().chain(extra));
        (
            std::fs::read(dir.join("objectives.csv")).unwrap(),
            common::summary(&dir)["timing"]["chromosome_frames"].as_u64().unwrap(),
        )
    };
    let d = dir.to_str().unwrap();
    let (first, tracked) = run(&[crossing().to_str().unwrap(), "--frames", "4", "--pass-size", "700", "--out", d]);
    assert_eq!(tracked, 1981 * 3);
    // everything is in the cache: nothing is tracked again, the counts stay
    let (again, still) = run(&["--resume", d]);
    assert_eq!(first, again);
    assert_eq!(still, tracked);
}

/// The synthetic scorer's records of every descriptor, as an objectives table in `dir`.
fn synthetic_table(dir: &Path) -> PathBuf {
    let t = dir.join("objectives.csv");
    table::write(&t, &Synthetic.score(&all_descriptors(MIN_GENES), &mut |_| {}).unwrap()).unwrap();
    t
}

/// `covtrack optimize ARGS` (success or not).
fn optimize_cmd(args: &[&str]) -> std::process::Output {
    std::process::Command::new(common::bin()).arg("optimize").args(args).output().unwrap()
}

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// Issue #26 item 7: `--resume` dropped every other option silently (`--generations 99`
/// could not extend a run). What can change is applied, and the result is the one an
/// uninterrupted run with the new setting gets; the rest is refused by name.
#[test]
fn resume_extends_generations_and_refuses_the_rest_by_name() {
    let base = common::tmpdir("opt-resume-flags");
    let t = synthetic_table(&base);
    let (t, d1, d2) = (t.to_str().unwrap(), base.join("a"), base.join("b"));
    let fixed = ["--objectives-table", t, "--cost", "counted", "--population", "6", "--elite", "2", "--no-plots"];
    let run = |extra: &[&str]| common::optimize(fixed.iter().chain(extra));
    run(&["--generations", "2", "--seed", "3", "--out", d1.to_str().unwrap()]);
    assert_eq!(common::summary(&d1)["generations"], 2);
    common::optimize(["--resume", d1.to_str().unwrap(), "--generations", "4"]);
    assert_eq!(common::summary(&d1)["generations"], 4);
    let (cp, _) = checkpoint::load(&d1).unwrap();
    assert_eq!((cp.generation, cp.settings.generations, cp.finished), (3, 4, true));
    run(&["--generations", "4", "--seed", "3", "--out", d2.to_str().unwrap()]);
    assert_eq!(
        std::fs::read_to_string(d1.join("cache.csv")).unwrap(),
        std::fs::read_to_string(d2.join("cache.csv")).unwrap(),
        "extended on resume != run for 4 generations at once"
    );
    for (flags, named) in [
        (&["--seed", "5"][..], &["--seed"][..]),
        (&["--population", "8", "--accuracy", "cle"][..], &["--population", "--accuracy"][..]),
        (&["--frames", "4"][..], &["--frames"][..]),
    ] {
        let o = optimize_cmd(&[&["--resume", d1.to_str().unwrap()][..], flags].concat());
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{flags:?} accepted on resume");
        assert!(e.contains("cannot be given with it") && named.iter().all(|n| e.contains(n)), "{flags:?}: {e}");
    }
}

/// Issue #26 item 7: on resume, `--eval` judged the picks on whole sequences instead of
/// the run's `--frames`.
#[test]
fn resume_evaluates_on_the_runs_frames() {
    let dir = common::tmpdir("opt-resume-eval");
    let d = dir.to_str().unwrap();
    let out = small_study(4, 1, &["--cost", "counted", "--no-plots", "--out", d]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    common::optimize(["--resume", d, "--eval", crossing().to_str().unwrap()]);
    let ev = &common::summary(&dir)["evaluation_set"];
    assert!(!ev.as_array().unwrap().is_empty(), "{ev}");
    for e in ev.as_array().unwrap() {
        assert_eq!(e["frames"], 6, "{e}");
    }
}

/// Issue #26 item 8: NSGA-II looped for ever making offspring distinct from a population
/// of more than half of the 1981 descriptors; `--population` beyond 1981 is refused.
#[test]
fn nsga2_with_more_than_half_the_descriptors_ends() {
    let dir = common::tmpdir("opt-nsga2-big");
    let t = synthetic_table(&dir);
    let s = Settings::for_table(
        Algorithm::Nsga2,
        NpgaParams { population: 1200, elite: 2, ..Default::default() },
        3,
        0,
        counted(),
        &t,
    );
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut sc = s.scorer().unwrap();
        let _ = tx.send(run_ga(&s, sc.as_mut(), GaOptions::default()).map(|r| (r.generations, r.population.len())));
    });
    let r = rx.recv_timeout(std::time::Duration::from_secs(120)).expect("NSGA-II did not finish in 120 s");
    assert_eq!(r.unwrap(), (3, 1200));
    let o = optimize_cmd(&["--objectives-table", t.to_str().unwrap(), "--cost", "counted", "--population", "2000"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("--population 2000") && e.contains("1981"), "{e}");
}

/// Issue #26 item 9: `--population 8` alone failed ("--elite 8 must be below the
/// population size 8"); the default elite (8 of 30) now scales to 2 of 8.
#[test]
fn population_alone_scales_the_default_elite() {
    let dir = common::tmpdir("opt-small-pop");
    let t = synthetic_table(&dir);
    let d = dir.join("run");
    let args = ["--objectives-table", t.to_str().unwrap(), "--cost", "counted", "--generations", "1", "--no-plots"];
    common::optimize(args.iter().chain(&["--population", "8", "--out", d.to_str().unwrap()]));
    assert_eq!(read_json(&d.join("checkpoint.json"))["settings"]["npga"]["elite"], 2);
    // the lab preset: 24 of 60 -> 8 of 20; an explicit --elite still wins
    common::optimize(args.iter().chain(&["--lab", "--population", "20", "--out", d.to_str().unwrap()]));
    assert_eq!(read_json(&d.join("checkpoint.json"))["settings"]["npga"]["elite"], 8);
    common::optimize(args.iter().chain(&["--population", "8", "--elite", "5", "--out", d.to_str().unwrap()]));
    assert_eq!(read_json(&d.join("checkpoint.json"))["settings"]["npga"]["elite"], 5);
}

// ---- issue #26 item 13: paths never exercised before ----

/// A resumed NSGA-II, PSA (its weights and temperature in the checkpoint) and random
/// search end where an uninterrupted run does.
#[test]
fn resume_equals_uninterrupted_for_nsga2_psa_and_random() {
    let dir = common::tmpdir("opt-resume-algs");
    let t = synthetic_table(&dir);
    for alg in [Algorithm::Nsga2, Algorithm::Psa, Algorithm::Random] {
        let s = Settings::for_table(
            alg,
            NpgaParams { population: 10, elite: 2, ..Default::default() },
            5,
            4,
            counted(),
            &t,
        );
        let whole = run_ga(&s, s.scorer().unwrap().as_mut(), GaOptions::default()).unwrap();
        let d = dir.join(alg.name());
        std::fs::create_dir_all(&d).unwrap();
        run_ga(
            &s,
            s.scorer().unwrap().as_mut(),
            GaOptions { out: Some(&d), stop_after: Some(1), ..Default::default() },
        )
        .unwrap();
        let (cp, cache) = checkpoint::load(&d).unwrap();
        assert_eq!((cp.generation, cp.finished), (1, false), "{alg:?}");
        assert_eq!(cp.psa.is_some(), alg == Algorithm::Psa, "{alg:?}: PSA's state is checkpointed, only PSA's");
        let r = run_ga(
            &s,
            s.scorer().unwrap().as_mut(),
            GaOptions { out: Some(&d), resume: Some((cp, cache)), ..Default::default() },
        )
        .unwrap();
        assert_eq!(table::to_csv(&r.cache.records()), table::to_csv(&whole.cache.records()), "{alg:?}");
        assert_eq!(
            (r.population, r.generations, r.history),
            (whole.population, whole.generations, whole.history),
            "{alg:?}"
        );
    }
}

/// Fails after `left` passes (an exhaustive run cut off in the middle).
struct FailAfter {
    left: usize,
}
impl Scorer for FailAfter {
    fn score(&mut self, sets: &[FeatureSet], progress: &mut dyn FnMut(u64)) -> covtrack::Result<Vec<Record>> {
        if self.left == 0 {
            return Err(covtrack::Error::Tracking("cut off".into()));
        }
        self.left -= 1;
        Synthetic.score(sets, progress)
    }
}

/// An exhaustive run cut off after 3 of its 20 passes resumes from its checkpoint to the
/// table of a run never cut off, scoring only what was left.
#[test]
fn exhaustive_run_cut_off_in_the_middle_resumes() {
    let s = Settings::for_table(Algorithm::Exhaustive, NpgaParams::default(), 1, 0, counted(), Path::new("x"));
    let whole = common::tmpdir("opt-exh-whole");
    let one =
        exhaustive::run(&s, exhaustive::Shard::whole(), &mut Synthetic, Cache::default(), Some(&whole), 100, false)
            .unwrap();
    let d = common::tmpdir("opt-exh-cut");
    let e = exhaustive::run(
        &s,
        exhaustive::Shard::whole(),
        &mut FailAfter { left: 3 },
        Cache::default(),
        Some(&d),
        100,
        false,
    )
    .unwrap_err();
    assert!(e.to_string().contains("cut off"), "{e}");
    let (cp, cache) = checkpoint::load(&d).unwrap();
    assert!(!cp.finished);
    assert_eq!(cache.records().len(), 300);
    // what is left: 17 passes (1681 descriptors), no more
    let mut rest = FailAfter { left: 17 };
    let resumed = exhaustive::run(&s, exhaustive::Shard::whole(), &mut rest, cache, Some(&d), 100, false).unwrap();
    assert_eq!(rest.left, 0);
    assert_eq!(table::to_csv(&resumed), table::to_csv(&one));
    assert_eq!(
        std::fs::read_to_string(d.join("objectives.csv")).unwrap(),
        std::fs::read_to_string(whole.join("objectives.csv")).unwrap()
    );
}

/// A corrupt checkpoint, one of another version, and one without its cache are refused
/// naming the file.
#[test]
fn corrupt_or_wrong_version_checkpoints_are_refused() {
    let dir = common::tmpdir("opt-bad-cp");
    let t = synthetic_table(&dir);
    let d = dir.join("run");
    common::optimize([
        "--objectives-table",
        t.to_str().unwrap(),
        "--cost",
        "counted",
        "--population",
        "6",
        "--generations",
        "1",
        "--no-plots",
        "--out",
        d.to_str().unwrap(),
    ]);
    let cp = d.join("checkpoint.json");
    let good = std::fs::read_to_string(&cp).unwrap();
    let resume = || {
        let o = optimize_cmd(&["--resume", d.to_str().unwrap()]);
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    std::fs::write(&cp, &good[..good.len() / 2]).unwrap();
    let e = resume();
    assert!(e.contains("checkpoint.json") && e.contains("not a checkpoint"), "{e}");
    std::fs::write(&cp, good.replacen("\"version\": 1", "\"version\": 99", 1)).unwrap();
    let e = resume();
    assert!(e.contains("checkpoint.json") && e.contains("checkpoint version 99"), "{e}");
    std::fs::write(&cp, &good).unwrap();
    std::fs::write(d.join("cache.csv"), "not,a,table\n").unwrap();
    let e = resume();
    assert!(e.contains("cache.csv"), "{e}");
    std::fs::remove_file(d.join("checkpoint.json")).unwrap();
    let e = resume();
    assert!(e.contains("checkpoint.json"), "{e}");
}

/// `merge` refuses shards of different settings, a shard given twice, an unfinished
/// shard and a missing one, naming the folder.
#[test]
fn merge_errors_name_the_shard() {
    let base = common::tmpdir("opt-merge-errors");
    let run = |shard: &str, seed: u64| {
        let s = Settings::for_table(Algorithm::Exhaustive, NpgaParams::default(), 1, seed, counted(), Path::new("x"));
        let d = base.join(format!("s{}-{seed}", shard.replace('/', "of")));
        std::fs::create_dir_all(&d).unwrap();
        exhaustive::run(
            &s,
            exhaustive::Shard::parse(shard).unwrap(),
            &mut Synthetic,
            Cache::default(),
            Some(&d),
            400,
            false,
        )
        .unwrap();
        d
    };
    let (a, b, other) = (run("0/2", 0), run("1/2", 0), run("1/2", 9));
    let merge = |dirs: &[&PathBuf]| {
        let o = std::process::Command::new(common::bin())
            .arg("merge")
            .args(dirs)
            .arg("--out")
            .arg(base.join("merged"))
            .arg("--no-plots")
            .output()
            .unwrap();
        (o.status.success(), String::from_utf8_lossy(&o.stderr).into_owned())
    };
    let (ok, e) = merge(&[&a, &other]);
    assert!(!ok && e.contains("settings differ") && e.contains("s1of2-9"), "{e}");
    let (ok, e) = merge(&[&a, &a]);
    assert!(!ok && e.contains("given twice"), "{e}");
    let (ok, e) = merge(&[&a]);
    assert!(!ok && e.contains("shards [1] of 2 are missing"), "{e}");
    // an unfinished shard: its table lacks descriptors
    let csv = std::fs::read_to_string(b.join("objectives.csv")).unwrap();
    let kept: Vec<&str> = csv.lines().take(100).collect();
    std::fs::write(b.join("objectives.csv"), kept.join("\n") + "\n").unwrap();
    let (ok, e) = merge(&[&a, &b]);
    assert!(!ok && e.contains("objectives.csv") && e.contains("unfinished shard"), "{e}");
}

/// `--quality` stops a run before `--generations` once the quality point is met (here
/// a point every population meets: zone 1 + 2 hold 0 % and zone 1 0 % of those).
#[test]
fn quality_point_stops_a_run_early() {
    let dir = common::tmpdir("opt-quality");
    let t = synthetic_table(&dir);
    let run = |q: &[&str], out: &Path| {
        let o = common::optimize(
            [
                "--objectives-table",
                t.to_str().unwrap(),
                "--cost",
                "counted",
                "--population",
                "8",
                "--generations",
                "6",
                "--no-plots",
                "--out",
                out.to_str().unwrap(),
            ]
            .iter()
            .chain(q),
        );
        (String::from_utf8_lossy(&o.stdout).into_owned(), common::summary(out))
    };
    let (so, sm) = run(&["--quality", "1,1,0,0"], &dir.join("q"));
    assert_eq!((sm["generations"].as_u64(), sm["stopped_by_quality"].as_bool()), (Some(1), Some(true)), "{sm}");
    assert!(so.contains("quality point reached"), "{so}");
    assert!(!dir.join("q/gen_001.csv").exists());
    // an unreachable point (zone 1 empty: nothing at or below 0 on both axes... and all of it wanted)
    let (_, sm) = run(&["--quality", "0,0,1,1"], &dir.join("never"));
    assert_eq!((sm["generations"].as_u64(), sm["stopped_by_quality"].as_bool()), (Some(6), Some(false)), "{sm}");
}

/// `--mode original` and `--set` reach the study: the checkpoint's settings hold them,
/// and an unknown setting is refused by name.
#[test]
fn optimize_mode_original_and_set_reach_the_study() {
    let dir = common::tmpdir("opt-mode-set");
    let d = dir.to_str().unwrap();
    let out = small_study(4, 1, &["--cost", "counted", "--no-plots", "--mode", "original", "--out", d]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let cp = read_json(&dir.join("checkpoint.json"));
    assert_eq!(cp["settings"]["tracker"]["mode"], "original", "{}", cp["settings"]["tracker"]);
    let out = small_study(4, 1, &["--cost", "counted", "--no-plots", "--set", "model_window=3", "--out", d]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let cp = read_json(&dir.join("checkpoint.json"));
    assert_eq!(cp["settings"]["tracker"]["improved"]["model_window"], 3, "{}", cp["settings"]["tracker"]);
    let out = small_study(4, 1, &["--cost", "counted", "--set", "no_such=1"]);
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && e.contains("no_such"), "{e}");
}
