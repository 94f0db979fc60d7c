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
    // the exhaustive search over the same table is the exact front: HV fraction 1
    let all_found = Synthetic.score(&all_descriptors(MIN_GENES), &mut |_| {}).unwrap();
    let rp = covtrack::optimiser::indicators::table_reference(&all_found, &counted());
    assert!(
        (covtrack::optimiser::indicators::front_hypervolume(&all_found, &counted(), rp) - exact_hv).abs()
            < 1e-9 * exact_hv
    );
}

#[test]
fn study_objectives_are_means_over_sequences() {
    let seq = || load_sequence(&crossing(), Some(6)).unwrap();
    let ss = sets(&["R,G,B", "X,Y,Ix,Iy"]);
    let mut one = Study::new(vec![seq()], TrackerConfig::default(), covtrack::backend::Backend::Cpu, false);
    let mut two = Study::new(vec![seq(), seq()], TrackerConfig::default(), covtrack::backend::Backend::Cpu, false);
    let a = one.score(&ss, &mut |_| {}).unwrap();
    let b = two.score(&ss, &mut |_| {}).unwrap();
    for (x, y) in a.iter().zip(&b) {
        assert!((x.auc - y.auc).abs() < 1e-12 && (x.work - y.work).abs() < 1e-9 * x.work);
        assert!(x.mct_ms.is_nan());
    }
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
        common::optimize(["--algorithm", "exhaustive", "--cost", "counted", "--no-plots"].iter().chain(extra));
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
