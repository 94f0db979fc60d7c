//! The final reports of a run: the front and picks printed and written
//! (`front.csv`, `front.png`), the picks judged on evaluation sequences, the
//! hypervolume against a table, and `summary.json`.

use super::cost_model::Calibration;
use super::indicators::{front_hypervolume, table_reference};
use super::objectives::{CostMode, Record};
use super::problem::{Scorer, StudyTiming};
use super::report;
use super::settings::{load_all, Settings};
use super::study::Study;
use super::table;
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use serde::Serialize;
use std::path::Path;
use std::path::PathBuf;

/// Which picks a run reports beside the knee, and where they are judged.
#[derive(Clone, Debug, Default)]
pub struct ReportOptions {
    /// also pick the most accurate descriptor with cost at most this, and the fastest
    /// with error at most this
    pub cost_budget: Option<f64>,
    pub error_budget: Option<f64>,
    /// evaluation sequences the picks are judged on (their first `frames` frames)
    pub eval: Vec<PathBuf>,
    pub frames: Option<usize>,
}

pub fn write_json<T: Serialize>(p: &Path, v: &T) -> Result<()> {
    let s = serde_json::to_string_pretty(v)?;
    std::fs::write(p, s).map_err(|e| Error::io(p, e))
}

#[derive(Serialize)]
pub struct Summary<'a> {
    pub algorithm: &'a str,
    pub settings: &'a Settings,
    pub mct: &'a str,
    pub generations: usize,
    pub evaluations: usize,
    /// chromosome length of the run (11 colour features, 22 with depth)
    pub genes: usize,
    /// descriptors that exist, `2^genes - 1`
    pub space: u64,
    /// share of them scored: `evaluations / space`
    pub visited: f64,
    pub stopped_by_quality: bool,
    pub front: Vec<report::PickRow>,
    pub picks: &'a [report::PickRow],
    pub hypervolume: Option<serde_json::Value>,
    pub evaluation_set: Vec<serde_json::Value>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cost_model: Option<serde_json::Value>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub timing: Option<StudyTiming>,
}

const MCT_MODEL_NOTE: &str = "MCT = calibrated cost model: a linear model (constant, per-feature costs, d^2, counted work) fitted to the MCTs measured (standalone per-frame tracking time, as under --cost measured) for the first genotypes and then one in several, predicting the others; every member of the final front is measured; summary.json's cost_model has its coefficients and errors";
const MCT_NOTE: &str = "MCT = standalone per-frame tracking time on the chosen backend: median over repeats of the mean step time at frames sampled evenly over each sequence, the tracker set on the descriptor's own previous box; measured one descriptor at a time and cached per genotype";

/// Writes the final reports and prints the front and the picks.
#[allow(clippy::too_many_arguments)]
pub fn finish(
    s: &Settings,
    all: &[Record],
    out: Option<&Path>,
    plots: bool,
    a: &ReportOptions,
    header: &str,
    cost_model: Option<&Calibration>,
    mut summary_extra: impl FnMut(&mut Summary) -> Result<()>,
) -> Result<()> {
    let obj = s.objectives;
    let ff = report::final_front(all, &obj, a.cost_budget, a.error_budget);
    println!("{header}");
    println!("Pareto front ({} of {} evaluated descriptors):", ff.front.len(), all.len());
    print!("{}", report::front_table(&ff.front, &obj));
    for p in &ff.picks {
        println!(
            "pick ({}): {}  cost {:.4}  accuracy {:.4}  CLE {:.2}  AUC {:.3}{}",
            p.why,
            p.features,
            p.cost,
            p.accuracy,
            p.cle,
            p.auc,
            if p.collapsed { "  COLLAPSED" } else { "" }
        );
    }
    if s.objectives.cost == CostMode::Measured && s.table.is_none() {
        println!("note: {MCT_NOTE}");
    }
    if let Some(c) = cost_model {
        println!("note: {MCT_MODEL_NOTE}");
        println!("note: {}; the front's MCTs are measured", c.summary_line());
    }
    let mut evals = Vec::new();
    if !a.eval.is_empty() && !ff.picks.is_empty() {
        let seqs = load_all(&a.eval, a.frames)?;
        let names: Vec<String> = seqs.iter().map(|q| q.name.clone()).collect();
        let mut st = Study::new(seqs, s.tracker.clone(), s.backend, s.objectives.cost.is_mct());
        st.mct_samples = s.mct_samples;
        st.mct_repeats = s.mct_repeats;
        let sets: Vec<FeatureSet> = ff.picks.iter().map(|p| FeatureSet::parse(&p.bits)).collect::<Result<_>>()?;
        let mut uniq = sets.clone();
        uniq.sort();
        uniq.dedup();
        let recs = st.score(&uniq, &mut |_| {})?;
        println!("evaluation set ({}):", names.join(", "));
        for p in &ff.picks {
            let r = recs.iter().find(|r| crate::optimiser::chromosome::bits(r.set) == p.bits).unwrap();
            println!(
                "  {} ({}): train accuracy {:.4} -> eval accuracy {:.4}, eval cost {:.4}, CLE {:.2}, P@20 {:.3}, AUC {:.3}{}",
                p.features,
                p.why,
                p.accuracy,
                obj.accuracy(r),
                obj.cost(r),
                r.cle,
                r.p20,
                r.auc,
                if r.collapsed { " COLLAPSED" } else { "" }
            );
            evals.push(serde_json::json!({"pick": p.why, "features": p.features, "sequences": names, "frames": a.frames, "eval": report::pick_row("eval", r, &obj)}));
        }
    }
    if let Some(dir) = out {
        report::write_front_csv(&dir.join("front.csv"), &ff.front, &obj)?;
        if plots {
            let knee = ff
                .picks
                .first()
                .and_then(|p| ff.front.iter().find(|r| crate::optimiser::chromosome::bits(r.set) == p.bits));
            report::plot_front(
                &dir.join("front.png"),
                all,
                &ff.front,
                knee,
                &obj,
                &format!("{}: Pareto front", s.algorithm.name()),
            )?;
        }
        let mut sm = Summary {
            algorithm: s.algorithm.name(),
            settings: s,
            mct: if s.objectives.cost == CostMode::Calibrated {
                MCT_MODEL_NOTE
            } else if s.objectives.cost.is_mct() {
                MCT_NOTE
            } else {
                "counted work units (candidates x d^2 + region pixels x d(d+1)/2 per frame)"
            },
            generations: 0,
            evaluations: all.len(),
            genes: super::chromosome::n_genes(),
            space: (1u64 << super::chromosome::n_genes()) - 1,
            visited: all.len() as f64 / ((1u64 << super::chromosome::n_genes()) - 1) as f64,
            stopped_by_quality: false,
            front: ff.front.iter().map(|r| report::pick_row("front", r, &obj)).collect(),
            picks: &ff.picks,
            hypervolume: None,
            evaluation_set: evals,
            cost_model: cost_model.map(|c| c.report()),
            timing: None,
        };
        summary_extra(&mut sm)?;
        write_json(&dir.join("summary.json"), &sm)?;
        println!("reports in {}", dir.display());
    }
    Ok(())
}

pub fn hv_report(s: &Settings, recs: &[Record]) -> Result<Option<serde_json::Value>> {
    let Some(t) = &s.table else { return Ok(None) };
    let all: Vec<Record> = table::read_map(t)?.into_values().collect();
    let obj = s.objectives;
    let rp = table_reference(&all, &obj);
    let exact = front_hypervolume(&all, &obj, rp);
    let got = front_hypervolume(recs, &obj, rp);
    println!(
        "hypervolume {:.6e} of the exact front's {:.6e} ({:.4}), reference point ({}, {}) = the table's worst {} and worst {}",
        got,
        exact,
        if exact > 0.0 { got / exact } else { 1.0 },
        rp[0],
        rp[1],
        obj.cost_label(),
        obj.accuracy_label()
    );
    Ok(Some(
        serde_json::json!({"found": got, "exact": exact, "fraction": if exact > 0.0 { got / exact } else { 1.0 }, "reference": rp}),
    ))
}
