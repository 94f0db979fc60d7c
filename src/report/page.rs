//! The report's HTML: the OTB success and precision plots, per-attribute success plots,
//! speed, the per-sequence table and the optimisation runs, in one page with its style
//! inline. Deterministic: the same inputs give the same bytes (no dates, sorted names).

use super::inputs::OptRun;
use super::svg::{esc, style, Axis, Corner, Plot};
use super::{Aggregate, Report, Scored};
use crate::evaluate::ATTRIBUTE_CODES;
use crate::metrics::{median, precision_thresholds, success_thresholds};
use std::fmt::Write;

const CSS: &str = "body{font-family:sans-serif;margin:24px;color:#222;max-width:1360px}\
h1{font-size:22px}h2{font-size:18px;margin-top:28px;border-bottom:1px solid #ccc}\
h3{font-size:15px}.row{display:flex;flex-wrap:wrap;gap:12px}\
table{border-collapse:collapse;font-size:13px;margin:8px 0}\
td,th{border:1px solid #ccc;padding:2px 7px;text-align:right}\
th{background:#f2f2f2}td.l,th.l{text-align:left}.note{color:#555;font-size:13px}";

fn f3(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.3}")
    } else {
        "-".into()
    }
}

fn f1(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.1}")
    } else {
        "-".into()
    }
}

/// Trackers' indices sorted by `key` descending (ties by input order).
fn sorted_by(aggs: &[Aggregate], key: fn(&Aggregate) -> f64) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..aggs.len()).collect();
    idx.sort_by(|&a, &b| key(&aggs[b]).total_cmp(&key(&aggs[a])).then(a.cmp(&b)));
    idx
}

/// The success plot of `trackers` over `names`, legend `NAME [AUC]` sorted by AUC.
fn success_plot(trackers: &[Scored], names: &[String], title: &str, w: u32, h: u32) -> String {
    let aggs: Vec<Aggregate> = trackers.iter().map(|t| t.aggregate(names)).collect();
    let mut p = Plot::new(
        w,
        h,
        title,
        Axis::stepped(0.0, 1.0, 0.1, "overlap threshold"),
        Axis::stepped(0.0, 1.0, 0.1, "success rate"),
    );
    p.legend_at(Corner::BottomLeft);
    let ths = success_thresholds();
    for i in sorted_by(&aggs, |a| a.auc) {
        let (c, d) = style(i);
        let pts: Vec<(f64, f64)> = ths.iter().copied().zip(aggs[i].success.iter().copied()).collect();
        p.line(&pts, c, 2.0, d);
        p.legend(&format!("{} [{:.3}]", trackers[i].name, aggs[i].auc), c, d);
    }
    p.finish()
}

/// The precision plot, legend `NAME [P@20]` sorted by P@20.
fn precision_plot(trackers: &[Scored], names: &[String], title: &str, w: u32, h: u32) -> String {
    let aggs: Vec<Aggregate> = trackers.iter().map(|t| t.aggregate(names)).collect();
    let mut p = Plot::new(
        w,
        h,
        title,
        Axis::stepped(0.0, 50.0, 5.0, "location error threshold (px)"),
        Axis::stepped(0.0, 1.0, 0.1, "precision"),
    );
    p.legend_at(Corner::BottomRight);
    let ths = precision_thresholds();
    for i in sorted_by(&aggs, |a| a.p20) {
        let (c, d) = style(i);
        let pts: Vec<(f64, f64)> = ths.iter().copied().zip(aggs[i].precision.iter().copied()).collect();
        p.line(&pts, c, 2.0, d);
        p.legend(&format!("{} [{:.3}]", trackers[i].name, aggs[i].p20), c, d);
    }
    p.finish()
}

fn median_fps(t: &Scored, names: &[String]) -> Option<f64> {
    let v: Vec<f64> = names.iter().filter_map(|n| t.seqs.get(n).and_then(|s| s.fps)).collect();
    (!v.is_empty()).then(|| median(&v))
}

fn speed_section(out: &mut String, r: &Report) {
    let meds: Vec<Option<f64>> = r.trackers.iter().map(|t| median_fps(t, &r.common)).collect();
    out.push_str("<h2>Speed</h2>\n");
    if meds.iter().all(Option::is_none) {
        out.push_str("<p class=\"note\">No input gives frames/s (box files alone carry none; put the eval-all or CSRT --json table beside them).</p>\n");
        return;
    }
    let names: Vec<String> = r.trackers.iter().map(|t| t.name.clone()).collect();
    let n = names.len();
    let h = (70 + 34 * n) as u32;
    let max = meds.iter().flatten().copied().fold(0.0, f64::max);
    let mut x =
        Axis::covering([0.0, max * 1.15], "median frames/s over the sequences (tracking only, decode excluded)");
    x.min = 0.0;
    let y = Axis { min: -0.6, max: n as f64 - 0.4, ticks: (0..n).map(|i| i as f64).collect(), label: String::new() };
    let mut p = Plot::new(760, h, "Speed", x, y);
    p.margin_left(16.0 + 7.0 * names.iter().map(|n| n.chars().count()).max().unwrap_or(4) as f64);
    for (i, m) in meds.iter().enumerate() {
        if let Some(m) = m {
            p.hbar(*m, i as f64, 18.0, style(i).0, &format!("{m:.1}"));
        }
    }
    out.push_str(&p.finish_with_names(&names));
    let _ = writeln!(
        out,
        "<p class=\"note\">Median over the {} sequences of the plots; per sequence in the table below. Speeds from different machines do not compare.</p>",
        r.common.len()
    );
}

fn table_section(out: &mut String, r: &Report) {
    out.push_str(
        "<h2>Per sequence</h2>\n<table>\n<tr><th class=\"l\" rowspan=\"2\">sequence</th><th rowspan=\"2\">frames</th>",
    );
    for t in &r.trackers {
        let _ = write!(out, "<th colspan=\"3\">{}</th>", esc(&t.name));
    }
    out.push_str("</tr>\n<tr>");
    for _ in &r.trackers {
        out.push_str("<th>AUC</th><th>P@20</th><th>fps</th>");
    }
    out.push_str("</tr>\n");
    type Get = fn(&super::SeqScore) -> Option<f64>;
    type Fmt = fn(f64) -> String;
    let cols: [(Get, Fmt); 3] =
        [(|s| Some(s.metrics.success_auc), f3), (|s| Some(s.metrics.precision_at_20), f3), (|s| s.fps, f1)];
    for seq in &r.all {
        let frames = r.trackers.iter().find_map(|t| t.seqs.get(seq).map(|s| s.frames)).unwrap_or(0);
        let _ = write!(out, "<tr><td class=\"l\">{}</td><td>{frames}</td>", esc(seq));
        let best: Vec<f64> = cols
            .iter()
            .map(|(g, _)| {
                r.trackers.iter().filter_map(|t| t.seqs.get(seq).and_then(g)).fold(f64::NEG_INFINITY, f64::max)
            })
            .collect();
        for t in &r.trackers {
            for (k, (g, fmt)) in cols.iter().enumerate() {
                match t.seqs.get(seq).and_then(g) {
                    Some(v) if r.trackers.len() > 1 && v == best[k] => {
                        let _ = write!(out, "<td><b>{}</b></td>", fmt(v));
                    }
                    Some(v) => {
                        let _ = write!(out, "<td>{}</td>", fmt(v));
                    }
                    None => out.push_str("<td>-</td>"),
                }
            }
        }
        out.push_str("</tr>\n");
    }
    // means over the common set
    let _ = write!(out, "<tr><th class=\"l\">mean ({} common)</th><th></th>", r.common.len());
    for t in &r.trackers {
        let a = t.aggregate(&r.common);
        let fps = median_fps(t, &r.common).map_or("-".into(), f1);
        let _ = write!(out, "<th>{}</th><th>{}</th><th>{fps}</th>", f3(a.auc), f3(a.p20));
    }
    out.push_str("</tr>\n</table>\n<p class=\"note\">AUC: success AUC (IoU thresholds 0, 0.05, ..., 1); P@20: precision at 20 px; fps: the run's frames/s (the means row: the median). Best of a row in bold.</p>\n");
}

fn attribute_section(out: &mut String, r: &Report) {
    let Some(attrs) = &r.attributes else { return };
    let mut plots = Vec::new();
    for (code, what) in ATTRIBUTE_CODES {
        let names: Vec<String> = r
            .common
            .iter()
            .filter(|s| attrs.tags.get(*s).is_some_and(|t| t.iter().any(|c| c == code)))
            .cloned()
            .collect();
        if names.is_empty() {
            continue;
        }
        let title = format!("{code}: {what} ({})", names.len());
        plots.push(success_plot(&r.trackers, &names, &title, 440, 330));
    }
    if plots.is_empty() {
        return;
    }
    let _ = writeln!(
        out,
        "<h2>Per attribute</h2>\n<p class=\"note\">Success plots over the sequences tagged with each attribute in {} (their count in brackets).</p>\n<div class=\"row\">",
        esc(&attrs.file.display().to_string())
    );
    for p in plots {
        out.push_str(&p);
    }
    out.push_str("</div>\n");
}

fn descriptor_table(out: &mut String, run: &OptRun, rows: &[super::inputs::Descriptor], why: bool) {
    out.push_str("<table>\n<tr>");
    if why {
        out.push_str("<th class=\"l\">pick</th>");
    }
    let _ = writeln!(
        out,
        "<th class=\"l\">features</th><th>d</th><th>MCT ms</th><th>{}</th><th>CLE px</th><th>P@20</th><th>AUC</th><th class=\"l\">flag</th></tr>",
        esc(&run.accuracy_label)
    );
    for d in rows {
        out.push_str("<tr>");
        if why {
            let _ = write!(out, "<td class=\"l\">{}</td>", esc(&d.why));
        }
        let _ = writeln!(
            out,
            "<td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"l\">{}</td></tr>",
            esc(&d.features),
            d.d,
            if d.mct_ms.is_finite() { format!("{:.3}", d.mct_ms) } else { "-".into() },
            f3(d.accuracy),
            f1(d.cle),
            f3(d.p20),
            f3(d.auc),
            if d.collapsed { "collapsed" } else { "" }
        );
    }
    out.push_str("</table>\n");
}

fn run_section(out: &mut String, run: &OptRun) {
    let _ = writeln!(
        out,
        "<h2>Optimisation: {}</h2>\n<p class=\"note\">{} (summary.json, gen_NNN.csv): {}, {} generations, {} evaluations.</p>",
        esc(&run.name),
        esc(&run.path.display().to_string()),
        esc(&run.algorithm),
        run.generations,
        run.evaluations
    );
    // the front in real units: MCT (ms) when every front member has one, else the cost
    let use_mct = !run.front.is_empty() && run.front.iter().all(|d| d.mct_ms.is_finite() && d.mct_ms > 0.0);
    let xf = |d: &super::inputs::Descriptor| if use_mct { d.mct_ms } else { d.cost };
    let xlabel = if use_mct { "MCT, ms/frame" } else { run.cost_label.as_str() };
    // every genotype evaluated (from the generations), once each
    let mut seen = std::collections::BTreeMap::new();
    for (_, pop) in &run.gens {
        for g in pop {
            seen.entry(g.bits.clone()).or_insert((g.cost, g.accuracy));
        }
    }
    // the generations' cost column is MCT only when the run's cost is a time
    let gen_in_units = use_mct == (run.cost_label != "work units/frame");
    let mut xs: Vec<f64> = run.front.iter().map(xf).collect();
    let mut ys: Vec<f64> = run.front.iter().map(|d| d.accuracy).collect();
    if gen_in_units {
        xs.extend(seen.values().map(|v| v.0));
        ys.extend(seen.values().map(|v| v.1));
    }
    let mut p =
        Plot::new(640, 420, "Front (real units)", Axis::covering(xs, xlabel), Axis::covering(ys, &run.accuracy_label));
    if gen_in_units {
        for (bits, (c, a)) in &seen {
            p.dot(*c, *a, 2.5, "#b0b0b0", Some(bits));
        }
    }
    let pts: Vec<(f64, f64)> = run.front.iter().map(|d| (xf(d), d.accuracy)).collect();
    p.line(&pts, "#d62728", 1.5, "");
    for d in &run.front {
        p.dot(xf(d), d.accuracy, 4.0, "#d62728", Some(&d.features));
    }
    for d in &run.picks {
        p.mark(xf(d), d.accuracy, "#1f77b4", &d.why);
    }
    p.legend("front", "#d62728", "");
    if gen_in_units {
        p.legend("evaluated", "#b0b0b0", "");
    }
    p.legend("picks", "#1f77b4", "");
    out.push_str("<div class=\"row\">\n");
    out.push_str(&p.finish());
    out.push_str("</div>\n<h3>Picks</h3>\n");
    descriptor_table(out, run, &run.picks, true);
    out.push_str("<h3>Front</h3>\n");
    descriptor_table(out, run, &run.front, false);
    // NOS per generation: up to eight, evenly spaced, first and last included
    if !run.gens.is_empty() {
        let n = run.gens.len();
        let k = n.min(8);
        let mut idx: Vec<usize> = (0..k).map(|i| if k == 1 { 0 } else { i * (n - 1) / (k - 1) }).collect();
        idx.dedup();
        let _ = writeln!(
            out,
            "<h3>Normalised objective space per generation</h3>\n<p class=\"note\">{} of {} generations; rank 1 in red.</p>\n<div class=\"row\">",
            idx.len(),
            n
        );
        let all = run.gens.iter().flat_map(|(_, p)| p.iter());
        let (xa, ya) = (
            Axis::covering(all.clone().map(|g| g.nos[0]), "normalised cost"),
            Axis::covering(all.map(|g| g.nos[1]), "normalised error"),
        );
        for i in idx {
            let (g, pop) = &run.gens[i];
            let mut p = Plot::new(320, 280, &format!("generation {g}"), xa.clone(), ya.clone());
            for pt in pop {
                let c = if pt.rank == 1 { "#d62728" } else { "#7f7f7f" };
                p.dot(pt.nos[0], pt.nos[1], 3.0, c, None);
            }
            out.push_str(&p.finish());
        }
        out.push_str("</div>\n");
    }
}

pub fn render(r: &Report) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n<style>{CSS}</style>\n</head>\n<body>\n<h1>{}</h1>",
        esc(&r.title),
        esc(&r.title)
    );
    out.push_str("<table>\n<tr><th class=\"l\">input</th><th class=\"l\">path</th><th>sequences</th></tr>\n");
    for t in &r.trackers {
        let _ = writeln!(
            out,
            "<tr><td class=\"l\">{}</td><td class=\"l\">{}</td><td>{}</td></tr>",
            esc(&t.name),
            esc(&t.path.display().to_string()),
            t.seqs.len()
        );
    }
    for run in &r.runs {
        let _ = writeln!(
            out,
            "<tr><td class=\"l\">{}</td><td class=\"l\">{}</td><td>optimisation run</td></tr>",
            esc(&run.name),
            esc(&run.path.display().to_string())
        );
    }
    out.push_str("</table>\n");
    if !r.trackers.is_empty() {
        let missing = r.all.len() - r.common.len();
        let _ = writeln!(
            out,
            "<p class=\"note\">Ground truth from {}. Plots over the {} sequences every tracker has{}; one-pass evaluation, metrics as covtrack eval computes them.</p>",
            esc(&r.data.display().to_string()),
            r.common.len(),
            if missing > 0 { format!(" ({missing} more in the table)") } else { String::new() }
        );
        let title = format!("Success plot ({} sequences)", r.common.len());
        out.push_str("<h2>Success and precision</h2>\n<div class=\"row\">\n");
        out.push_str(&success_plot(&r.trackers, &r.common, &title, 560, 420));
        let title = format!("Precision plot ({} sequences)", r.common.len());
        out.push_str(&precision_plot(&r.trackers, &r.common, &title, 560, 420));
        out.push_str("</div>\n");
        attribute_section(&mut out, r);
        speed_section(&mut out, r);
        table_section(&mut out, r);
    }
    for run in &r.runs {
        run_section(&mut out, run);
    }
    out.push_str("</body>\n</html>\n");
    out
}
