//! Parsing of VAPIX `key=value` replies (position, limits, preset lists), shared by the
//! HTTP client and the simulator's tests; errors name the request and quote the reply.

use super::ptz::{PtzLimits, PtzPosition};
use crate::error::{Error, Result};
use std::collections::BTreeMap;

/// Parses a VAPIX `key=value` reply (one pair per line; lines without `=` are ignored,
/// `Error:` lines become errors naming the request).
pub fn parse_kv(body: &str, what: &str) -> Result<BTreeMap<String, String>> {
    let mut m = BTreeMap::new();
    for line in body.lines() {
        let l = line.trim();
        if l.is_empty() {
            continue;
        }
        if l.to_ascii_lowercase().starts_with("error") {
            return Err(Error::Camera(format!("{what}: camera replied '{}'", clip(l, 120))));
        }
        if let Some((k, v)) = l.split_once('=') {
            m.insert(k.trim().to_string(), v.trim().to_string());
        }
    }
    Ok(m)
}

/// A numeric field of a parsed reply, with an error naming the field and the reply.
pub fn kv_f64(m: &BTreeMap<String, String>, key: &str, what: &str) -> Result<f64> {
    let v = m
        .iter()
        .find(|(k, _)| k.eq_ignore_ascii_case(key))
        .map(|(_, v)| v)
        .ok_or_else(|| Error::Camera(format!("{what}: reply has no '{key}' (keys: {})", keys(m))))?;
    match v.parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(x),
        _ => Err(Error::Camera(format!("{what}: '{key}={}' is not a number", clip(v, 40)))),
    }
}

fn keys(m: &BTreeMap<String, String>) -> String {
    if m.is_empty() {
        "none".into()
    } else {
        m.keys().cloned().collect::<Vec<_>>().join(",")
    }
}

pub(crate) fn clip(s: &str, n: usize) -> String {
    let s: String = s.chars().map(|c| if c.is_control() { ' ' } else { c }).collect();
    if s.chars().count() <= n {
        s
    } else {
        format!("{}...", s.chars().take(n).collect::<String>())
    }
}

/// Parses a position reply (`pan=.. tilt=.. zoom=..`).
pub fn parse_position(body: &str) -> Result<PtzPosition> {
    let m = parse_kv(body, "query=position")?;
    Ok(PtzPosition {
        pan: kv_f64(&m, "pan", "query=position")?,
        tilt: kv_f64(&m, "tilt", "query=position")?,
        zoom: kv_f64(&m, "zoom", "query=position")?,
    })
}

/// Parses a limits reply (`MinPan=.. MaxPan=.. ...`).
pub fn parse_limits(body: &str) -> Result<PtzLimits> {
    let m = parse_kv(body, "query=limits")?;
    let w = "query=limits";
    Ok(PtzLimits {
        min_pan: kv_f64(&m, "MinPan", w)?,
        max_pan: kv_f64(&m, "MaxPan", w)?,
        min_tilt: kv_f64(&m, "MinTilt", w)?,
        max_tilt: kv_f64(&m, "MaxTilt", w)?,
        min_zoom: kv_f64(&m, "MinZoom", w)?,
        max_zoom: kv_f64(&m, "MaxZoom", w)?,
    })
}

/// Parses `presetposno<N>=<name>` lines.
pub fn parse_presets(body: &str) -> Result<BTreeMap<u32, String>> {
    let m = parse_kv(body, "query=presetposall")?;
    let mut out = BTreeMap::new();
    for (k, v) in m {
        if let Some(n) = k.to_ascii_lowercase().strip_prefix("presetposno") {
            let n: u32 = n
                .parse()
                .map_err(|_| Error::Camera(format!("query=presetposall: bad preset key '{}'", clip(&k, 40))))?;
            out.insert(n, v);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kv_replies() {
        let p = parse_position("pan=12.5\ntilt=-3\nzoom=100\niris=1000\nautofocus=on\n").unwrap();
        assert_eq!(p, PtzPosition { pan: 12.5, tilt: -3.0, zoom: 100.0 });
        let e = parse_position("pan=abc\ntilt=1\nzoom=1").unwrap_err().to_string();
        assert!(e.contains("'pan=abc' is not a number"), "{e}");
        let e = parse_position("garbage").unwrap_err().to_string();
        assert!(e.contains("no 'pan'") && e.contains("keys: none"), "{e}");
        let e = parse_position("Error: No PTZ driver").unwrap_err().to_string();
        assert!(e.contains("No PTZ driver"), "{e}");
        let l = parse_limits("MinPan=-170\nMaxPan=170\nMinTilt=-90\nMaxTilt=30\nMinZoom=1\nMaxZoom=9999\n").unwrap();
        assert_eq!(l.max_zoom, 9999.0);
        let ps = parse_presets("Preset Positions for camera 1\npresetposno1=Home\npresetposno3=Door\n").unwrap();
        assert_eq!(ps.get(&3).map(String::as_str), Some("Door"));
        assert_eq!(ps.len(), 2);
    }
}
