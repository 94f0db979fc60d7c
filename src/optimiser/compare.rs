//! Comparison mode (`--compare K` with `--objectives-table`): NPGA, NSGA-II, PSA and
//! random search each run with `K` seeds against a precomputed table, judged by the
//! evaluations they needed to find the exact front and the hypervolume they reached.

use super::driver::{run_ga, GaOptions};
use super::indicators::{evaluations_to_find, front_hypervolume, hypervolume, nondominated, table_reference};
use super::objectives::Record;
use super::problem::TableScorer;
use super::settings::{Algorithm, Settings};
use super::summary::write_json;
use super::table;
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use serde::Serialize;
use std::path::Path;

/// One algorithm's results in comparison mode.
#[derive(Clone, Debug, Serialize)]
pub struct CompareRow {
    pub algorithm: String,
    pub seed: u64,
    pub evaluations: usize,
    pub evaluations_to_full_front: Option<usize>,
    pub front_found: usize,
    pub hypervolume: f64,
    pub hypervolume_fraction: f64,
}

/// Runs every comparison algorithm with `seeds` seeds on the table of `base`.
pub fn compare(base: &Settings, seeds: usize) -> Result<(Vec<CompareRow>, f64, [f64; 2], usize)> {
    let tpath = base.table.clone().ok_or_else(|| Error::input("--compare needs --objectives-table FILE"))?;
    let tab = table::read_map(&tpath)?;
    let all: Vec<Record> = tab.values().cloned().collect();
    let obj = base.objectives;
    let pts: Vec<[f64; 2]> = all.iter().map(|r| obj.point(r)).collect();
    let exact: Vec<FeatureSet> = nondominated(&pts).into_iter().map(|i| all[i].set).collect();
    let rp = table_reference(&all, &obj);
    let exact_hv = hypervolume(&pts, rp);
    let mut rows = Vec::new();
    for alg in [Algorithm::Npga, Algorithm::Nsga2, Algorithm::Psa, Algorithm::Random] {
        for seed in 0..seeds as u64 {
            let s = Settings { algorithm: alg, seed, ..base.clone() };
            let mut sc = TableScorer { table: tab.clone(), source: tpath.clone() };
            let out = run_ga(&s, &mut sc, GaOptions::default())?;
            let recs = out.cache.records();
            let hv = front_hypervolume(&recs, &obj, rp);
            let found = exact.iter().filter(|e| out.cache.map.contains_key(e)).count();
            rows.push(CompareRow {
                algorithm: alg.name().into(),
                seed,
                evaluations: out.cache.order.len(),
                evaluations_to_full_front: evaluations_to_find(&out.cache.order, &exact),
                front_found: found,
                hypervolume: hv,
                hypervolume_fraction: if exact_hv > 0.0 { hv / exact_hv } else { 1.0 },
            });
        }
    }
    Ok((rows, exact_hv, rp, exact.len()))
}

fn median_opt(mut v: Vec<Option<usize>>) -> Option<usize> {
    // None (never found) sorts last, as infinity
    v.sort_by_key(|x| x.unwrap_or(usize::MAX));
    v.get(v.len() / 2).copied().flatten()
}

/// Runs the comparison of `s` with `k` seeds, prints its table and writes
/// `compare.json` to `out` when given.
pub fn run_compare(s: &Settings, k: usize, out: Option<&Path>) -> Result<()> {
    let (rows, exact_hv, rp, nfront) = compare(s, k.max(1))?;
    println!("comparison on {} ({} seeds, N {}, {} generations; exact front {} members, HV {:.6e}, reference point ({}, {}))", s.table.as_ref().unwrap().display(), k, s.npga.population, s.generations, nfront, exact_hv, rp[0], rp[1]);
    println!(
        "{:<8} {:>22} {:>14} {:>12} {:>10}",
        "alg", "median evals to front", "found (all)", "median HV", "HV frac"
    );
    for alg in ["npga", "nsga2", "psa", "random"] {
        let r: Vec<&CompareRow> = rows.iter().filter(|x| x.algorithm == alg).collect();
        let med = median_opt(r.iter().map(|x| x.evaluations_to_full_front).collect());
        let mut hv: Vec<f64> = r.iter().map(|x| x.hypervolume).collect();
        hv.sort_by(f64::total_cmp);
        let full = r.iter().filter(|x| x.evaluations_to_full_front.is_some()).count();
        println!(
            "{:<8} {:>22} {:>14} {:>12.6e} {:>10.4}",
            alg,
            med.map(|m| m.to_string()).unwrap_or("not found".into()),
            format!("{full}/{}", r.len()),
            hv[hv.len() / 2],
            hv[hv.len() / 2] / exact_hv.max(1e-300)
        );
    }
    if let Some(d) = out {
        write_json(&d.join("compare.json"), &rows)?;
    }
    Ok(())
}
