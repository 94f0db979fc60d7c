// Discriminability of a descriptor layout, apart from any tracker logic: per labelled
// frame, every window of the ground-truth size on a 2 px grid over 3x the ground-truth
// box is scored against the first frame's model; a frame is a hit when the minimum lies
// within min(20, half the box's smaller side, >= 5) px of the true centre.
//   cargo run --release --example diag -- FEATURES CONFIGS SEQ...
// CONFIGS: comma-separated BETA:PARTS[:w], BETA = mean weight of the Gaussian embedding
// (0: covariance only), PARTS = letters: h halves, q quadrants, v 3 horizontal bands,
// g 3x3 cells, o drop the whole box; `:w` drops the worst part. Example:
//   diag all 0:,0:h:w,1:g:w ../shared/datasets/{Crossing,Woman}
use covtrack::covariance::SymMat;
use covtrack::distance::{Metric, Model};
use covtrack::features::{compute_features_into, Feature, FeatureSet, FeatureStack};
use covtrack::geometry::IRect;
use covtrack::integral::IntegralTensor;
use covtrack::sequence::Sequence;

fn embed(c: &SymMat, mu: &[f64], beta: f64) -> SymMat {
    let d = c.d;
    let mut g = SymMat::zeros(d + 1);
    for i in 0..d {
        for j in 0..d {
            g.set(i, j, c.get(i, j) + beta * beta * mu[i] * mu[j]);
        }
        g.set(i, d, beta * mu[i]);
        g.set(d, i, beta * mu[i]);
    }
    g.set(d, d, 1.0);
    g
}

fn parts(r: &IRect, spec: &str) -> Vec<IRect> {
    let mut v = vec![*r];
    let (hw, hh) = (r.w / 2, r.h / 2);
    if spec.contains('h') {
        v.push(IRect::new(r.x, r.y, r.w, hh));
        v.push(IRect::new(r.x, r.y + hh, r.w, r.h - hh));
        v.push(IRect::new(r.x, r.y, hw, r.h));
        v.push(IRect::new(r.x + hw, r.y, r.w - hw, r.h));
    }
    if spec.contains('q') {
        for j in 0..2 {
            for i in 0..2 {
                v.push(IRect::new(r.x + i * hw, r.y + j * hh, hw, hh));
            }
        }
    }
    if spec.contains('v') {
        let t = r.h / 3;
        for j in 0..3 {
            v.push(IRect::new(r.x, r.y + j * t, r.w, t));
        }
    }
    if spec.contains('g') {
        let (tw, th) = (r.w / 3, r.h / 3);
        for j in 0..3 {
            for i in 0..3 {
                v.push(IRect::new(r.x + i * tw, r.y + j * th, tw, th));
            }
        }
    }
    if spec.contains('o') {
        v.remove(0);
    }
    v
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let set = FeatureSet::parse(&a[1]).unwrap();
    // configs: beta:spec[:w] (w = drop worst)
    let cfgs: Vec<(f64, String, bool)> = a[2]
        .split(',')
        .map(|s| {
            let p: Vec<&str> = s.split(':').collect();
            (p[0].parse().unwrap(), p.get(1).unwrap_or(&"").to_string(), p.get(2).is_some())
        })
        .collect();
    let fs = set.features();
    let xi: Vec<usize> =
        fs.iter().enumerate().filter(|(_, f)| **f == Feature::X || **f == Feature::Y).map(|(i, _)| i).collect();
    let d = set.len();
    let mut tot = vec![0usize; cfgs.len()];
    let mut n_all = 0;
    let mut s = vec![0.0; 200];
    for sp in &a[3..] {
        let seq = Sequence::open(std::path::Path::new(sp)).unwrap();
        let gt = seq.ground_truth.clone().unwrap();
        let f0 = seq.frame(0).unwrap();
        let b0 = gt[0].unwrap();
        let r0 = b0.to_irect();
        let mut st = FeatureStack { set, region: r0, d: 0, data: vec![] };
        let mut it = IntegralTensor::default();
        compute_features_into(&f0, r0, set, &mut st);
        it.rebuild(&st);
        let rl = IRect::new(0, 0, r0.w, r0.h);
        let desc = |it: &IntegralTensor, r: &IRect, mu0: &[f64], b: f64, s: &mut Vec<f64>| -> SymMat {
            let mut c = SymMat::zeros(d);
            it.covariance(r, &mut c);
            if b == 0.0 {
                return c;
            }
            it.window_sums(r, None, s);
            let mu: Vec<f64> =
                (0..d).map(|i| if xi.contains(&i) { 0.0 } else { s[i] / r.area() as f64 - mu0[i] }).collect();
            embed(&c, &mu, b)
        };
        // per config, per part: model + part mean
        let mut models: Vec<Vec<(Model, Vec<f64>)>> = Vec::new();
        for (b, spec, _) in &cfgs {
            let mut ms = Vec::new();
            for pr in parts(&rl, spec) {
                it.window_sums(&pr, None, &mut s);
                let mu0: Vec<f64> = (0..d).map(|i| s[i] / pr.area() as f64).collect();
                ms.push((Model::new(Metric::Jbld, desc(&it, &pr, &mu0, *b, &mut s)), mu0));
            }
            models.push(ms);
        }
        let mut hits = vec![0usize; cfgs.len()];
        let mut n = 0;
        for (t, g) in gt.iter().enumerate().skip(1) {
            let Some(g) = g else { continue };
            let f = seq.frame(t).unwrap();
            let gr = g.to_irect();
            let (ww, wh) = (gr.w.max(6), gr.h.max(6));
            let (cx, cy) = g.centre();
            let region = IRect::new((cx - 1.5 * ww as f64) as i32, (cy - 1.5 * wh as f64) as i32, 3 * ww, 3 * wh)
                .intersect(&f.bounds());
            if region.w < ww || region.h < wh {
                continue;
            }
            compute_features_into(&f, region, set, &mut st);
            it.rebuild(&st);
            let mut best = vec![(f64::INFINITY, 0.0, 0.0); cfgs.len()];
            let mut y = 0;
            while y + wh <= region.h {
                let mut x = 0;
                while x + ww <= region.w {
                    let r = IRect::new(x, y, ww, wh);
                    let wc =
                        (region.x as f64 + x as f64 + ww as f64 / 2.0, region.y as f64 + y as f64 + wh as f64 / 2.0);
                    for (k, (b, spec, dw)) in cfgs.iter().enumerate() {
                        let ds: Vec<f64> = parts(&r, spec)
                            .iter()
                            .zip(&models[k])
                            .map(|(pr, (m, mu0))| m.distance(&desc(&it, pr, mu0, *b, &mut s)))
                            .collect();
                        let mut dist: f64 = ds.iter().sum();
                        if *dw && ds.len() > 1 {
                            dist -= ds.iter().cloned().fold(f64::MIN, f64::max);
                        }
                        if dist < best[k].0 {
                            best[k] = (dist, wc.0, wc.1);
                        }
                    }
                    x += 2;
                }
                y += 2;
            }
            let gc = (g.x - 1.0 + g.w / 2.0, g.y - 1.0 + g.h / 2.0);
            for k in 0..cfgs.len() {
                let e = ((best[k].1 - gc.0).powi(2) + (best[k].2 - gc.1).powi(2)).sqrt();
                if e <= 20.0f64.min(0.5 * (g.w.min(g.h))).max(5.0) {
                    hits[k] += 1;
                }
            }
            n += 1;
        }
        print!("{:10}", seq.name);
        for k in 0..cfgs.len() {
            print!(" {:.3}", hits[k] as f64 / n as f64);
            tot[k] += hits[k];
        }
        println!();
        n_all += n;
    }
    print!("ALL       ");
    for t in tot.iter().take(cfgs.len()) {
        print!(" {:.3}", *t as f64 / n_all as f64);
    }
    println!("   ({})", a[2]);
}
