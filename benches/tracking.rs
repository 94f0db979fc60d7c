//! Tracking throughput (decode excluded: frames are decoded before timing) on
//! testdata/Crossing, step 2 px, 3 scales, CPU backend, for {R,G,B,X,Y} and all 11
//! features: the reference tracker (`original_*`, the algorithm the targets of issue 2
//! name: >= 10000 and >= 2000 frames/s on the 2-core machine) and the default improved
//! tracker (`improved_*`). Run: `cargo bench --bench tracking`. Criterion's "thrpt" is
//! frames/s.
use covtrack::engine::CpuEngine;
use covtrack::features::FeatureSet;
use covtrack::image::Frame;
use covtrack::sequence::Sequence;
use covtrack::tracker::{Mode, Tracker, TrackerConfig};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn frames() -> (Vec<Frame>, covtrack::geometry::BBox) {
    let seq = Sequence::open(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/testdata/Crossing"))).unwrap();
    let f: Vec<Frame> = (0..seq.len().unwrap()).map(|i| seq.frame(i).unwrap()).collect();
    (f, seq.initial_box().unwrap())
}

fn bench(c: &mut Criterion) {
    let (frames, init) = frames();
    let mut g = c.benchmark_group("track_crossing");
    g.sample_size(20);
    g.throughput(Throughput::Elements(frames.len() as u64 - 1));
    covtrack::init_thread_pool();
    for (name, set, mode) in [
        ("original_RGBXY", "R,G,B,X,Y", Mode::Original),
        ("original_all11", "all", Mode::Original),
        ("improved_RGBXY", "R,G,B,X,Y", Mode::Improved),
        ("improved_all11", "all", Mode::Improved),
    ] {
        let cfg = TrackerConfig { features: FeatureSet::parse(set).unwrap(), mode, ..Default::default() };
        // one engine for all iterations, as one tracking run keeps one (its buffers
        // are reused from frame to frame)
        let mut e = CpuEngine::new();
        g.bench_function(name, |b| {
            b.iter(|| {
                let mut t = Tracker::new(cfg.clone(), &mut e, &frames[0], init).unwrap();
                for f in &frames[1..] {
                    t.step(&mut e, f).unwrap();
                }
                t.bbox
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
