//! Reports of an optimisation (`--out DIR`): per generation `gen_NNN.csv` (genotype,
//! features, objectives, NOS values, rank, niche count, fitness, CLE/P@20/AUC, collapse
//! flag) and `gen_NNN.png` (the NOS: points, niche circles, ids, current front); at the
//! end `front.csv`, `front.png` (the front in real units among all evaluated
//! descriptors) and the picks: the knee point, "most accurate under a cost budget" and
//! "fastest under an error budget".
//!
//! Text in plots needs a TrueType font: the first of `$COVTRACK_FONT` and the usual
//! DejaVu/Liberation paths that exists is used; without one, plots are drawn without
//! text (a note says so once).

use super::algorithms::npga::Analysis;
use super::indicators::nondominated;
use super::objectives::{Objectives, Record};
use super::table::features_field;
use crate::error::{Error, Result};
use plotters::prelude::*;
use serde::Serialize;
use std::path::Path;
use std::sync::OnceLock;

const FONT_PATHS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// Registers a font for plot text once; false when none is found.
pub fn font_available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        let mut paths: Vec<String> = std::env::var("COVTRACK_FONT").into_iter().collect();
        paths.extend(FONT_PATHS.iter().map(|s| s.to_string()));
        for p in paths {
            if let Ok(bytes) = std::fs::read(&p) {
                let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, leaked).is_ok() {
                    return true;
                }
            }
        }
        eprintln!("note: no TrueType font found (set COVTRACK_FONT): plots are drawn without text");
        false
    })
}

fn perr<E: std::fmt::Display>(p: &Path) -> impl Fn(E) -> Error + '_ {
    move |e| Error::file(p, None, format!("plot: {e}"))
}

fn save_png(path: &Path, w: u32, h: u32, buf: Vec<u8>) -> Result<()> {
    let img = image::RgbImage::from_raw(w, h, buf)
        .ok_or_else(|| Error::file(path, None, "plot buffer has the wrong size"))?;
    img.save(path).map_err(|e| Error::file(path, None, format!("cannot write PNG: {e}")))
}

/// Writes `gen_NNN.csv`.
pub fn write_generation_csv(path: &Path, recs: &[Record], an: &[Analysis], obj: &Objectives) -> Result<()> {
    let mut s = String::from("id,bits,features,d,cost,accuracy,nos_cost,nos_accuracy,rank,niche,fitness,mct_ms,work,cle,p20,auc,collapsed,mct_src\n");
    for (i, (r, a)) in recs.iter().zip(an).enumerate() {
        s.push_str(&format!(
            "{},{},{},{},{},{},{:.6},{:.6},{},{},{:.6},{},{},{},{},{},{},{}\n",
            i,
            crate::optimiser::chromosome::bits(r.set),
            features_field(r.set),
            r.set.len(),
            obj.cost(r),
            obj.accuracy(r),
            a.nos[0],
            a.nos[1],
            a.rank,
            a.niche,
            a.fitness,
            r.mct_ms,
            r.work,
            r.cle,
            r.p20,
            r.auc,
            r.collapsed as u8,
            r.mct_src.name()
        ));
    }
    std::fs::write(path, s).map_err(|e| Error::io(path, e))
}

/// Writes `gen_NNN.png`: the population in the NOS.
pub fn plot_nos(path: &Path, gen: usize, an: &[Analysis], radius: f64, obj: &Objectives) -> Result<()> {
    let text = font_available();
    let (w, h) = (720u32, 720u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(perr(path))?;
        let mut b = ChartBuilder::on(&root);
        b.margin(20);
        if text {
            b.caption(format!("generation {gen}: normalised objective space"), ("sans-serif", 22))
                .x_label_area_size(40)
                .y_label_area_size(50);
        }
        let mut chart = b.build_cartesian_2d(-0.05f64..1.05f64, -0.05f64..1.05f64).map_err(perr(path))?;
        if text {
            chart
                .configure_mesh()
                .x_desc(format!("normalised {}", obj.cost_label()))
                .y_desc(format!("normalised {}", obj.accuracy_label()))
                .draw()
                .map_err(perr(path))?;
        }
        // niche radius in pixels (the axes have equal scale)
        let (px0, _) = chart.backend_coord(&(0.0, 0.0));
        let (px1, _) = chart.backend_coord(&(radius, 0.0));
        let rpx = (px1 - px0).max(1);
        chart
            .draw_series(an.iter().map(|a| Circle::new((a.nos[0], a.nos[1]), rpx, BLUE.mix(0.25).stroke_width(1))))
            .map_err(perr(path))?;
        chart
            .draw_series(
                an.iter().map(|a| {
                    Circle::new((a.nos[0], a.nos[1]), 4, if a.rank == 1 { RED.filled() } else { BLACK.filled() })
                }),
            )
            .map_err(perr(path))?;
        let mut front: Vec<[f64; 2]> = an.iter().filter(|a| a.rank == 1).map(|a| a.nos).collect();
        front.sort_by(|a, b| a[0].total_cmp(&b[0]));
        chart
            .draw_series(LineSeries::new(front.iter().map(|p| (p[0], p[1])), RED.stroke_width(2)))
            .map_err(perr(path))?;
        if text {
            chart
                .draw_series(
                    an.iter().enumerate().map(|(i, a)| {
                        Text::new(format!("{i}"), (a.nos[0] + 0.01, a.nos[1] + 0.01), ("sans-serif", 12))
                    }),
                )
                .map_err(perr(path))?;
        }
        root.present().map_err(perr(path))?;
    }
    save_png(path, w, h, buf)
}

/// Indices of `pts` (a front) sorted by cost.
fn by_cost(pts: &[[f64; 2]], idx: &[usize]) -> Vec<usize> {
    let mut v = idx.to_vec();
    v.sort_by(|&a, &b| pts[a][0].total_cmp(&pts[b][0]).then(pts[a][1].total_cmp(&pts[b][1])));
    v
}

/// Knee of a front: the member farthest from the chord between its two extremes in
/// front-normalised units (for fronts of 1-2 members: the most accurate).
pub fn knee(pts: &[[f64; 2]], front: &[usize]) -> Option<usize> {
    let f = by_cost(pts, front);
    if f.len() <= 2 {
        return f
            .iter()
            .copied()
            .min_by(|&a, &b| pts[a][1].total_cmp(&pts[b][1]).then(pts[a][0].total_cmp(&pts[b][0])));
    }
    let (a, b) = (pts[f[0]], pts[*f.last().unwrap()]);
    let sx = (b[0] - a[0]).abs().max(1e-300);
    let sy = (a[1] - b[1]).abs().max(1e-300);
    let norm = |p: [f64; 2]| [(p[0] - a[0]) / sx, (p[1] - b[1]) / sy];
    // chord from (0,1) to (1,0): distance ~ (1 - x - y)
    f.iter().copied().max_by(|&i, &j| {
        let (pi, pj) = (norm(pts[i]), norm(pts[j]));
        (1.0 - pi[0] - pi[1]).total_cmp(&(1.0 - pj[0] - pj[1])).then(pts[j][0].total_cmp(&pts[i][0]))
    })
}

#[derive(Clone, Debug, Serialize)]
pub struct PickRow {
    pub why: String,
    pub bits: String,
    pub features: String,
    pub d: usize,
    pub cost: f64,
    pub accuracy: f64,
    pub mct_ms: f64,
    /// measured, model or none
    pub mct_src: &'static str,
    pub work: f64,
    pub cle: f64,
    pub p20: f64,
    pub auc: f64,
    pub collapsed: bool,
}

pub fn pick_row(why: &str, r: &Record, obj: &Objectives) -> PickRow {
    PickRow {
        why: why.into(),
        bits: crate::optimiser::chromosome::bits(r.set),
        features: r.set.to_string(),
        d: r.set.len(),
        cost: obj.cost(r),
        accuracy: obj.accuracy(r),
        mct_ms: r.mct_ms,
        mct_src: r.mct_src.name(),
        work: r.work,
        cle: r.cle,
        p20: r.p20,
        auc: r.auc,
        collapsed: r.collapsed,
    }
}

/// The final Pareto set (non-dominated among `all`) sorted by cost, and the picks.
pub struct FinalFront {
    pub front: Vec<Record>,
    pub picks: Vec<PickRow>,
}

pub fn final_front(
    all: &[Record],
    obj: &Objectives,
    cost_budget: Option<f64>,
    error_budget: Option<f64>,
) -> FinalFront {
    let pts: Vec<[f64; 2]> = all.iter().map(|r| obj.point(r)).collect();
    let nd = nondominated(&pts);
    let order = by_cost(&pts, &nd);
    let front: Vec<Record> = order.iter().map(|&i| all[i].clone()).collect();
    let mut picks = Vec::new();
    if let Some(k) = knee(&pts, &nd) {
        picks.push(pick_row("knee", &all[k], obj));
    }
    // the best on one axis among those within a budget on the other (ties: lower budgeted)
    let best_within = |budgeted: usize, b: f64| {
        let other = 1 - budgeted;
        (0..all.len()).filter(|&i| pts[i][budgeted] <= b).min_by(|&i, &j| {
            pts[i][other].total_cmp(&pts[j][other]).then(pts[i][budgeted].total_cmp(&pts[j][budgeted]))
        })
    };
    for (budget, axis, label, what) in
        [(cost_budget, 0, "most accurate with cost", "cost"), (error_budget, 1, "fastest with error", "error")]
    {
        let Some(b) = budget else { continue };
        match best_within(axis, b) {
            Some(i) => picks.push(pick_row(&format!("{label} <= {b}"), &all[i], obj)),
            None => eprintln!("note: no descriptor has {what} <= {b}"),
        }
    }
    FinalFront { front, picks }
}

/// Writes `front.csv`.
pub fn write_front_csv(path: &Path, front: &[Record], obj: &Objectives) -> Result<()> {
    let mut s = String::from("bits,features,d,cost,accuracy,mct_ms,work,cle,p20,auc,collapsed,mct_src\n");
    for r in front {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{}\n",
            crate::optimiser::chromosome::bits(r.set),
            features_field(r.set),
            r.set.len(),
            obj.cost(r),
            obj.accuracy(r),
            r.mct_ms,
            r.work,
            r.cle,
            r.p20,
            r.auc,
            r.collapsed as u8,
            r.mct_src.name()
        ));
    }
    std::fs::write(path, s).map_err(|e| Error::io(path, e))
}

/// Human-readable table of the front, with collapse flags.
pub fn front_table(front: &[Record], obj: &Objectives) -> String {
    let mut s = format!(
        "{:<36} {:>14} {:>14} {:>9} {:>6} {:>6}  {}\n",
        "features",
        obj.cost_label(),
        obj.accuracy_label(),
        "CLE px",
        "P@20",
        "AUC",
        "flag"
    );
    for r in front {
        s.push_str(&format!(
            "{:<36} {:>14.4} {:>14.4} {:>9.2} {:>6.3} {:>6.3}  {}\n",
            r.set.to_string(),
            obj.cost(r),
            obj.accuracy(r),
            r.cle,
            r.p20,
            r.auc,
            if r.collapsed { "COLLAPSED" } else { "" }
        ));
    }
    s
}

/// Writes `front.png`: every evaluated descriptor (grey), the front (red) and the knee.
pub fn plot_front(
    path: &Path,
    all: &[Record],
    front: &[Record],
    knee: Option<&Record>,
    obj: &Objectives,
    title: &str,
) -> Result<()> {
    let text = font_available();
    let pts: Vec<[f64; 2]> = all.iter().map(|r| obj.point(r)).filter(|p| p[0] < 1e299 && p[1] < 1e299).collect();
    if pts.is_empty() {
        return Ok(());
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for p in &pts {
        x0 = x0.min(p[0]);
        x1 = x1.max(p[0]);
        y0 = y0.min(p[1]);
        y1 = y1.max(p[1]);
    }
    let (dx, dy) = (((x1 - x0) * 0.05).max(1e-9), ((y1 - y0) * 0.05).max(1e-9));
    let (w, h) = (900u32, 650u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(perr(path))?;
        let mut b = ChartBuilder::on(&root);
        b.margin(20);
        if text {
            b.caption(title, ("sans-serif", 22)).x_label_area_size(40).y_label_area_size(60);
        }
        let mut chart = b.build_cartesian_2d((x0 - dx)..(x1 + dx), (y0 - dy)..(y1 + dy)).map_err(perr(path))?;
        if text {
            chart.configure_mesh().x_desc(obj.cost_label()).y_desc(obj.accuracy_label()).draw().map_err(perr(path))?;
        }
        chart
            .draw_series(pts.iter().map(|p| Circle::new((p[0], p[1]), 2, RGBColor(160, 160, 160).filled())))
            .map_err(perr(path))?;
        let fp: Vec<(f64, f64)> =
            front.iter().map(|r| obj.point(r)).filter(|p| p[0] < 1e299 && p[1] < 1e299).map(|p| (p[0], p[1])).collect();
        chart.draw_series(LineSeries::new(fp.iter().copied(), RED.stroke_width(2))).map_err(perr(path))?;
        chart.draw_series(fp.iter().map(|&p| Circle::new(p, 4, RED.filled()))).map_err(perr(path))?;
        if let Some(k) = knee {
            let p = obj.point(k);
            chart
                .draw_series(std::iter::once(Circle::new((p[0], p[1]), 9, BLUE.stroke_width(2))))
                .map_err(perr(path))?;
        }
        if text {
            chart
                .draw_series(front.iter().map(|r| {
                    let p = obj.point(r);
                    Text::new(
                        format!("{}{}", r.set, if r.collapsed { " (collapsed)" } else { "" }),
                        (p[0], p[1]),
                        ("sans-serif", 12),
                    )
                }))
                .map_err(perr(path))?;
        }
        root.present().map_err(perr(path))?;
    }
    save_png(path, w, h, buf)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::FeatureSet;
    use crate::optimiser::objectives::{AccuracyKind, CostMode};

    #[test]
    fn budget_picks() {
        let rec = |bits: &str, work: f64, cle: f64| Record {
            set: FeatureSet::parse(bits).unwrap(),
            mct_ms: 0.0,
            mct_src: crate::optimiser::objectives::MctSource::Measured,
            work,
            cle,
            p20: 0.0,
            auc: 0.0,
            collapsed: false,
            final_area_ratio: 1.0,
        };
        let all =
            vec![rec("R,G,B", 1.0, 30.0), rec("R,G,X", 2.0, 20.0), rec("R,G,Y", 3.0, 10.0), rec("R,B,X", 2.0, 25.0)];
        let obj = Objectives { accuracy: AccuracyKind::Cle, cost: CostMode::Counted };
        let f = final_front(&all, &obj, Some(2.5), Some(22.0));
        // cost <= 2.5: the most accurate is R,G,X (20 px); error <= 22: the fastest is R,G,X (2.0)
        assert_eq!(why_in(&f, "most accurate with cost <= 2.5").as_deref(), Some("R,G,X"));
        assert_eq!(why_in(&f, "fastest with error <= 22").as_deref(), Some("R,G,X"));
        let f = final_front(&all, &obj, Some(0.5), Some(35.0));
        assert!(why_in(&f, "most accurate").is_none());
        assert_eq!(why_in(&f, "fastest").as_deref(), Some("R,G,B"));
    }

    fn why_in(f: &FinalFront, w: &str) -> Option<String> {
        f.picks.iter().find(|p| p.why.starts_with(w)).map(|p| p.features.clone())
    }
}
