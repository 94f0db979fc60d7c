//! Track files: `frame,id,x,y,z,height` CSV (1-based frames, metres), the layout of the
//! lab recordings' `world_tracks.csv` and of `covtrack master --out`. Read with errors
//! naming the file and the line.

use std::path::Path;

use crate::error::{Error, Result};

/// One row: where person `id` is in frame `frame`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrackRow {
    pub frame: usize,
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub height: f64,
}

/// The CSV header.
pub const HEADER: &str = "frame,id,x,y,z,height";

/// Parses a track CSV's text (`source` names it in errors); a header line and blank
/// lines are skipped. Rows come back sorted by (frame, id).
pub fn parse_tracks(text: &str, source: &Path) -> Result<Vec<TrackRow>> {
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() || (i == 0 && l.starts_with("frame")) {
            continue;
        }
        let f: Vec<&str> = l.split(',').map(str::trim).collect();
        if f.len() < 6 {
            return Err(Error::file(
                source,
                Some(i + 1),
                format!("expected 6 fields frame,id,x,y,z,height, found {}", f.len()),
            ));
        }
        let bad = |k: usize, what: &str| {
            Error::file(source, Some(i + 1), format!("field {} ({what}) '{}' is not a number", k + 1, f[k]))
        };
        let frame: usize = f[0].parse().map_err(|_| bad(0, "frame"))?;
        let id: u32 = f[1].parse().map_err(|_| bad(1, "id"))?;
        let mut v = [0.0f64; 4];
        for k in 0..4 {
            v[k] = f[k + 2].parse().map_err(|_| bad(k + 2, ["x", "y", "z", "height"][k]))?;
            if !v[k].is_finite() {
                return Err(bad(k + 2, ["x", "y", "z", "height"][k]));
            }
        }
        if frame == 0 {
            return Err(Error::file(source, Some(i + 1), "frames are numbered from 1"));
        }
        rows.push(TrackRow { frame, id, x: v[0], y: v[1], z: v[2], height: v[3] });
    }
    rows.sort_by_key(|r| (r.frame, r.id));
    Ok(rows)
}

/// Reads a track CSV.
pub fn read_tracks(path: &Path) -> Result<Vec<TrackRow>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_tracks(&text, path)
}

/// The CSV text of `rows`.
pub fn format_tracks(rows: &[TrackRow]) -> String {
    let mut s = String::from(HEADER);
    s.push('\n');
    for r in rows {
        s.push_str(&format!("{},{},{:.4},{:.4},{:.4},{:.4}\n", r.frame, r.id, r.x, r.y, r.z, r.height));
    }
    s
}

/// Rows grouped by frame: `out[f - 1]` holds frame `f`'s rows, for frames 1 to the last.
pub fn by_frame(rows: &[TrackRow]) -> Vec<Vec<TrackRow>> {
    let n = rows.iter().map(|r| r.frame).max().unwrap_or(0);
    let mut out = vec![Vec::new(); n];
    for r in rows {
        out[r.frame - 1].push(*r);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_malformed_line_is_named() {
        let e = parse_tracks("frame,id,x,y,z,height\n1,1,0,0,0,1\n2,1,zero,0,0,1\n", Path::new("t.csv")).unwrap_err();
        let s = e.to_string();
        assert!(s.contains("t.csv") && s.contains('3') && s.contains("zero"), "{s}");
        let rows = parse_tracks("2,1,0,0,0,1\n1,3,1,1,1,1\n", Path::new("t.csv")).unwrap();
        assert_eq!(rows[0].frame, 1);
        assert_eq!(parse_tracks(&format_tracks(&rows), Path::new("x")).unwrap(), rows);
    }
}
