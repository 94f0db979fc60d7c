//! `covtrack report RESULTS... --out report.html`: the inputs named, the ground-truth
//! folder and attribute table found, the page built by [`crate::report`] and written.

use crate::error::{Error, Result};
use crate::evaluate::Attributes;
use crate::report::{build, parse_input, ReportOptions};
use clap::Args;
use std::path::PathBuf;

#[derive(Args)]
pub struct ReportArgs {
    /// Result sets and optimisation runs, each `NAME=PATH` (or `PATH`, named after it): a
    /// folder of OTB result files SEQ.txt (eval-all --boxes, csrt_baseline.py --boxes, any
    /// tracker's), with their --json table beside them for frames/s; a track --json
    /// report; an optimize --out folder.
    #[arg(required = true, value_name = "RESULTS")]
    pub inputs: Vec<String>,
    /// The HTML file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// The sequences' folder (DIR/SEQ/groundtruth_rect.txt). Default: $COVTRACK_DATASETS,
    /// else ../shared/datasets.
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// Attribute table for the per-attribute plots. Default: eval/attributes.tsv if it
    /// exists here.
    #[arg(long, value_name = "FILE")]
    pub attributes: Option<PathBuf>,
    /// The page's title.
    #[arg(long, default_value = "covtrack report")]
    pub title: String,
}

pub fn cmd_report(a: &ReportArgs) -> Result<()> {
    let inputs = a.inputs.iter().map(|s| parse_input(s)).collect::<Result<Vec<_>>>()?;
    let data = a
        .data
        .clone()
        .or_else(|| std::env::var_os("COVTRACK_DATASETS").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from("../shared/datasets"));
    let attr_path =
        a.attributes.clone().or_else(|| Some(PathBuf::from(super::eval::DEFAULT_ATTRIBUTES)).filter(|p| p.is_file()));
    let attributes = attr_path.as_deref().map(Attributes::load).transpose()?;
    let html = build(&inputs, &ReportOptions { data, attributes, title: a.title.clone() })?;
    std::fs::write(&a.out, html).map_err(|e| Error::io(&a.out, e))?;
    println!("wrote {}", a.out.display());
    Ok(())
}
