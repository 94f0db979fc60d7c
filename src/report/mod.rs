//! `covtrack report`: one self-contained HTML page (inline SVG, no script, no network)
//! comparing trackers as the OTB papers do, and showing optimisation runs. Results come
//! from `eval-all --boxes`, `track --json` or any tracker's OTB result files
//! ([`inputs`]); every number is computed here from the boxes and the sequences' ground
//! truth with [`crate::metrics`], so the page agrees with `eval` and `eval-all`. The page
//! itself is drawn by [`page`] with the charts of [`svg`].
//!
//! Sits above evaluate (it reads its attribute table) and below cli.

pub mod inputs;
mod page;
pub mod svg;

use crate::error::{Error, Result};
use crate::evaluate::Attributes;
use crate::geometry::BBox;
use crate::metrics::{curves, evaluate, Curves, Metrics};
use crate::sequence::parse_ground_truth;
pub use inputs::{parse_input, Loaded, OptRun, TrackerResults};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What the page is made from besides the inputs.
#[derive(Clone, Debug)]
pub struct ReportOptions {
    /// the folder holding the sequences (`DIR/SEQ/groundtruth_rect.txt`)
    pub data: PathBuf,
    /// per-sequence attribute tags, for the per-attribute plots
    pub attributes: Option<Attributes>,
    pub title: String,
}

/// One tracker's scores on one sequence.
#[derive(Clone, Debug)]
pub struct SeqScore {
    pub metrics: Metrics,
    pub curves: Curves,
    pub fps: Option<f64>,
    /// frames scored (the ground truth's, or the run's first N)
    pub frames: usize,
}

/// One tracker's scores, by sequence.
#[derive(Clone, Debug)]
pub struct Scored {
    pub name: String,
    pub path: PathBuf,
    pub seqs: BTreeMap<String, SeqScore>,
}

/// Means over a set of sequences: the OTB plots' curve (the per-threshold mean of the
/// sequences' curves) and the mean AUC and P@20 (the means of the sequences' values).
#[derive(Clone, Debug, Default)]
pub struct Aggregate {
    pub sequences: usize,
    pub success: Vec<f64>,
    pub precision: Vec<f64>,
    pub auc: f64,
    pub p20: f64,
}

impl Scored {
    /// The aggregate over `names` (all of which this tracker has).
    pub fn aggregate(&self, names: &[String]) -> Aggregate {
        let rows: Vec<&SeqScore> = names.iter().filter_map(|n| self.seqs.get(n)).collect();
        let n = rows.len() as f64;
        if rows.is_empty() {
            return Aggregate::default();
        }
        let mean_curve = |f: &dyn Fn(&SeqScore) -> &Vec<f64>| -> Vec<f64> {
            let len = rows.iter().map(|r| f(r).len()).max().unwrap_or(0);
            (0..len).map(|i| rows.iter().map(|r| f(r).get(i).copied().unwrap_or(0.0)).sum::<f64>() / n).collect()
        };
        Aggregate {
            sequences: rows.len(),
            success: mean_curve(&|r| &r.curves.success),
            precision: mean_curve(&|r| &r.curves.precision),
            auc: rows.iter().map(|r| r.metrics.success_auc).sum::<f64>() / n,
            p20: rows.iter().map(|r| r.metrics.precision_at_20).sum::<f64>() / n,
        }
    }
}

/// Everything the page shows.
pub struct Report {
    pub title: String,
    pub data: PathBuf,
    pub trackers: Vec<Scored>,
    pub runs: Vec<OptRun>,
    /// the sequences every tracker has (the plots' set), sorted
    pub common: Vec<String>,
    /// every sequence any tracker has, sorted
    pub all: Vec<String>,
    pub attributes: Option<Attributes>,
}

/// Loads and scores `inputs` (name, path) against the ground truth under `opts.data`.
pub fn score(inputs: &[(String, PathBuf)], opts: &ReportOptions) -> Result<Report> {
    if inputs.is_empty() {
        return Err(Error::input("no inputs: give NAME=PATH for each result set or optimisation run"));
    }
    let mut seen = BTreeMap::new();
    for (n, p) in inputs {
        if let Some(old) = seen.insert(n.clone(), p.clone()) {
            return Err(Error::input(format!(
                "the name '{n}' is given twice ({} and {}): give NAME=PATH",
                old.display(),
                p.display()
            )));
        }
    }
    let mut gts: BTreeMap<String, Vec<Option<BBox>>> = BTreeMap::new();
    let mut trackers = Vec::new();
    let mut runs = Vec::new();
    for (name, path) in inputs {
        match inputs::load(name, path)? {
            Loaded::Optimise(r) => runs.push(r),
            Loaded::Tracker(t) => trackers.push(score_tracker(t, &opts.data, &mut gts)?),
        }
    }
    let mut all: Vec<String> = trackers.iter().flat_map(|t| t.seqs.keys().cloned()).collect();
    all.sort();
    all.dedup();
    let common = all.iter().filter(|s| trackers.iter().all(|t| t.seqs.contains_key(*s))).cloned().collect();
    Ok(Report {
        title: opts.title.clone(),
        data: opts.data.clone(),
        trackers,
        runs,
        common,
        all,
        attributes: opts.attributes.clone(),
    })
}

fn score_tracker(t: TrackerResults, data: &Path, gts: &mut BTreeMap<String, Vec<Option<BBox>>>) -> Result<Scored> {
    let mut seqs = BTreeMap::new();
    for (seq, r) in t.seqs {
        if !gts.contains_key(&seq) {
            let gp = data.join(&seq).join("groundtruth_rect.txt");
            if !gp.is_file() {
                return Err(Error::file(
                    &r.file,
                    None,
                    format!("unknown sequence '{seq}': there is no {} (set --data)", gp.display()),
                ));
            }
            gts.insert(seq.clone(), parse_ground_truth(&gp)?);
        }
        let gt = &gts[&seq];
        let frames = r.frames.unwrap_or(gt.len());
        if frames > gt.len() || r.boxes.len() != frames {
            let why = if r.frames.is_some() && frames != gt.len() {
                format!("the run covered {frames} of its {} frames", gt.len())
            } else {
                format!("{seq} has {} frames", gt.len())
            };
            return Err(Error::file(&r.file, None, format!("{} result lines, but {why}", r.boxes.len())));
        }
        let gt = &gt[..frames];
        seqs.insert(
            seq,
            SeqScore { metrics: evaluate(&r.boxes, gt), curves: curves(&r.boxes, gt), fps: r.fps, frames },
        );
    }
    Ok(Scored { name: t.name, path: t.path, seqs })
}

/// The page for `report`.
pub fn render(report: &Report) -> String {
    page::render(report)
}

/// Loads, scores and renders: the HTML text.
pub fn build(inputs: &[(String, PathBuf)], opts: &ReportOptions) -> Result<String> {
    Ok(render(&score(inputs, opts)?))
}
