// Profiling loop: tracks a sequence N times with one feature set (decode excluded),
// prints the best and median pass in frames/s.
// cargo run --release --example prof -- SEQ FEATURES REPEAT   (IMPROVED=1: improved mode;
// SINGLE=1: the engine single-threaded, a steadier figure on a noisy VM; SET=NAME=VALUE,..:
// tracker genes as `--set`)
use covtrack::engine::CpuEngine;
use covtrack::features::FeatureSet;
use covtrack::image::Frame;
use covtrack::sequence::Sequence;
use covtrack::tracker::{Mode, Tracker, TrackerConfig};
fn main() {
    covtrack::init_thread_pool();
    let a: Vec<String> = std::env::args().collect();
    let seq = Sequence::open(std::path::Path::new(&a[1])).unwrap();
    let frames: Vec<Frame> = (0..seq.len().unwrap()).map(|i| seq.frame(i).unwrap()).collect();
    let init = seq.initial_box().unwrap();
    let mode = if std::env::var("IMPROVED").is_ok() { Mode::Improved } else { Mode::Original };
    let mut cfg = TrackerConfig { features: FeatureSet::parse(&a[2]).unwrap(), mode, ..Default::default() };
    // SET=NAME=VALUE,NAME=VALUE: tracker genes, as `--set`
    for kv in std::env::var("SET").unwrap_or_default().split(',').filter(|s| !s.is_empty()) {
        cfg.improved.set_assignment(kv).unwrap();
    }
    let n: usize = a[3].parse().unwrap();
    let mut e = CpuEngine::new();
    e.single_thread = std::env::var("SINGLE").is_ok();
    let mut fps = Vec::new();
    for _ in 0..n {
        let t = std::time::Instant::now();
        let mut tr = Tracker::new(cfg.clone(), &mut e, &frames[0], init).unwrap();
        for f in &frames[1..] {
            tr.step(&mut e, f).unwrap();
        }
        fps.push((frames.len() - 1) as f64 / t.elapsed().as_secs_f64());
    }
    fps.sort_by(|a, b| a.partial_cmp(b).unwrap());
    println!("best {:.0} median {:.0} frames/s", fps[fps.len() - 1], fps[fps.len() / 2]);
}
