//! Evaluation over many sequences (`covtrack eval-all`): each sequence tracked with the same
//! settings, one-pass (OPE), from several start frames (OTB's TRE) or from 12 perturbed first
//! boxes (OTB's SRE), summarised as one row per sequence (success AUC, precision@20,
//! normalised precision, frames/s, lost frames, confidence) and means; optionally the means
//! per OTB attribute (a table of tags per sequence, [`Attributes`]) and per half of a fixed
//! tuning / held-out split ([`Split`]). Frames are decoded in blocks between stretches of
//! tracking, so no decoder shares the cores while tracking is timed (as a tracker benchmark
//! times only the tracker).

use crate::engine::CovEngine;
use crate::error::{Error, Result};
use crate::geometry::BBox;
use crate::metrics::median;
use crate::runner::{run_sequence, RunOptions, TrackReport};
use crate::sequence::{FrameSource, Sequence};
use crate::tracker::TrackerConfig;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Start frames of `tre` runs over `n` frames with labels `gt`: 0, then evenly spaced
/// over the first 80%, each moved to the next labelled frame (duplicates dropped).
pub fn tre_starts(gt: &[Option<BBox>], tre: usize) -> Vec<usize> {
    let n = gt.len();
    let mut v: Vec<usize> = Vec::new();
    for i in 0..tre.max(1) {
        let s0 = i * (n * 8 / 10) / tre.max(1);
        if let Some(s) = (s0..n.saturating_sub(2)).find(|&s| gt[s].is_some_and(|b| b.is_valid())) {
            if !v.contains(&s) {
                v.push(s);
            }
        }
    }
    if v.is_empty() {
        v.push(0);
    }
    v
}

/// `b` clipped to a `width` x `height` image (OTB convention: pixels 1..=width, a box
/// covering `x .. x + w`).
pub fn clip_box(b: &BBox, width: u32, height: u32) -> BBox {
    let x1 = b.x.max(1.0);
    let y1 = b.y.max(1.0);
    let x2 = (b.x + b.w).min(width as f64 + 1.0);
    let y2 = (b.y + b.h).min(height as f64 + 1.0);
    BBox::new(x1, y1, x2 - x1, y2 - y1)
}

/// The 12 first boxes of OTB's spatial robustness evaluation (SRE), labelled: `b`'s centre
/// shifted by 10% of its width / height to the left, right, up, down, up-left, up-right,
/// down-left and down-right, then `b` scaled by 0.8, 0.9, 1.1 and 1.2 about its centre;
/// each clipped to the `width` x `height` image ([`clip_box`]).
pub fn sre_boxes(b: &BBox, width: u32, height: u32) -> Vec<(&'static str, BBox)> {
    let (dx, dy) = (0.1 * b.w, 0.1 * b.h);
    let shifts: [(&str, f64, f64); 8] = [
        ("left", -dx, 0.0),
        ("right", dx, 0.0),
        ("up", 0.0, -dy),
        ("down", 0.0, dy),
        ("up-left", -dx, -dy),
        ("up-right", dx, -dy),
        ("down-left", -dx, dy),
        ("down-right", dx, dy),
    ];
    let (cx, cy) = b.centre();
    let scales: [(&str, f64); 4] = [("scale 0.8", 0.8), ("scale 0.9", 0.9), ("scale 1.1", 1.1), ("scale 1.2", 1.2)];
    shifts
        .iter()
        .map(|&(l, x, y)| (l, BBox::new(b.x + x, b.y + y, b.w, b.h)))
        .chain(scales.iter().map(|&(l, s)| (l, BBox::from_centre(cx, cy, s * b.w, s * b.h))))
        .map(|(l, p)| (l, clip_box(&p, width, height)))
        .collect()
}

/// How each sequence is run.
#[derive(Clone, Debug)]
pub struct EvalOptions {
    /// start frames (OTB's TRE); 1: one pass from frame 1 (OPE)
    pub tre: usize,
    /// OTB's SRE: 12 runs from frame 1, from the perturbed first boxes of [`sre_boxes`];
    /// exclusive with `tre > 1`
    pub sre: bool,
    /// runs of each start; the fastest is kept (boxes are identical across runs)
    pub repeat: usize,
    /// only the first N frames of each sequence
    pub frames: Option<usize>,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions { tre: 1, sre: false, repeat: 1, frames: None }
    }
}

impl EvalOptions {
    /// "ope", "tre K" or "sre".
    pub fn protocol(&self) -> String {
        if self.sre {
            "sre".into()
        } else if self.tre > 1 {
            format!("tre {}", self.tre)
        } else {
            "ope".into()
        }
    }

    pub fn validate(&self) -> Result<()> {
        if self.sre && self.tre > 1 {
            return Err(Error::input(
                "--sre and --tre are exclusive: SRE runs from frame 1 only (as OTB's), TRE from the ground truth",
            ));
        }
        if self.frames == Some(0) {
            return Err(Error::input("--frames must be at least 1"));
        }
        Ok(())
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct EvalRow {
    pub sequence: String,
    pub frames: usize,
    /// tracking runs summarised (starts for TRE, 12 for SRE, 1 for OPE)
    pub runs: usize,
    pub success_auc: f64,
    pub precision_at_20: f64,
    /// TrackingNet's normalised precision AUC (see `metrics::norm_centre_error`)
    pub norm_precision: f64,
    pub fps: f64,
    pub lost_frames: usize,
    pub recoveries: usize,
    pub mean_confidence: f64,
    pub candidates_per_frame: f64,
    /// the boxes of the run from frame 1 with the ground truth's box (the one-pass run;
    /// `None` under SRE, or when frame 1 is unlabelled), for `eval-all --boxes`
    #[serde(skip)]
    pub boxes: Option<Vec<BBox>>,
}

/// Means over some of the rows.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Means {
    pub sequences: usize,
    pub mean_success_auc: f64,
    pub mean_precision_at_20: f64,
    pub mean_norm_precision: f64,
}

impl Means {
    /// Means of `rows` (all 0 for none).
    pub fn of<'a>(rows: impl IntoIterator<Item = &'a EvalRow>) -> Means {
        let mut m = Means::default();
        for r in rows {
            m.sequences += 1;
            m.mean_success_auc += r.success_auc;
            m.mean_precision_at_20 += r.precision_at_20;
            m.mean_norm_precision += r.norm_precision;
        }
        if m.sequences > 0 {
            let n = m.sequences as f64;
            m.mean_success_auc /= n;
            m.mean_precision_at_20 /= n;
            m.mean_norm_precision /= n;
        }
        m
    }
}

/// The means over the sequences tagged with one attribute.
#[derive(Clone, Debug, Serialize)]
pub struct AttributeMean {
    pub attribute: String,
    #[serde(flatten)]
    pub means: Means,
    pub names: Vec<String>,
}

#[derive(Clone, Debug, Serialize)]
pub struct AttributeReport {
    pub file: PathBuf,
    /// in the order of [`ATTRIBUTE_CODES`]; attributes no evaluated sequence has left out
    pub per_attribute: Vec<AttributeMean>,
    /// evaluated sequences the table does not list
    pub untagged: Vec<String>,
}

#[derive(Clone, Debug, Serialize)]
pub struct SplitReport {
    pub file: PathBuf,
    pub tuning: Means,
    pub tuning_names: Vec<String>,
    pub held_out: Means,
    pub held_out_names: Vec<String>,
    /// held-out minus tuning means (`None` unless both halves have a sequence)
    pub difference: Option<Means>,
    /// evaluated sequences in neither half
    pub not_in_split: Vec<String>,
}

#[derive(Clone, Debug, Serialize)]
pub struct EvalSummary {
    pub mode: String,
    pub backend: String,
    pub device: String,
    /// "ope", "tre K" or "sre"
    pub protocol: String,
    pub rows: Vec<EvalRow>,
    pub mean_success_auc: f64,
    pub mean_precision_at_20: f64,
    pub mean_norm_precision: f64,
    pub median_fps: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub attributes: Option<AttributeReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub split: Option<SplitReport>,
}

/// Tracks the sequence at `path` from `tre` start frames (1: one pass), each run `repeat`
/// times (the fastest kept; boxes are identical across runs), and summarises the runs.
pub fn evaluate_sequence(
    path: &Path,
    cfg: &TrackerConfig,
    engine: &mut dyn CovEngine,
    tre: usize,
    repeat: usize,
) -> Result<EvalRow> {
    evaluate_sequence_with(path, cfg, engine, &EvalOptions { tre, repeat, ..Default::default() })
}

/// Width and height of the sequence's frames (the first image decoded, for folders).
fn frame_size(seq: &Sequence) -> Result<(u32, u32)> {
    match &seq.source {
        FrameSource::Video { width, height, .. } => Ok((*width, *height)),
        FrameSource::Images(_) | FrameSource::Rgbd { .. } => seq.frame(0).map(|f| (f.width, f.height)),
    }
}

/// Tracks the sequence at `path` as `opts` says (OPE, TRE or SRE) and summarises the runs:
/// AUC, P@20 and normalised precision are the means over the runs, frames/s the pooled
/// rate, lost frames and recoveries the totals.
pub fn evaluate_sequence_with(
    path: &Path,
    cfg: &TrackerConfig,
    engine: &mut dyn CovEngine,
    opts: &EvalOptions,
) -> Result<EvalRow> {
    opts.validate()?;
    let p = path;
    let mut seq = Sequence::open(p)?;
    if seq.ground_truth.is_none() {
        return Err(Error::input(format!(
            "{}: no ground truth (groundtruth_rect.txt) to evaluate against",
            p.display()
        )));
    }
    if opts.frames.is_some() {
        seq.truncate(0, opts.frames);
    }
    // (start frame, initial box: None = the ground truth's)
    let plan: Vec<(usize, Option<BBox>)> = if opts.sre {
        let first = seq
            .initial_box()
            .filter(|b| b.is_valid())
            .ok_or_else(|| Error::input(format!("{}: SRE needs a labelled first frame", p.display())))?;
        let (w, h) = frame_size(&seq)?;
        sre_boxes(&first, w, h).into_iter().map(|(_, b)| (0, Some(b))).collect()
    } else {
        tre_starts(seq.ground_truth.as_deref().unwrap_or(&[]), opts.tre).into_iter().map(|s| (s, None)).collect()
    };
    let mut runs: Vec<TrackReport> = Vec::new();
    for &(start, init) in &plan {
        let mut sub = seq.clone();
        sub.truncate(start, None);
        let mut best: Option<TrackReport> = None;
        for _ in 0..opts.repeat.max(1) {
            let r = run_sequence(&sub, cfg, &mut *engine, RunOptions { preload: true, init, ..Default::default() })?;
            if let Some(e) = &r.error {
                return Err(Error::Tracking(format!("{} (from frame {}): {e}", p.display(), start + 1)));
            }
            if best.as_ref().is_none_or(|b| r.fps > b.fps) {
                best = Some(r);
            }
        }
        runs.extend(best);
    }
    let k = runs.len() as f64;
    let mean = |f: &dyn Fn(&TrackReport) -> f64| runs.iter().map(f).sum::<f64>() / k;
    let frames: usize = runs.iter().map(|r| r.frames).sum();
    let secs: f64 = runs.iter().map(|r| r.frames as f64 / r.fps.max(1e-12)).sum();
    let cand = runs.iter().flat_map(|r| r.per_frame.iter().skip(1)).map(|f| f.candidates as f64).sum::<f64>()
        / (frames as f64 - k).max(1.0);
    let r0 = &runs[0];
    let boxes = (plan[0] == (0, None)).then(|| r0.per_frame.iter().map(|f| f.bbox).collect());
    let row = EvalRow {
        sequence: r0.sequence.clone(),
        frames: r0.frames,
        runs: runs.len(),
        success_auc: mean(&|r| r.metrics.as_ref().map_or(0.0, |m| m.success_auc)),
        precision_at_20: mean(&|r| r.metrics.as_ref().map_or(0.0, |m| m.precision_at_20)),
        norm_precision: mean(&|r| r.metrics.as_ref().map_or(0.0, |m| m.norm_precision_auc)),
        fps: frames as f64 / secs.max(1e-12),
        lost_frames: runs.iter().map(|r| r.lost_frames).sum(),
        recoveries: runs.iter().map(|r| r.recoveries).sum(),
        mean_confidence: mean(&|r| r.mean_confidence),
        candidates_per_frame: cand,
        boxes,
    };
    Ok(row)
}

/// Evaluates every sequence of `paths` in turn ([`evaluate_sequence_with`]), calling
/// `on_row` with each row as it is done.
pub fn evaluate_all(
    paths: &[PathBuf],
    cfg: &TrackerConfig,
    engine: &mut dyn CovEngine,
    opts: &EvalOptions,
    on_row: &mut dyn FnMut(&EvalRow),
) -> Result<Vec<EvalRow>> {
    opts.validate()?;
    let mut rows = Vec::new();
    for p in paths {
        let row = evaluate_sequence_with(p, cfg, &mut *engine, opts)?;
        on_row(&row);
        rows.push(row);
    }
    Ok(rows)
}

/// The subfolders of `dir` holding a `groundtruth_rect.txt`, sorted by name.
pub fn dataset_folders(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        if p.is_dir() && p.join("groundtruth_rect.txt").is_file() {
            v.push(p);
        }
    }
    v.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
    if v.is_empty() {
        return Err(Error::input(format!("{}: no subfolder holds a groundtruth_rect.txt", dir.display())));
    }
    Ok(v)
}

/// The summary of `rows`: mean AUC, P@20 and normalised precision, median frames/s (the
/// protocol "ope"; set it, and attach attributes or a split, afterwards).
pub fn summarise(rows: Vec<EvalRow>, cfg: &TrackerConfig, engine: &dyn CovEngine) -> EvalSummary {
    let m = Means::of(&rows);
    EvalSummary {
        mode: format!("{:?}", cfg.mode).to_lowercase(),
        backend: engine.backend().to_string(),
        device: engine.device(),
        protocol: "ope".into(),
        mean_success_auc: m.mean_success_auc,
        mean_precision_at_20: m.mean_precision_at_20,
        mean_norm_precision: m.mean_norm_precision,
        median_fps: median(&rows.iter().map(|r| r.fps).collect::<Vec<_>>()),
        rows,
        attributes: None,
        split: None,
    }
}

impl EvalSummary {
    /// Adds the means per attribute of `attrs` over this summary's rows.
    pub fn attach_attributes(&mut self, attrs: &Attributes) {
        self.attributes = Some(attribute_means(&self.rows, attrs));
    }
    /// Adds the means of each half of `split` over this summary's rows.
    pub fn attach_split(&mut self, split: &Split) {
        self.split = Some(split_means(&self.rows, split));
    }
}

/// The attribute codes of OTB-2015 (and CM, camera motion, as UAV123 and DTB70 tag it).
pub const ATTRIBUTE_CODES: [(&str, &str); 12] = [
    ("IV", "illumination variation"),
    ("SV", "scale variation"),
    ("OCC", "occlusion"),
    ("DEF", "deformation"),
    ("MB", "motion blur"),
    ("FM", "fast motion"),
    ("IPR", "in-plane rotation"),
    ("OPR", "out-of-plane rotation"),
    ("OV", "out of view"),
    ("LR", "low resolution"),
    ("BC", "background clutter"),
    ("CM", "camera motion"),
];

/// A table of attribute codes per sequence: one line per sequence, its name then its codes
/// (whitespace separated, from [`ATTRIBUTE_CODES`]); blank lines and lines starting with
/// `#` ignored.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Attributes {
    pub file: PathBuf,
    pub tags: BTreeMap<String, Vec<String>>,
}

impl Attributes {
    pub fn load(path: &Path) -> Result<Attributes> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Attributes::parse(&text, path)
    }

    /// Parses the table's `text`; errors name `path` and the line.
    pub fn parse(text: &str, path: &Path) -> Result<Attributes> {
        let mut tags = BTreeMap::new();
        let mut line_of: BTreeMap<String, usize> = BTreeMap::new();
        for (i, line) in text.lines().enumerate() {
            let ln = i + 1;
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let mut it = line.split_whitespace();
            let name = it.next().unwrap_or_default().to_string();
            let codes: Vec<String> = it.map(str::to_string).collect();
            if codes.is_empty() {
                return Err(Error::file(path, Some(ln), format!("'{name}': no attribute codes after the name")));
            }
            for c in &codes {
                if !ATTRIBUTE_CODES.iter().any(|(k, _)| k == c) {
                    let known: Vec<&str> = ATTRIBUTE_CODES.iter().map(|(k, _)| *k).collect();
                    return Err(Error::file(
                        path,
                        Some(ln),
                        format!("'{name}': unknown attribute code '{c}' (known: {})", known.join(" ")),
                    ));
                }
            }
            if let Some(first) = line_of.insert(name.clone(), ln) {
                return Err(Error::file(path, Some(ln), format!("'{name}' listed again (first on line {first})")));
            }
            tags.insert(name, codes);
        }
        Ok(Attributes { file: path.to_path_buf(), tags })
    }
}

/// Means per attribute of the `rows` tagged with it, and the rows' sequences the table
/// lacks.
pub fn attribute_means(rows: &[EvalRow], attrs: &Attributes) -> AttributeReport {
    let per_attribute = ATTRIBUTE_CODES
        .iter()
        .filter_map(|(code, _)| {
            let with: Vec<&EvalRow> = rows
                .iter()
                .filter(|r| attrs.tags.get(&r.sequence).is_some_and(|t| t.iter().any(|c| c == code)))
                .collect();
            (!with.is_empty()).then(|| AttributeMean {
                attribute: code.to_string(),
                means: Means::of(with.iter().copied()),
                names: with.iter().map(|r| r.sequence.clone()).collect(),
            })
        })
        .collect();
    let untagged = rows.iter().filter(|r| !attrs.tags.contains_key(&r.sequence)).map(|r| r.sequence.clone()).collect();
    AttributeReport { file: attrs.file.clone(), per_attribute, untagged }
}

/// A fixed split of the sequences into a tuning half and a held-out half: two lines,
/// `tuning` and `held_out`, each followed by sequence names (whitespace separated); blank
/// lines and lines starting with `#` ignored.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Split {
    pub file: PathBuf,
    pub tuning: Vec<String>,
    pub held_out: Vec<String>,
}

impl Split {
    pub fn load(path: &Path) -> Result<Split> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Split::parse(&text, path)
    }

    /// Parses the split's `text`; errors name `path` and the line.
    pub fn parse(text: &str, path: &Path) -> Result<Split> {
        let mut halves: [Option<Vec<String>>; 2] = [None, None];
        let mut seen: BTreeMap<String, usize> = BTreeMap::new();
        for (i, line) in text.lines().enumerate() {
            let ln = i + 1;
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let mut it = line.split_whitespace();
            let key = it.next().unwrap_or_default();
            let k = match key {
                "tuning" => 0,
                "held_out" => 1,
                _ => {
                    return Err(Error::file(path, Some(ln), format!("'{key}': expected 'tuning' or 'held_out'")));
                }
            };
            if halves[k].is_some() {
                return Err(Error::file(path, Some(ln), format!("'{key}' given twice")));
            }
            let names: Vec<String> = it.map(str::to_string).collect();
            if names.is_empty() {
                return Err(Error::file(path, Some(ln), format!("'{key}': no sequence names")));
            }
            for n in &names {
                if let Some(first) = seen.insert(n.clone(), ln) {
                    return Err(Error::file(path, Some(ln), format!("'{n}' is already in the split (line {first})")));
                }
            }
            halves[k] = Some(names);
        }
        let [tuning, held_out] = halves;
        match (tuning, held_out) {
            (Some(tuning), Some(held_out)) => Ok(Split { file: path.to_path_buf(), tuning, held_out }),
            (t, _) => {
                Err(Error::file(path, None, format!("no '{}' line", if t.is_none() { "tuning" } else { "held_out" })))
            }
        }
    }
}

/// Means of each half of `split` over the `rows` in it, and their difference.
pub fn split_means(rows: &[EvalRow], split: &Split) -> SplitReport {
    let half = |names: &[String]| -> Vec<&EvalRow> { rows.iter().filter(|r| names.contains(&r.sequence)).collect() };
    let (t, h) = (half(&split.tuning), half(&split.held_out));
    let (tm, hm) = (Means::of(t.iter().copied()), Means::of(h.iter().copied()));
    let difference = (tm.sequences > 0 && hm.sequences > 0).then_some(Means {
        sequences: 0,
        mean_success_auc: hm.mean_success_auc - tm.mean_success_auc,
        mean_precision_at_20: hm.mean_precision_at_20 - tm.mean_precision_at_20,
        mean_norm_precision: hm.mean_norm_precision - tm.mean_norm_precision,
    });
    SplitReport {
        file: split.file.clone(),
        tuning_names: t.iter().map(|r| r.sequence.clone()).collect(),
        held_out_names: h.iter().map(|r| r.sequence.clone()).collect(),
        tuning: tm,
        held_out: hm,
        difference,
        not_in_split: rows
            .iter()
            .filter(|r| !split.tuning.contains(&r.sequence) && !split.held_out.contains(&r.sequence))
            .map(|r| r.sequence.clone())
            .collect(),
    }
}
