//! The lab-school simulator's speed per sensor frame at 640x480 with 4 children
//! (issue 27's target: >= 30 frames/s per sensor on the 2-core machine): the ray cast
//! alone (`render`), with the Kinect v1 depth model (`render_sensor`), and with the colour
//! (JPEG or PNG) and 16-bit depth PNG encoded as `lab-sim` writes them (`..._encode`;
//! no disk). Run: `cargo bench --bench lab`. Criterion's "thrpt" is frames/s.
use covtrack::lab::record::{encode_depth, encode_rgb, frame_key};
use covtrack::lab::sensor::kinect_intrinsics;
use covtrack::lab::{default_sensors, DepthModel, Render, Renderer, RgbFormat, World, WorldSettings};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn bench(c: &mut Criterion) {
    covtrack::init_thread_pool();
    let world = World::new(&WorldSettings { frames: 300, people: 4, ..Default::default() }).unwrap();
    let model = DepthModel::kinect_v1();
    let calib = default_sensors(world.settings.room, 1, kinect_intrinsics(640, 480), &model, 30.0).unwrap().remove(0);
    let r = Renderer::new(&world, calib.intrinsics, calib.sensor_from_world);
    let fx = calib.intrinsics.fx;
    let mut g = c.benchmark_group("lab_640x480_4people");
    g.sample_size(30);
    g.throughput(Throughput::Elements(1));
    let mut out = Render::new(640, 480);
    let (mut rgb, mut depth) = (Vec::new(), Vec::new());
    let mut f = 0usize;
    let mut next = || {
        f = (f + 7) % 300;
        f
    };
    g.bench_function("render", |b| b.iter(|| r.render(&world, &world.bodies(next()), &mut out)));
    g.bench_function("render_sensor", |b| {
        b.iter(|| {
            let i = next();
            r.render(&world, &world.bodies(i), &mut out);
            model.apply(&out, fx, frame_key(1, 0, i), &mut rgb, &mut depth);
        })
    });
    for (name, format) in [("render_sensor_jpeg_encode", RgbFormat::Jpeg), ("render_sensor_png_encode", RgbFormat::Png)]
    {
        g.bench_function(name, |b| {
            b.iter(|| {
                let i = next();
                r.render(&world, &world.bodies(i), &mut out);
                model.apply(&out, fx, frame_key(1, 0, i), &mut rgb, &mut depth);
                let (a, d) = rayon::join(
                    || encode_rgb(&rgb, 640, 480, format, 90).unwrap(),
                    || encode_depth(&depth, 640, 480).unwrap(),
                );
                (a.len(), d.len())
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
