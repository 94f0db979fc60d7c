//! Optimiser throughput: chromosome-frames per second of the population-parallel pass
//! versus independent standalone runs, on the same random population: on the CPU
//! engine, then (where a GPU adapter exists, lavapipe included) on the GPU engine (the
//! coalesced pass of `optimiser::gpu_pass` versus chromosomes one by one there).
//! `cargo bench --bench optimiser [-- SEQ FRAMES POPULATION]`
//! (default: ../shared/datasets/Tiger1 if present, else testdata/Crossing; 100 frames; 30).
use covtrack::engine::{CovEngine, CpuEngine};
use covtrack::gpu::GpuEngine;
use covtrack::optimiser::chromosome::random_population;
use covtrack::optimiser::gpu_pass::track_population_coalesced;
use covtrack::optimiser::scoring::{load_sequence, track_independent, track_population};
use covtrack::tracker::TrackerConfig;
use rand::SeedableRng;
use std::path::PathBuf;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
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
    let t = Instant::now();
    let a = track_population(&seq, &cfg, &pop).unwrap();
    let tp = t.elapsed().as_secs_f64();
    let mut eng = CpuEngine::new();
    let t = Instant::now();
    let b: Vec<_> = pop
        .iter()
        .map(|&s| track_independent(&seq, &cfg, s, &mut eng).unwrap())
        .collect();
    let ti = t.elapsed().as_secs_f64();
    assert!(
        a.iter().zip(&b).all(|(x, y)| x.boxes == y.boxes),
        "population pass differs from independent runs"
    );
    println!(
        "{}: {} frames, {} chromosomes, {} threads",
        seq.name,
        seq.frames.len(),
        pop.len(),
        rayon::current_num_threads()
    );
    println!(
        "population-parallel: {:.1} s, {:.0} chromosome-frames/s",
        tp,
        cf / tp
    );
    println!(
        "independent:         {:.1} s, {:.0} chromosome-frames/s",
        ti,
        cf / ti
    );
    println!("speed-up {:.2}x (tracks identical)", ti / tp);
    let mut g = match GpuEngine::new() {
        Ok(g) => g,
        Err(e) => {
            println!("GPU: not measured ({e})");
            return;
        }
    };
    println!("GPU: {}", g.device());
    let t = Instant::now();
    let (a, stats) = track_population_coalesced(&seq, &cfg, &pop, &mut g).unwrap();
    let tp = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let b: Vec<_> = pop
        .iter()
        .map(|&s| track_independent(&seq, &cfg, s, &mut g).unwrap())
        .collect();
    let ti = t.elapsed().as_secs_f64();
    assert!(
        a.iter().zip(&b).all(|(x, y)| x.boxes == y.boxes),
        "GPU population pass differs from independent GPU runs"
    );
    println!(
        "GPU population pass: {:.1} s, {:.0} chromosome-frames/s ({} GPU calls for {} tracker requests, {:.2} calls per frame, {:.1} s in them)",
        tp,
        cf / tp,
        stats.calls,
        stats.requests,
        stats.calls as f64 / seq.frames.len() as f64,
        stats.engine_s
    );
    println!(
        "GPU independent:     {:.1} s, {:.0} chromosome-frames/s",
        ti,
        cf / ti
    );
    println!("GPU speed-up {:.2}x (tracks identical)", ti / tp);
}
