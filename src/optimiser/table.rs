//! The objectives table: one CSV row per evaluated descriptor (`objectives.csv` of an
//! exhaustive run or shard, `cache.csv` of a checkpoint, the `--objectives-table`
//! input). Floats are written in Rust's shortest round-trip form, so a table read back
//! gives bit-identical records (`inf`/`NaN` included).

use super::objectives::{MctSource, Record};
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use std::collections::BTreeMap;
use std::path::Path;

pub const HEADER: &str = "bits,features,d,mct_ms,work,cle,p20,auc,collapsed,final_area_ratio,mct_src";
/// The header of tables written before `mct_src` (read as measured where `mct_ms` is a
/// number, else none).
pub const HEADER_V1: &str = "bits,features,d,mct_ms,work,cle,p20,auc,collapsed,final_area_ratio";

pub fn features_field(s: FeatureSet) -> String {
    s.features().iter().map(|f| f.name()).collect::<Vec<_>>().join("+")
}

pub fn to_csv(records: &[Record]) -> String {
    let mut s = String::from(HEADER);
    s.push('\n');
    for r in records {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{}\n",
            crate::optimiser::chromosome::bits(r.set),
            features_field(r.set),
            r.set.len(),
            r.mct_ms,
            r.work,
            r.cle,
            r.p20,
            r.auc,
            r.collapsed as u8,
            r.final_area_ratio,
            r.mct_src.name()
        ));
    }
    s
}

pub fn write(path: &Path, records: &[Record]) -> Result<()> {
    let tmp = path.with_extension("csv.tmp");
    std::fs::write(&tmp, to_csv(records)).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Parses a table; errors name the file and line.
pub fn parse(text: &str, path: &Path) -> Result<Vec<Record>> {
    let mut out = Vec::new();
    let mut header_seen = false;
    let mut fields = 11;
    for (i, line) in text.lines().enumerate() {
        let ln = i + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if !header_seen {
            fields = if line == HEADER { 11 } else { 10 };
            if line != HEADER && line != HEADER_V1 {
                return Err(Error::file(path, Some(ln), format!("expected the header '{HEADER}', found '{line}'")));
            }
            header_seen = true;
            continue;
        }
        let v: Vec<&str> = line.split(',').collect();
        if v.len() != fields {
            return Err(Error::file(path, Some(ln), format!("{} fields, expected {fields}", v.len())));
        }
        let set = FeatureSet::parse(v[0]).map_err(|e| Error::file(path, Some(ln), e.to_string()))?;
        let n = v[0].len();
        if n != crate::features::COLOUR_FEATURES && n != FeatureSet::catalogue_len() {
            return Err(Error::file(
                path,
                Some(ln),
                format!(
                    "'{}' is not a {}- or {}-bit descriptor",
                    v[0],
                    crate::features::COLOUR_FEATURES,
                    FeatureSet::catalogue_len()
                ),
            ));
        }
        let f = |k: usize, name: &str| -> Result<f64> {
            v[k].trim().parse::<f64>().map_err(|_| Error::file(path, Some(ln), format!("bad {name} value '{}'", v[k])))
        };
        let collapsed = match v[8].trim() {
            "0" => false,
            "1" => true,
            o => return Err(Error::file(path, Some(ln), format!("bad collapsed flag '{o}' (0 or 1)"))),
        };
        let mct_ms = f(3, "mct_ms")?;
        let mct_src = match v.get(10).map(|s| s.trim()) {
            None if mct_ms.is_nan() => MctSource::None,
            None => MctSource::Measured,
            Some("none") => MctSource::None,
            Some("measured") => MctSource::Measured,
            Some("model") => MctSource::Model,
            Some(o) => return Err(Error::file(path, Some(ln), format!("bad mct_src '{o}' (none, measured or model)"))),
        };
        out.push(Record {
            set,
            mct_ms,
            mct_src,
            work: f(4, "work")?,
            cle: f(5, "cle")?,
            p20: f(6, "p20")?,
            auc: f(7, "auc")?,
            collapsed,
            final_area_ratio: f(9, "final_area_ratio")?,
        });
    }
    if !header_seen {
        return Err(Error::file(path, None, "empty objectives table"));
    }
    Ok(out)
}

pub fn read(path: &Path) -> Result<Vec<Record>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse(&text, path)
}

/// Reads a table into a map; a descriptor listed twice is an error.
pub fn read_map(path: &Path) -> Result<BTreeMap<FeatureSet, Record>> {
    let mut m = BTreeMap::new();
    for r in read(path)? {
        let s = r.set;
        if m.insert(s, r).is_some() {
            return Err(Error::file(path, None, format!("descriptor {s} is listed twice")));
        }
    }
    Ok(m)
}
