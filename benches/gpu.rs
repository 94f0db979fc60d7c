//! Criterion bench of the GPU engine: one frame's covariances of every window of a
//! 3-scale step-1 grid, per Table 1 feature set and region size, end to end (upload,
//! kernels, readback) and, printed once per case, the per-stage times and the integral
//! pass's bandwidth as a fraction of a plain buffer copy. Skips (with a note) without
//! an adapter. `cargo bench --bench gpu`.

use covtrack::engine::{CovEngine, WindowBatch};
use covtrack::features::FeatureSet;
use covtrack::geometry::IRect;
use covtrack::gpu::bench::{region_windows, synthetic_frame};
use covtrack::gpu::GpuEngine;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn bench(c: &mut Criterion) {
    let mut eng = match GpuEngine::new() {
        Ok(e) => e,
        Err(e) if covtrack::gpu::is_no_adapter(&e) => {
            eprintln!("NOTE: skipping the GPU bench: {e}");
            return;
        }
        Err(e) => panic!("GPU start-up failed: {e}"),
    };
    eprintln!("GPU bench on {}", eng.device());
    let frame = synthetic_frame(640, 480, 1);
    let mut g = c.benchmark_group("gpu_covariances");
    g.sample_size(10);
    for side in [64, 128] {
        let region = IRect::new((640 - side) / 2, (480 - side) / 2, side, side);
        let windows = region_windows(region, 1);
        for (name, set) in [FeatureSet::table1()[0], FeatureSet::table1()[4]] {
            let batch = WindowBatch { region, windows: windows.clone(), sub: set };
            eng.set_profiling(true);
            if eng.covariances(&frame, set, std::slice::from_ref(&batch)).is_ok() {
                let t = eng.last_times;
                let ib = GpuEngine::integral_pass_bytes(region, set.len()) as f64;
                let s = (set.len() + set.len() * (set.len() + 1) / 2) as u64;
                let sums = 8 * s * (side as u64 + 1) * (side as u64 + 1);
                let frac = eng
                    .copy_time(sums, 3)
                    .map(|ct| (ib / t.integral.as_secs_f64()) / (2.0 * sums as f64 / ct.as_secs_f64()))
                    .unwrap_or(f64::NAN);
                eprintln!(
                    "{name} {side}x{side}: {} windows, upload {:?}, features {:?}, integral {:?} ({frac:.2} of copy bandwidth), windows {:?}, readback {:?}",
                    windows.len(),
                    t.upload,
                    t.features,
                    t.integral,
                    t.windows,
                    t.readback
                );
            }
            eng.set_profiling(false);
            g.throughput(Throughput::Elements(windows.len() as u64));
            g.bench_function(format!("{name}/{side}x{side}"), |b| {
                b.iter(|| eng.covariances(&frame, set, std::slice::from_ref(&batch)).unwrap())
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
