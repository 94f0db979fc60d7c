//! What `covtrack report` reads, and nothing else: one tracker's result set (a folder of
//! OTB result files `SEQ.txt`, with the frames/s of an `eval-all --json` or CSRT
//! `--json` table beside them, or one `track --json` report) or an `optimize --out`
//! folder (`summary.json` and the `gen_NNN.csv` tables). Every error names the file, and
//! the line where there is one.

use crate::error::{Error, Result};
use crate::geometry::BBox;
use crate::sequence::parse_ground_truth;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One sequence's results.
#[derive(Clone, Debug)]
pub struct SeqResult {
    /// the file the boxes came from
    pub file: PathBuf,
    pub boxes: Vec<Option<BBox>>,
    /// frames the run covered, where a table or report says (`--frames N` runs)
    pub frames: Option<usize>,
    pub fps: Option<f64>,
}

/// One tracker's results, by sequence name.
#[derive(Clone, Debug)]
pub struct TrackerResults {
    pub name: String,
    pub path: PathBuf,
    pub seqs: BTreeMap<String, SeqResult>,
}

/// One descriptor of an optimisation run (a row of `summary.json`'s `front` or `picks`).
#[derive(Clone, Debug, Default)]
pub struct Descriptor {
    pub why: String,
    pub features: String,
    pub d: usize,
    pub cost: f64,
    pub accuracy: f64,
    pub mct_ms: f64,
    pub cle: f64,
    pub p20: f64,
    pub auc: f64,
    pub collapsed: bool,
}

/// One evaluated genotype of a generation (a row of `gen_NNN.csv`).
#[derive(Clone, Debug)]
pub struct GenPoint {
    pub bits: String,
    pub nos: [f64; 2],
    pub rank: usize,
    pub cost: f64,
    pub accuracy: f64,
}

/// An `optimize --out` folder.
#[derive(Clone, Debug)]
pub struct OptRun {
    pub name: String,
    pub path: PathBuf,
    pub algorithm: String,
    pub generations: usize,
    pub evaluations: usize,
    pub cost_label: String,
    pub accuracy_label: String,
    pub front: Vec<Descriptor>,
    pub picks: Vec<Descriptor>,
    /// (generation number, its population), in order
    pub gens: Vec<(usize, Vec<GenPoint>)>,
}

pub enum Loaded {
    Tracker(TrackerResults),
    Optimise(OptRun),
}

/// Splits `NAME=PATH` (or a bare `PATH`, named after its last component).
pub fn parse_input(arg: &str) -> Result<(String, PathBuf)> {
    match arg.split_once('=') {
        Some((n, p)) if !n.is_empty() && !p.is_empty() => Ok((n.to_string(), PathBuf::from(p))),
        Some(_) => Err(Error::input(format!("'{arg}': expected NAME=PATH"))),
        None => {
            let p = PathBuf::from(arg);
            let name = p
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .ok_or_else(|| Error::input(format!("'{arg}': no name in the path; give NAME=PATH")))?;
            Ok((name, p))
        }
    }
}

fn read_json(p: &Path) -> Result<Value> {
    let text = std::fs::read_to_string(p).map_err(|e| Error::io(p, e))?;
    serde_json::from_str(&text).map_err(|e| Error::file(p, Some(e.line()), format!("not valid JSON: {e}")))
}

fn num(v: &Value, key: &str) -> Option<f64> {
    v.get(key).and_then(Value::as_f64)
}

/// Loads one input: an optimisation folder, a results folder, a track report or a box file.
pub fn load(name: &str, path: &Path) -> Result<Loaded> {
    if !path.exists() {
        return Err(Error::file(path, None, format!("no such file or folder (input '{name}')")));
    }
    if path.is_dir() && path.join("summary.json").is_file() {
        return load_optimise(name, path).map(Loaded::Optimise);
    }
    let mut t = TrackerResults { name: name.into(), path: path.into(), seqs: BTreeMap::new() };
    if path.is_dir() {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(path)
            .map_err(|e| Error::io(path, e))?
            .map(|e| e.map(|e| e.path()).map_err(|e| Error::io(path, e)))
            .collect::<Result<_>>()?;
        entries.sort();
        let mut tables = Vec::new();
        for p in entries.iter().filter(|p| p.is_file()) {
            match p.extension().and_then(|e| e.to_str()) {
                Some("txt") => add_box_file(&mut t, p)?,
                Some("json") => {
                    let v = read_json(p)?;
                    if v.get("per_frame").is_some() {
                        add_track_report(&mut t, p, &v)?;
                    } else if v.get("rows").is_some() {
                        tables.push((p.clone(), v));
                    } else {
                        return Err(Error::file(
                            p,
                            None,
                            "neither a track report (per_frame) nor an eval-all or CSRT table (rows)",
                        ));
                    }
                }
                _ => {}
            }
        }
        for (p, v) in &tables {
            apply_table(&mut t, p, v)?;
        }
        if t.seqs.is_empty() {
            return Err(Error::file(
                path,
                None,
                "no results here: expected SEQ.txt box files (eval-all --boxes, csrt_baseline.py --boxes) or a track --json report",
            ));
        }
    } else if path.extension().is_some_and(|e| e == "json") {
        let v = read_json(path)?;
        if v.get("per_frame").is_some() {
            add_track_report(&mut t, path, &v)?;
        } else if v.get("rows").is_some() {
            return Err(Error::file(
                path,
                None,
                "a table without per-frame boxes: write them with `eval-all --boxes DIR` (or csrt_baseline.py --boxes DIR), put this file there and give DIR",
            ));
        } else {
            return Err(Error::file(path, None, "neither a track report (per_frame) nor a results table (rows)"));
        }
    } else {
        add_box_file(&mut t, path)?;
    }
    Ok(Loaded::Tracker(t))
}

fn add_seq(t: &mut TrackerResults, seq: String, r: SeqResult) -> Result<()> {
    if let Some(old) = t.seqs.get(&seq) {
        return Err(Error::file(
            &r.file,
            None,
            format!("results for '{seq}' given twice (also {})", old.file.display()),
        ));
    }
    t.seqs.insert(seq, r);
    Ok(())
}

fn add_box_file(t: &mut TrackerResults, p: &Path) -> Result<()> {
    let seq = p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let boxes = parse_ground_truth(p)?;
    add_seq(t, seq, SeqResult { file: p.into(), boxes, frames: None, fps: None })
}

fn add_track_report(t: &mut TrackerResults, p: &Path, v: &Value) -> Result<()> {
    let seq = v
        .get("sequence")
        .and_then(Value::as_str)
        .ok_or_else(|| Error::file(p, None, "track report without 'sequence'"))?
        .to_string();
    let frames = v
        .get("per_frame")
        .and_then(Value::as_array)
        .ok_or_else(|| Error::file(p, None, "'per_frame' is not a list"))?;
    let mut boxes = Vec::with_capacity(frames.len());
    for (i, f) in frames.iter().enumerate() {
        let b: BBox = f
            .get("bbox")
            .cloned()
            .and_then(|b| serde_json::from_value(b).ok())
            .ok_or_else(|| Error::file(p, None, format!("per_frame[{i}]: no bbox {{x, y, w, h}}")))?;
        boxes.push(Some(b));
    }
    let n = boxes.len();
    add_seq(t, seq, SeqResult { file: p.into(), boxes, frames: Some(n), fps: num(v, "fps") })
}

/// Frames/s and frame counts from an eval-all or CSRT table, for the sequences with boxes.
fn apply_table(t: &mut TrackerResults, p: &Path, v: &Value) -> Result<()> {
    let rows = v.get("rows").and_then(Value::as_array).ok_or_else(|| Error::file(p, None, "'rows' is not a list"))?;
    for (i, r) in rows.iter().enumerate() {
        let seq = r
            .get("sequence")
            .and_then(Value::as_str)
            .ok_or_else(|| Error::file(p, None, format!("rows[{i}] has no 'sequence'")))?;
        let Some(s) = t.seqs.get_mut(seq) else {
            return Err(Error::file(
                p,
                None,
                format!(
                    "rows[{i}] is '{seq}' but {} has no {seq}.txt (eval-all --boxes DIR writes them)",
                    t.path.display()
                ),
            ));
        };
        s.fps = num(r, "fps").or(s.fps);
        s.frames = r.get("frames").and_then(Value::as_u64).map(|f| f as usize).or(s.frames);
    }
    Ok(())
}

fn descriptor(p: &Path, v: &Value, what: &str) -> Result<Descriptor> {
    let f = |k: &str| num(v, k).ok_or_else(|| Error::file(p, None, format!("{what}: no number '{k}'")));
    Ok(Descriptor {
        why: v.get("why").and_then(Value::as_str).unwrap_or_default().to_string(),
        features: v.get("features").and_then(Value::as_str).unwrap_or_default().to_string(),
        d: v.get("d").and_then(Value::as_u64).unwrap_or(0) as usize,
        cost: f("cost")?,
        accuracy: f("accuracy")?,
        mct_ms: num(v, "mct_ms").unwrap_or(f64::NAN),
        cle: num(v, "cle").unwrap_or(f64::NAN),
        p20: num(v, "p20").unwrap_or(f64::NAN),
        auc: num(v, "auc").unwrap_or(f64::NAN),
        collapsed: v.get("collapsed").and_then(Value::as_bool).unwrap_or(false),
    })
}

fn load_optimise(name: &str, dir: &Path) -> Result<OptRun> {
    let sp = dir.join("summary.json");
    let v = read_json(&sp)?;
    let list = |key: &str| -> Result<Vec<Descriptor>> {
        match v.get(key).and_then(Value::as_array) {
            Some(a) => a.iter().enumerate().map(|(i, d)| descriptor(&sp, d, &format!("{key}[{i}]"))).collect(),
            None => Err(Error::file(&sp, None, format!("no '{key}' list: not an optimize summary"))),
        }
    };
    let (front, picks) = (list("front")?, list("picks")?);
    let obj = v.pointer("/settings/objectives");
    let cost_mode = obj.and_then(|o| o.get("cost")).and_then(Value::as_str).unwrap_or("measured");
    let accuracy = obj.and_then(|o| o.get("accuracy")).and_then(Value::as_str).unwrap_or("iou");
    let mut gens = Vec::new();
    let mut names: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let n = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            n.starts_with("gen_") && n.ends_with(".csv")
        })
        .collect();
    names.sort();
    for p in names {
        let stem = p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let g: usize = stem
            .trim_start_matches("gen_")
            .parse()
            .map_err(|_| Error::file(&p, None, "expected a name gen_NNN.csv"))?;
        gens.push((g, read_generation(&p)?));
    }
    Ok(OptRun {
        name: name.into(),
        path: dir.into(),
        algorithm: v.get("algorithm").and_then(Value::as_str).unwrap_or("?").to_string(),
        generations: v.get("generations").and_then(Value::as_u64).unwrap_or(0) as usize,
        evaluations: v.get("evaluations").and_then(Value::as_u64).unwrap_or(0) as usize,
        cost_label: if cost_mode == "counted" { "work units/frame" } else { "MCT, ms/frame" }.into(),
        accuracy_label: if accuracy == "cle" { "mean centre error, px" } else { "1 - success AUC" }.into(),
        front,
        picks,
        gens,
    })
}

/// A `gen_NNN.csv` table, read by its header's column names.
fn read_generation(p: &Path) -> Result<Vec<GenPoint>> {
    let text = std::fs::read_to_string(p).map_err(|e| Error::io(p, e))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |k: &str| {
        header.iter().position(|h| *h == k).ok_or_else(|| Error::file(p, Some(1), format!("no column '{k}'")))
    };
    let (bits, nc, na, rank, cost, acc) =
        (col("bits")?, col("nos_cost")?, col("nos_accuracy")?, col("rank")?, col("cost")?, col("accuracy")?);
    let mut out = Vec::new();
    for (i, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != header.len() {
            return Err(Error::file(p, Some(i + 2), format!("{} fields, the header has {}", f.len(), header.len())));
        }
        let n = |c: usize| -> Result<f64> {
            f[c].parse().map_err(|_| Error::file(p, Some(i + 2), format!("'{}': not a number ({})", f[c], header[c])))
        };
        out.push(GenPoint {
            bits: f[bits].to_string(),
            nos: [n(nc)?, n(na)?],
            rank: n(rank)? as usize,
            cost: n(cost)?,
            accuracy: n(acc)?,
        });
    }
    Ok(out)
}
