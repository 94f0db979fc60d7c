//! `ptz.cgi` commands: parameters parsed and applied to the head; errors as (status, text).

use crate::camera::geometry::{magnification, pixel_to_pan_tilt};
use rand::Rng;
use std::io::Read;
use std::sync::{Arc, Mutex};

use super::head::{Motion, State, ZMotion};
use super::http::lock;

pub(super) type Fail = (u16, String);

pub(super) struct Broken;

impl Read for Broken {
    fn read(&mut self, _: &mut [u8]) -> std::io::Result<usize> {
        Err(std::io::Error::new(std::io::ErrorKind::ConnectionAborted, "simulated truncation"))
    }
}

/// `application/x-www-form-urlencoded` pairs (a query string or a POST body):
/// percent-decoded, `+` as a space, keys lower-cased, empty pieces skipped.
pub(super) fn form_params(s: &str) -> Vec<(String, String)> {
    s.split('&')
        .filter(|p| !p.is_empty())
        .map(|kv| {
            let (k, v) = kv.split_once('=').unwrap_or((kv, ""));
            (form_decode(k).to_ascii_lowercase(), form_decode(v))
        })
        .collect()
}

fn form_decode(s: &str) -> String {
    let hex = |c: u8| (c as char).to_digit(16).map(|d| d as u8);
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'+' => out.push(b' '),
            b'%' if i + 2 < b.len() => match (hex(b[i + 1]), hex(b[i + 2])) {
                (Some(h), Some(l)) => {
                    out.push(h << 4 | l);
                    i += 3;
                    continue;
                }
                _ => out.push(b'%'),
            },
            c => out.push(c),
        }
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

pub(super) fn num(v: &str, k: &str) -> std::result::Result<f64, Fail> {
    v.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| (400, format!("bad value '{v}' for {k}")))
}

pub(super) fn pair(v: &str, k: &str) -> std::result::Result<(f64, f64), Fail> {
    let (a, b) = v.split_once(',').ok_or_else(|| (400, format!("{k} needs two values")))?;
    Ok((num(a, k)?, num(b, k)?))
}

pub(super) fn ptz(st: &Arc<Mutex<State>>, params: &[(String, String)]) -> std::result::Result<Option<String>, Fail> {
    let mut s = lock(st);
    s.sync_real();
    let get = |k: &str| params.iter().find(|(a, _)| a == k).map(|(_, v)| v.as_str());
    if let Some(q) = get("query") {
        return match q {
            "position" => {
                if s.cfg.faults.garble_position {
                    Ok(Some("pan=1x.5\ntilt=\u{1}\n".into()))
                } else {
                    Ok(Some(format!(
                        "pan={:.4}\ntilt={:.4}\nzoom={:.0}\niris=1000\nfocus=5000\nautofocus=on\n",
                        s.pos.pan, s.pos.tilt, s.pos.zoom
                    )))
                }
            }
            "limits" => {
                let l = s.cfg.limits;
                Ok(Some(format!("MinPan={}\nMaxPan={}\nMinTilt={}\nMaxTilt={}\nMinZoom={}\nMaxZoom={}\nMinFieldAngle={:.1}\nMaxFieldAngle={:.1}\n", l.min_pan, l.max_pan, l.min_tilt, l.max_tilt, l.min_zoom, l.max_zoom, s.cfg.hfov1 / s.cfg.max_mag, s.cfg.hfov1)))
            }
            "presetposall" => {
                let mut out = String::from("Preset Positions for camera 1\n");
                for (i, n) in s.presets.keys().enumerate() {
                    out.push_str(&format!("presetposno{}={n}\n", i + 1));
                }
                Ok(Some(out))
            }
            other => Err((400, format!("unknown query '{other}'"))),
        };
    }
    const KNOWN: [&str; 17] = [
        "camera",
        "pan",
        "tilt",
        "zoom",
        "rpan",
        "rtilt",
        "rzoom",
        "continuouspantiltmove",
        "continuouszoommove",
        "move",
        "center",
        "areazoom",
        "imagewidth",
        "imageheight",
        "gotoserverpresetname",
        "setserverpresetname",
        "removeserverpresetname",
    ];
    if let Some((k, _)) = params.iter().find(|(k, _)| !KNOWN.contains(&k.as_str())) {
        return Err((400, format!("unknown parameter '{k}'")));
    }
    // a camera answers a request without a command with an error, not 204
    if params.iter().all(|(k, _)| matches!(k.as_str(), "camera" | "imagewidth" | "imageheight")) {
        return Err((400, "no PTZ command given (e.g. pan=, move=, query=position)".to_string()));
    }
    // validate everything before acting
    let (ow, oh) = s.cfg.out_size();
    let iw = get("imagewidth").map(|v| num(v, "imagewidth")).transpose()?.unwrap_or(ow as f64);
    let ih = get("imageheight").map(|v| num(v, "imageheight")).transpose()?.unwrap_or(oh as f64);
    let absp = get("pan").map(|v| num(v, "pan")).transpose()?;
    let abst = get("tilt").map(|v| num(v, "tilt")).transpose()?;
    let absz = get("zoom").map(|v| num(v, "zoom")).transpose()?;
    let rp = get("rpan").map(|v| num(v, "rpan")).transpose()?;
    let rt = get("rtilt").map(|v| num(v, "rtilt")).transpose()?;
    let rz = get("rzoom").map(|v| num(v, "rzoom")).transpose()?;
    let cpt = get("continuouspantiltmove").map(|v| pair(v, "continuouspantiltmove")).transpose()?;
    let cz = get("continuouszoommove").map(|v| num(v, "continuouszoommove")).transpose()?;
    let centre = get("center").map(|v| pair(v, "center")).transpose()?;
    let area = get("areazoom")
        .map(|v| {
            let p: Vec<&str> = v.split(',').collect();
            if p.len() != 3 {
                return Err((400, "areazoom needs x,y,z".to_string()));
            }
            Ok((num(p[0], "areazoom")?, num(p[1], "areazoom")?, num(p[2], "areazoom")?))
        })
        .transpose()?;
    let mv = get("move");
    s.commands += 1;
    let drop_p = s.cfg.faults.drop_prob;
    if drop_p > 0.0 && s.rng.gen_bool(drop_p.min(1.0)) {
        s.dropped += 1;
        return Ok(None);
    }
    let pos = s.pos;
    let max = s.cfg.max_speed;
    if let Some(n) = get("setserverpresetname") {
        if !s.presets.contains_key(n) && s.presets.len() >= s.cfg.max_presets {
            return Err((400, format!("preset limit of {} reached", s.cfg.max_presets)));
        }
        s.presets.insert(n.to_string(), pos);
    }
    if let Some(n) = get("removeserverpresetname") {
        if s.presets.remove(n).is_none() {
            return Err((400, format!("no preset named '{n}'")));
        }
    }
    if let Some(n) = get("gotoserverpresetname") {
        let p = *s.presets.get(n).ok_or_else(|| (400, format!("no preset named '{n}'")))?;
        s.goto(p.pan, p.tilt);
        s.zoom_to(p.zoom);
    }
    if absp.is_some() || abst.is_some() || rp.is_some() || rt.is_some() {
        let p = absp.unwrap_or(pos.pan) + rp.unwrap_or(0.0);
        let t = abst.unwrap_or(pos.tilt) + rt.unwrap_or(0.0);
        s.goto(p, t);
    }
    if absz.is_some() || rz.is_some() {
        let z = absz.unwrap_or(pos.zoom) + rz.unwrap_or(0.0);
        s.zoom_to(z);
    }
    if let Some((vp, vt)) = cpt {
        let (vp, vt) = (vp.clamp(-100.0, 100.0) / 100.0 * max, vt.clamp(-100.0, 100.0) / 100.0 * max);
        if vp == 0.0 && vt == 0.0 {
            if matches!(s.motion, Motion::Continuous { .. }) && s.stop_at.is_none() {
                let d = s.stop_delay();
                s.stop_at = Some(s.t + d);
            }
        } else {
            s.motion = Motion::Continuous { vp, vt };
            s.stop_at = None;
        }
    }
    if let Some(v) = cz {
        let v = v.clamp(-100.0, 100.0) / 100.0 * s.cfg.zoom_speed;
        if v == 0.0 {
            if matches!(s.zmotion, ZMotion::Continuous(_)) && s.zstop_at.is_none() {
                let d = s.stop_delay();
                s.zstop_at = Some(s.t + d);
            }
        } else {
            s.zmotion = ZMotion::Continuous(v);
            s.zstop_at = None;
        }
    }
    let k = s.cfg.intrinsics(pos.zoom);
    let to_out = |x: f64, y: f64| (x * ow as f64 / iw.max(1.0), y * oh as f64 / ih.max(1.0));
    if let Some((x, y)) = centre {
        let (x, y) = to_out(x, y);
        let (p, t) = pixel_to_pan_tilt(&k, pos.pan, pos.tilt, x, y);
        s.goto(p, t);
    }
    if let Some((x, y, z)) = area {
        let (x, y) = to_out(x, y);
        let (p, t) = pixel_to_pan_tilt(&k, pos.pan, pos.tilt, x, y);
        s.goto(p, t);
        let m = magnification(pos.zoom, s.cfg.max_mag) * (z / 100.0).max(0.01);
        let zu = 1.0 + (m - 1.0) / (s.cfg.max_mag - 1.0).max(1e-9) * 9998.0;
        s.zoom_to(zu);
    }
    if let Some(m) = mv {
        let hf = s.cfg.hfov1 / magnification(pos.zoom, s.cfg.max_mag) / 4.0;
        let (dp, dt) = match m {
            "home" => {
                s.goto(0.0, 0.0);
                s.zoom_to(1.0);
                (0.0, 0.0)
            }
            "stop" => {
                s.motion = Motion::Idle;
                s.zmotion = ZMotion::Idle;
                (0.0, 0.0)
            }
            "up" => (0.0, hf),
            "down" => (0.0, -hf),
            "left" => (-hf, 0.0),
            "right" => (hf, 0.0),
            "upleft" => (-hf, hf),
            "upright" => (hf, hf),
            "downleft" => (-hf, -hf),
            "downright" => (hf, -hf),
            o => return Err((400, format!("unknown move '{o}'"))),
        };
        if dp != 0.0 || dt != 0.0 {
            s.goto(pos.pan + dp, pos.tilt + dt);
        }
    }
    Ok(None)
}
