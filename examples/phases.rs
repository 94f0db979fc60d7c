// Per-phase timing of one typical Crossing frame (features, integral,
// distances). cargo run --release --example phases -- SEQ FEATURES
use covtrack::covariance::Scratch;
use covtrack::distance::{Metric, Model};
use covtrack::features::{compute_features_into, FeatureSet, FeatureStack};
use covtrack::image::Frame;
use covtrack::integral::IntegralTensor;
use covtrack::sequence::Sequence;
use covtrack::tracker::{candidate_windows, TrackerConfig};
use std::time::Instant;
fn main() {
    covtrack::init_thread_pool();
    rayon::scope(|_| run());
}
fn run() {
    let a: Vec<String> = std::env::args().collect();
    let seq = Sequence::open(std::path::Path::new(&a[1])).unwrap();
    let f: Frame = seq.frame(1).unwrap();
    let init = seq.initial_box().unwrap();
    let set = FeatureSet::parse(&a[2]).unwrap();
    let cfg = TrackerConfig { features: set, ..Default::default() };
    let c = init.centre();
    let (region, wins, _) = candidate_windows(&f.bounds(), c, (init.w, init.h), &cfg, set.len());
    println!("region {}x{}, {} windows, d {}", region.w, region.h, wins.len(), set.len());
    let mut st = FeatureStack { set, region, d: 0, data: vec![] };
    let mut it = IntegralTensor::default();
    let n = 400;
    let (mut bf, mut bi, mut bd) = (f64::MAX, f64::MAX, f64::MAX);
    for _rep in 0..8 {
        let t = Instant::now();
        for _ in 0..n {
            compute_features_into(&f, region, set, &mut st);
        }
        let tf = t.elapsed().as_secs_f64() / n as f64;
        let t = Instant::now();
        for _ in 0..n {
            it.rebuild(&st);
        }
        let ti = t.elapsed().as_secs_f64() / n as f64;
        let mut c0 = covtrack::covariance::SymMat::zeros(set.len());
        it.covariance(&wins[0].relative_to(&region), &mut c0);
        let model = Model::new(Metric::Jbld, c0);
        let mut sc = Scratch::default();
        let t = Instant::now();
        let mut acc = 0.0;
        for _ in 0..n / 4 {
            for w in &wins {
                acc += model.distance_window(&it, &w.relative_to(&region), None, &mut sc);
            }
        }
        let td = t.elapsed().as_secs_f64() / (n / 4) as f64;
        bf = bf.min(tf);
        bi = bi.min(ti);
        bd = bd.min(td);
        let _ = acc;
    }
    let (tf, ti, td) = (bf, bi, bd);
    println!("features {:.1} us, integral {:.1} us, distances {:.1} us ({:.1} ns/window), total {:.1} us -> {:.0} fps single-thread ",
        tf * 1e6, ti * 1e6, td * 1e6, td * 1e9 / wins.len() as f64, (tf + ti + td) * 1e6, 1.0 / (tf + ti + td));
}
