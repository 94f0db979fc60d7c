//! `covtrack eval-all SEQ...` (or `--all DIR`): the per-sequence table of
//! [`crate::evaluate`] printed, then the means per attribute (`--attributes`) and per half of
//! the fixed split (`--split`), and optionally all of it written as JSON.

use super::opts::TrackerOpts;
use crate::backend::make_engine;
use crate::error::{Error, Result};
use crate::evaluate::{dataset_folders, evaluate_all, summarise, Attributes, EvalOptions, EvalRow, Means, Split};
use crate::sequence::write_boxes;
use clap::Args;
use std::path::{Path, PathBuf};

/// The attribute table used when `--attributes` is not given (if it exists).
pub const DEFAULT_ATTRIBUTES: &str = "eval/attributes.tsv";

#[derive(Args)]
pub struct EvalAllArgs {
    /// Sequences (OTB folders with ground truth).
    #[arg(required_unless_present = "all", conflicts_with = "all")]
    pub seqs: Vec<PathBuf>,
    /// Evaluate every subfolder of DIR that holds a groundtruth_rect.txt, sorted by name.
    #[arg(long, value_name = "DIR")]
    pub all: Option<PathBuf>,
    #[command(flatten)]
    pub tracker: TrackerOpts,
    /// Runs per sequence; the fastest is reported (boxes are identical across runs).
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Use only the first N frames of each sequence.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Write the table as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write each sequence's boxes of the one-pass run (from frame 1) to DIR/SEQ.txt, one
    /// `x,y,w,h` line per frame (OTB's results layout, what `covtrack report` reads).
    /// Refused with --sre, which has no such run.
    #[arg(long, value_name = "DIR")]
    pub boxes: Option<PathBuf>,
    /// Temporal robustness (OTB's TRE): also start at K-1 later frames, evenly spaced
    /// over the first 80% of each sequence (at the first labelled frame from there,
    /// initialised with its ground truth), each run to the end; AUC and P@20 are the mean
    /// over the K runs, frames/s the pooled rate. 1: one-pass evaluation (OPE).
    #[arg(long, default_value_t = 1)]
    pub tre: usize,
    /// Spatial robustness (OTB's SRE): 12 runs from frame 1, the first box shifted by 10%
    /// of its width/height in 8 directions or scaled by 0.8, 0.9, 1.1, 1.2 about its
    /// centre (clipped to the image); scored against the unperturbed ground truth, the
    /// mean over the 12 runs reported. Exclusive with --tre.
    #[arg(long)]
    pub sre: bool,
    /// Attribute table (name, then OTB attribute codes, per line): prints the mean AUC,
    /// P@20 and Pnorm per attribute. Default: eval/attributes.tsv if it exists here.
    #[arg(long, value_name = "FILE")]
    pub attributes: Option<PathBuf>,
    /// Tuning / held-out split (lines `tuning NAMES...` and `held_out NAMES...`): prints
    /// the means of each half and their difference.
    #[arg(long, value_name = "FILE")]
    pub split: Option<PathBuf>,
}

fn print_means(label: &str, m: &Means) {
    if m.sequences == 0 {
        println!("{:<18} {:>4} {:>7} {:>7} {:>7}", label, 0, "-", "-", "-");
        return;
    }
    println!(
        "{:<18} {:>4} {:>7.3} {:>7.3} {:>7.3}",
        label, m.sequences, m.mean_success_auc, m.mean_precision_at_20, m.mean_norm_precision
    );
}

pub fn cmd_eval_all(a: &EvalAllArgs) -> Result<()> {
    let cfg = a.tracker.config()?;
    let opts = EvalOptions { tre: a.tre, sre: a.sre, repeat: a.repeat, frames: a.frames };
    opts.validate()?;
    if a.sre && a.boxes.is_some() {
        return Err(Error::input("--boxes writes the one-pass run from frame 1, which --sre does not make"));
    }
    if let Some(d) = &a.boxes {
        std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
    }
    // the tables are read first, so a bad one fails before any tracking
    let attr_path = a.attributes.clone().or_else(|| Some(PathBuf::from(DEFAULT_ATTRIBUTES)).filter(|p| p.is_file()));
    let attrs = attr_path.as_deref().map(Attributes::load).transpose()?;
    let split = a.split.as_deref().map(Split::load).transpose()?;
    let seqs = match &a.all {
        Some(dir) => dataset_folders(dir)?,
        None => a.seqs.clone(),
    };
    let mut engine = make_engine(a.tracker.backend)?;
    println!(
        "mode {:?}, features {}, backend {} ({}){}",
        cfg.mode,
        cfg.features,
        engine.backend(),
        engine.device(),
        match (a.sre, a.tre > 1) {
            (true, _) => ", SRE: 12 perturbed first boxes per sequence".to_string(),
            (_, true) => format!(", TRE {} starts per sequence", a.tre),
            _ => String::new(),
        }
    );
    println!(
        "{:<12} {:>6} {:>7} {:>7} {:>7} {:>9} {:>6} {:>5} {:>6} {:>8}",
        "sequence", "frames", "AUC", "P@20", "Pnorm", "frames/s", "lost", "recov", "conf", "cand/fr"
    );
    let mut written: Result<()> = Ok(());
    let rows = evaluate_all(&seqs, &cfg, engine.as_mut(), &opts, &mut |row: &EvalRow| {
        if let (Some(d), Some(b), true) = (&a.boxes, &row.boxes, written.is_ok()) {
            let boxes: Vec<_> = b.iter().copied().map(Some).collect();
            written = write_boxes(&d.join(format!("{}.txt", row.sequence)), &boxes);
        }
        println!(
            "{:<12} {:>6} {:>7.3} {:>7.3} {:>7.3} {:>9.1} {:>6} {:>5} {:>6.3} {:>8.0}",
            row.sequence,
            row.frames,
            row.success_auc,
            row.precision_at_20,
            row.norm_precision,
            row.fps,
            row.lost_frames,
            row.recoveries,
            row.mean_confidence,
            row.candidates_per_frame
        );
    })?;
    written?;
    let mut s = summarise(rows, &cfg, engine.as_ref());
    s.protocol = opts.protocol();
    println!(
        "{:<12} {:>6} {:>7.3} {:>7.3} {:>7.3} {:>9.1}  (means; median frames/s)",
        "MEAN", "", s.mean_success_auc, s.mean_precision_at_20, s.mean_norm_precision, s.median_fps
    );
    if let Some(at) = &attrs {
        s.attach_attributes(at);
    }
    if let Some(sp) = &split {
        s.attach_split(sp);
    }
    if let Some(r) = &s.attributes {
        println!("\nper attribute ({})", r.file.display());
        println!("{:<18} {:>4} {:>7} {:>7} {:>7}", "attribute", "seqs", "AUC", "P@20", "Pnorm");
        for m in &r.per_attribute {
            print_means(&m.attribute, &m.means);
        }
        if !r.untagged.is_empty() {
            println!("untagged: {}", r.untagged.join(", "));
        }
    }
    if let Some(r) = &s.split {
        println!("\nsplit ({})", r.file.display());
        println!("{:<18} {:>4} {:>7} {:>7} {:>7}", "half", "seqs", "AUC", "P@20", "Pnorm");
        print_means("tuning", &r.tuning);
        print_means("held_out", &r.held_out);
        match &r.difference {
            Some(d) => println!(
                "{:<18} {:>4} {:>+7.3} {:>+7.3} {:>+7.3}",
                "held_out - tuning", "", d.mean_success_auc, d.mean_precision_at_20, d.mean_norm_precision
            ),
            None => println!("held_out - tuning: needs a sequence of each half"),
        }
        if !r.not_in_split.is_empty() {
            println!("not in the split: {}", r.not_in_split.join(", "));
        }
    }
    if let Some(p) = &a.json {
        write_json(p, &s)?;
    }
    Ok(())
}

fn write_json(p: &Path, s: &crate::evaluate::EvalSummary) -> Result<()> {
    let text = serde_json::to_string_pretty(s)?;
    std::fs::write(p, text).map_err(|e| Error::io(p, e))
}
