//! Optimiser throughput: chromosome-frames per second of the population-parallel pass
//! versus independent standalone runs, on the same random population: on the CPU
//! engine, then (where a GPU adapter exists, lavapipe included) on the GPU engine (the
//! coalesced pass of `optimiser::gpu_pass` versus chromosomes one by one there).
//! `cargo bench --bench optimiser [-- SEQ FRAMES POPULATION]`
//! (default: ../shared/datasets/Tiger1 if present, else testdata/Crossing; 100 frames; 30).
use covtrack::engine::{CovEngine, CpuEngine};
use covtrack::features::FeatureSet;
use covtrack::gpu::GpuEngine;
use covtrack::optimiser::chromosome::random_population;
use covtrack::optimiser::gpu_pass::track_population_coalesced;
use covtrack::optimiser::scoring::{load_sequence, track_independent, track_population, LoadedSeq, Track};
use covtrack::tracker::TrackerConfig;
use rand::SeedableRng;
use std::path::PathBuf;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with("--")).collect();
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let seq = args.first().map(PathBuf::from).unwrap_or_else(|| {
        let t = root.join("../shared/datasets/Tiger1");
        if t.join("img").is_dir() {
            t
        } else {
            root.join("testdata/Crossing")
        }
    });
    let frames: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(100);
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(30);
    let seq = load_sequence(&seq, Some(frames)).expect("sequence");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let pop = random_population(n, &mut rng);
    let cfg = TrackerConfig::default();
    let cf = (pop.len() * (seq.frames.len() - 1)) as f64;
    println!(
        "{}: {} frames, {} chromosomes, {} threads",
        seq.name,
        seq.frames.len(),
        pop.len(),
        rayon::current_num_threads()
    );
    let mut eng = CpuEngine::new();
    compare(
        "",
        cf,
        || (track_population(&seq, &cfg, &pop).unwrap(), String::new()),
        || alone(&seq, &cfg, &pop, &mut eng),
    );
    let g = match GpuEngine::new() {
        Ok(g) => g,
        Err(e) => {
            println!("GPU: not measured ({e})");
            return;
        }
    };
    println!("GPU: {}", g.device());
    let g = std::cell::RefCell::new(g);
    let one = compare(
        "GPU ",
        cf,
        || {
            let (t, st) = track_population_coalesced(&seq, &cfg, &pop, &mut *g.borrow_mut(), 1).unwrap();
            let note = format!(
                " ({} GPU calls for {} tracker requests, {:.2} calls per frame, {:.1} s in them)",
                st.calls,
                st.requests,
                st.calls as f64 / seq.frames.len() as f64,
                st.engine_s
            );
            (t, note)
        },
        || alone(&seq, &cfg, &pop, &mut *g.borrow_mut()),
    );
    // two groups of trackers called in turn: one group's GPU call overlaps the other's
    // CPU work (on lavapipe both share the CPU)
    let t = Instant::now();
    let (two, st) = track_population_coalesced(&seq, &cfg, &pop, &mut *g.borrow_mut(), 2).unwrap();
    let secs = t.elapsed().as_secs_f64();
    assert!(two.iter().zip(&one).all(|(x, y)| x.boxes == y.boxes), "two groups differ from one");
    println!(
        "GPU population pass, 2 groups: {secs:.1} s, {:.0} chromosome-frames/s ({} GPU calls, {:.1} s in them)",
        cf / secs,
        st.calls,
        st.engine_s
    );
}

/// Every chromosome of `pop` scored alone on `eng`.
fn alone(seq: &LoadedSeq, cfg: &TrackerConfig, pop: &[FeatureSet], eng: &mut dyn CovEngine) -> Vec<Track> {
    pop.iter().map(|&s| track_independent(seq, cfg, s, eng).unwrap()).collect()
}

/// Times the population pass `pass` (its tracks and a note) and the independent runs
/// `one_by_one`, checks they give the same tracks and prints both throughputs; returns
/// the pass's tracks.
fn compare(
    label: &str,
    cf: f64,
    pass: impl FnOnce() -> (Vec<Track>, String),
    one_by_one: impl FnOnce() -> Vec<Track>,
) -> Vec<Track> {
    let t = Instant::now();
    let (a, note) = pass();
    let tp = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let b = one_by_one();
    let ti = t.elapsed().as_secs_f64();
    assert!(a.iter().zip(&b).all(|(x, y)| x.boxes == y.boxes), "{label}population pass differs from independent runs");
    println!("{label}population pass: {:.1} s, {:.0} chromosome-frames/s{note}", tp, cf / tp);
    println!("{label}independent:     {:.1} s, {:.0} chromosome-frames/s", ti, cf / ti);
    println!("{label}speed-up {:.2}x (tracks identical)", ti / tp);
    a
}
