//! The master system's speed per frame of 2 sensors at 640x480 with 4 children (issue
//! 28's target: keep up with 2 sensors at 30 fps, i.e. a frame pair in under 33 ms, on
//! the 2-core machine): `step` is background subtraction, cloud, voxels, clusters and
//! tracking on decoded frames (stride 2); `decode_step` adds decoding both sensors' JPEG
//! colour and 16-bit depth PNG (which `covtrack master` does on a read-ahead thread).
//! Frames are rendered once by the lab simulator into a temporary folder. Run:
//! `cargo bench --bench master`. Criterion's "thrpt" is frame pairs/s.
use covtrack::lab::{record, RecordOptions, WorldSettings};
use covtrack::master::{load_frame, Master, MasterConfig, Recording, SensorFrame};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn bench(c: &mut Criterion) {
    covtrack::init_thread_pool();
    let n = 60;
    let dir = std::env::temp_dir().join(format!("covtrack-master-bench-{}", std::process::id()));
    let opts = RecordOptions {
        world: WorldSettings { frames: n, people: 4, ..Default::default() },
        sensors: 2,
        width: 640,
        height: 480,
        ..Default::default()
    };
    record(&opts, &dir, &|_| {}).unwrap();
    let rec = Recording::open(&dir).unwrap();
    let frames: Vec<Vec<SensorFrame>> =
        (0..n).map(|i| (0..2).map(|s| load_frame(&rec, s, i, true).unwrap()).collect()).collect();
    let learning: Vec<Vec<SensorFrame>> =
        (0..2).map(|s| frames.iter().step_by(3).map(|f| f[s].clone()).collect()).collect();
    let calibs = rec.sensors.iter().map(|s| s.calib.clone()).collect::<Vec<_>>();
    let cfg = MasterConfig { room: rec.room.unwrap(), ..Default::default() };
    let mut g = c.benchmark_group("master_2x640x480_4people");
    g.sample_size(20);
    g.throughput(Throughput::Elements(1));
    let mut master = Master::new(cfg.clone(), calibs.clone(), &learning).unwrap();
    let mut i = 0usize;
    g.bench_function("step", |b| {
        b.iter(|| {
            i = (i + 1) % n;
            master.step(&frames[i]).unwrap()
        })
    });
    let mut master = Master::new(cfg, calibs, &learning).unwrap();
    g.bench_function("decode_step", |b| {
        b.iter(|| {
            i = (i + 1) % n;
            let f: Vec<SensorFrame> = (0..2).map(|s| load_frame(&rec, s, i, true).unwrap()).collect();
            master.step(&f).unwrap()
        })
    });
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench);
criterion_main!(benches);
