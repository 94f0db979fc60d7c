//! Tracking throughput (decode excluded: frames are decoded before timing) on
//! testdata/Crossing, step 2 px, 3 scales, CPU backend, for {R,G,B,X,Y} and all 11
//! features. Targets (issue 2, this 2-core machine): >= 10000 and >= 2000 frames/s.
//! Run: `cargo bench --bench tracking`. Criterion's "thrpt" is frames/s.
use covtrack::engine::CpuEngine;
use covtrack::features::{FeatureSet, Frame};
use covtrack::sequence::Sequence;
use covtrack::tracker::{Tracker, TrackerConfig};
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
    for (name, set) in [("RGBXY", "R,G,B,X,Y"), ("all11", "all")] {
        let cfg = TrackerConfig { features: FeatureSet::parse(set).unwrap(), ..Default::default() };
        g.bench_function(name, |b| {
            b.iter(|| {
                let mut e = CpuEngine::new();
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
