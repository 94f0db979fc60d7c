//! VAPIX HTTP client for AXIS PTZ cameras (and the simulator): `ptz.cgi` commands and
//! queries, `jpg/image.cgi` snapshots, `mjpg/video.cgi` multipart streams. HTTP Digest
//! authentication (RFC 7616/2617, MD5, qop=auth), Basic only when the server offers it;
//! connect/read timeouts, bounded retries of idempotent requests, clear errors for
//! 401/403/404/5xx and garbled replies. Credentials come from the URL userinfo, the
//! config or `COVTRACK_CAMERA_USER` / `COVTRACK_CAMERA_PASSWORD`; they never appear in
//! `Debug` output, errors or reports.

use super::ptz::{Camera, FrameStream, PtzLimits, PtzPosition, SimTruth, Snapshot};
use super::reply::{parse_limits, parse_position, parse_presets};
use crate::error::{Error, Result};
use crate::geometry::BBox;
use crate::image::Frame;
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::time::Duration;

/// User name and password. `Debug` redacts both.
#[derive(Clone, PartialEq, Eq)]
pub struct Credentials {
    pub user: String,
    pub password: String,
}

impl std::fmt::Debug for Credentials {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Credentials(<redacted>)")
    }
}

impl Credentials {
    /// From `COVTRACK_CAMERA_USER` / `COVTRACK_CAMERA_PASSWORD`, when the user is set.
    pub fn from_env() -> Option<Credentials> {
        let user = std::env::var("COVTRACK_CAMERA_USER").ok().filter(|u| !u.is_empty())?;
        let password = std::env::var("COVTRACK_CAMERA_PASSWORD").unwrap_or_default();
        Some(Credentials { user, password })
    }
}

/// Client settings.
#[derive(Clone, Debug)]
pub struct VapixConfig {
    pub connect_timeout: Duration,
    /// per read on the socket (a stalled reply or stream fails after this)
    pub read_timeout: Duration,
    /// whole request, for non-streaming requests
    pub request_timeout: Duration,
    /// extra tries of idempotent requests after a transport error or a 5xx
    pub retries: u32,
    pub camera: u32,
    pub credentials: Option<Credentials>,
    /// send `ptz.cgi` commands as a form-encoded POST body (as client libraries do)
    /// instead of a query string
    pub post: bool,
}

impl Default for VapixConfig {
    fn default() -> Self {
        VapixConfig {
            connect_timeout: Duration::from_secs(2),
            read_timeout: Duration::from_secs(3),
            request_timeout: Duration::from_secs(5),
            retries: 2,
            camera: 1,
            credentials: None,
            post: false,
        }
    }
}

/// Splits `http://user:pass@host:port/path` into the URL without userinfo and the
/// credentials (percent-decoded). Errors never repeat the userinfo.
pub fn split_url(url: &str) -> Result<(String, Option<Credentials>)> {
    let (scheme, rest) = url
        .split_once("://")
        .ok_or_else(|| Error::input(format!("camera URL must start with http:// (got '{}')", redact_url(url))))?;
    if scheme != "http" && scheme != "https" {
        return Err(Error::input(format!("camera URL scheme '{scheme}' unsupported (http or https)")));
    }
    let (authority, path) = match rest.find('/') {
        Some(i) => (&rest[..i], &rest[i..]),
        None => (rest, ""),
    };
    let (creds, host) = match authority.rsplit_once('@') {
        Some((ui, host)) => {
            let (u, p) = ui.split_once(':').unwrap_or((ui, ""));
            (Some(Credentials { user: pct_decode(u), password: pct_decode(p) }), host)
        }
        None => (None, authority),
    };
    if host.is_empty() {
        return Err(Error::input(format!("camera URL '{}' has no host", redact_url(url))));
    }
    let path = path.trim_end_matches('/');
    Ok((format!("{scheme}://{host}{path}"), creds))
}

/// The URL with any userinfo replaced by `***`.
pub fn redact_url(url: &str) -> String {
    let (prefix, rest) = match url.split_once("://") {
        Some((scheme, rest)) => (format!("{scheme}://"), rest),
        None => (String::new(), url),
    };
    let end = rest.find('/').unwrap_or(rest.len());
    match rest[..end].rfind('@') {
        Some(at) => format!("{prefix}***@{}", &rest[at + 1..]),
        None => url.to_string(),
    }
}

fn pct_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() {
            if let Ok(v) = u8::from_str_radix(&s[i + 1..i + 3], 16) {
                out.push(v);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Parses the parameters of a `WWW-Authenticate` / `Authorization` header value after
/// the scheme word (`realm="x", nonce="y", qop="auth"`).
pub fn parse_auth_params(s: &str) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    let b = s.as_bytes();
    let mut i = 0;
    while i < b.len() {
        while i < b.len() && (b[i] == b',' || b[i].is_ascii_whitespace()) {
            i += 1;
        }
        let ks = i;
        while i < b.len() && b[i] != b'=' && b[i] != b',' {
            i += 1;
        }
        let key = s[ks..i].trim().to_ascii_lowercase();
        if i >= b.len() || b[i] == b',' {
            continue;
        }
        i += 1; // '='
        #[allow(clippy::needless_late_init)]
        let val;
        if i < b.len() && b[i] == b'"' {
            i += 1;
            let mut v = String::new();
            while i < b.len() && b[i] != b'"' {
                if b[i] == b'\\' && i + 1 < b.len() {
                    i += 1;
                }
                v.push(b[i] as char);
                i += 1;
            }
            i += 1;
            val = v;
        } else {
            let vs = i;
            while i < b.len() && b[i] != b',' {
                i += 1;
            }
            val = s[vs..i].trim().to_string();
        }
        if !key.is_empty() {
            m.insert(key, val);
        }
    }
    m
}

fn hex_md5(s: &str) -> String {
    format!("{:x}", md5::compute(s.as_bytes()))
}

/// RFC 2617/7616 digest response (MD5; with qop=auth when `qop` is given).
#[allow(clippy::too_many_arguments)]
pub fn digest_response(
    user: &str,
    realm: &str,
    password: &str,
    method: &str,
    uri: &str,
    nonce: &str,
    nc: &str,
    cnonce: &str,
    qop: Option<&str>,
) -> String {
    let ha1 = hex_md5(&format!("{user}:{realm}:{password}"));
    let ha2 = hex_md5(&format!("{method}:{uri}"));
    match qop {
        Some(q) => hex_md5(&format!("{ha1}:{nonce}:{nc}:{cnonce}:{q}:{ha2}")),
        None => hex_md5(&format!("{ha1}:{nonce}:{ha2}")),
    }
}

#[derive(Clone)]
enum Challenge {
    Digest { realm: String, nonce: String, opaque: Option<String>, qop_auth: bool },
    Basic,
}

/// A VAPIX camera at a base URL.
pub struct VapixCamera {
    base: String,
    cfg: VapixConfig,
    agent: ureq::Agent,
    stream_agent: ureq::Agent,
    challenge: Option<Challenge>,
    nc: u32,
    cnonce_seed: u64,
    commands: u64,
    /// size of the last snapshot (for `center`)
    pub last_size: Option<(u32, u32)>,
}

impl std::fmt::Debug for VapixCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VapixCamera")
            .field("base", &self.base)
            .field("credentials", &self.cfg.credentials.as_ref().map(|_| "<redacted>"))
            .finish()
    }
}

enum Reply {
    Text(String),
    Bytes(Vec<u8>, Option<SimTruth>),
}

impl VapixCamera {
    /// Connects nothing yet: requests are made on use. Credentials: URL userinfo, else
    /// `cfg.credentials`, else the environment.
    pub fn new(url: &str, mut cfg: VapixConfig) -> Result<VapixCamera> {
        let (base, from_url) = split_url(url)?;
        if from_url.is_some() {
            cfg.credentials = from_url;
        } else if cfg.credentials.is_none() {
            cfg.credentials = Credentials::from_env();
        }
        let agent = ureq::AgentBuilder::new()
            .timeout_connect(cfg.connect_timeout)
            .timeout_read(cfg.read_timeout)
            .timeout_write(cfg.read_timeout)
            .timeout(cfg.request_timeout)
            .no_delay(true)
            .build();
        let stream_agent = ureq::AgentBuilder::new()
            .timeout_connect(cfg.connect_timeout)
            .timeout_read(cfg.read_timeout)
            .no_delay(true)
            .build();
        let seed = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(1);
        Ok(VapixCamera {
            base,
            cfg,
            agent,
            stream_agent,
            challenge: None,
            nc: 0,
            cnonce_seed: seed,
            commands: 0,
            last_size: None,
        })
    }

    /// The base URL, without credentials.
    pub fn base_url(&self) -> &str {
        &self.base
    }

    fn auth_header(&mut self, method: &str, uri: &str) -> Option<String> {
        let creds = self.cfg.credentials.clone()?;
        match self.challenge.clone()? {
            Challenge::Basic => {
                use std::fmt::Write;
                let raw = format!("{}:{}", creds.user, creds.password);
                let mut s = String::from("Basic ");
                let _ = write!(s, "{}", base64(raw.as_bytes()));
                Some(s)
            }
            Challenge::Digest { realm, nonce, opaque, qop_auth } => {
                self.nc += 1;
                self.cnonce_seed = self.cnonce_seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let cnonce = format!("{:016x}", self.cnonce_seed);
                let nc = format!("{:08x}", self.nc);
                let qop = if qop_auth { Some("auth") } else { None };
                let resp =
                    digest_response(&creds.user, &realm, &creds.password, method, uri, &nonce, &nc, &cnonce, qop);
                let mut h = format!("Digest username=\"{}\", realm=\"{realm}\", nonce=\"{nonce}\", uri=\"{uri}\", algorithm=MD5, response=\"{resp}\"", creds.user);
                if qop_auth {
                    h.push_str(&format!(", qop=auth, nc={nc}, cnonce=\"{cnonce}\""));
                }
                if let Some(o) = opaque {
                    h.push_str(&format!(", opaque=\"{o}\""));
                }
                Some(h)
            }
        }
    }

    /// Picks Digest if offered, Basic only when offered (and no Digest).
    fn take_challenge(&mut self, headers: &[String], what: &str) -> Result<bool> {
        let stale_before = self.challenge.is_some();
        let mut basic = false;
        for h in headers {
            let (scheme, params) = h.trim().split_once(' ').unwrap_or((h.trim(), ""));
            if scheme.eq_ignore_ascii_case("digest") {
                let p = parse_auth_params(params);
                let algo = p.get("algorithm").map(|a| a.to_ascii_uppercase()).unwrap_or_else(|| "MD5".into());
                if algo != "MD5" {
                    continue;
                }
                let (Some(realm), Some(nonce)) = (p.get("realm"), p.get("nonce")) else {
                    return Err(Error::Camera(format!("{what}: malformed digest challenge (no realm or nonce)")));
                };
                let qop_auth = p.get("qop").map(|q| q.split(',').any(|x| x.trim() == "auth")).unwrap_or(false);
                let stale = p.get("stale").map(|s| s.eq_ignore_ascii_case("true")).unwrap_or(false);
                self.challenge = Some(Challenge::Digest {
                    realm: realm.clone(),
                    nonce: nonce.clone(),
                    opaque: p.get("opaque").cloned(),
                    qop_auth,
                });
                self.nc = 0;
                return Ok(!stale_before || stale);
            } else if scheme.eq_ignore_ascii_case("basic") {
                basic = true;
            }
        }
        if basic {
            let retry = !matches!(self.challenge, Some(Challenge::Basic));
            self.challenge = Some(Challenge::Basic);
            return Ok(retry);
        }
        Err(Error::Camera(format!("{what}: server asks for an authentication scheme other than Digest MD5 or Basic")))
    }

    fn get(&mut self, path_query: &str, idempotent: bool, binary: bool) -> Result<Reply> {
        let (path, form) = path_query.split_once('?').unwrap_or((path_query, ""));
        let post = self.cfg.post && path.ends_with("/com/ptz.cgi");
        let (method, target) = if post { ("POST", path) } else { ("GET", path_query) };
        let url = format!("{}{}", self.base, target);
        let uri_path = path_of(&self.base, target);
        let what = describe(path_query);
        let tries = if idempotent { 1 + self.cfg.retries } else { 1 };
        let mut auth_rounds = 0;
        let mut attempt = 0;
        loop {
            attempt += 1;
            let mut req = self.agent.request(method, &url);
            if let Some(h) = self.auth_header(method, &uri_path) {
                req = req.set("Authorization", &h);
            }
            let sent = if post {
                req.set("Content-Type", "application/x-www-form-urlencoded").send_string(form)
            } else {
                req.call()
            };
            match sent {
                Ok(resp) => return read_reply(resp, binary, &what),
                Err(ureq::Error::Status(401, resp)) => {
                    let hs: Vec<String> = resp.all("WWW-Authenticate").iter().map(|s| s.to_string()).collect();
                    if self.cfg.credentials.is_none() {
                        return Err(Error::Camera(format!("{what}: 401 Unauthorized: the camera needs credentials (URL userinfo or COVTRACK_CAMERA_USER/COVTRACK_CAMERA_PASSWORD)")));
                    }
                    auth_rounds += 1;
                    if auth_rounds > 2 || !self.take_challenge(&hs, &what)? {
                        return Err(Error::Camera(format!(
                            "{what}: 401 Unauthorized: credentials refused by {}",
                            self.base
                        )));
                    }
                    attempt -= 1; // an auth round is not a retry
                }
                Err(ureq::Error::Status(code, resp)) => {
                    let body = resp.into_string().unwrap_or_default();
                    let msg = match code {
                        403 => "403 Forbidden: the user may not do this".to_string(),
                        404 => format!("404 Not Found: {} has no such endpoint", self.base),
                        c if c >= 500 => format!("{c} server error"),
                        c => format!("HTTP {c}"),
                    };
                    let detail = super::reply::clip(body.trim(), 100);
                    let e = Error::Camera(format!(
                        "{what}: {msg}{}",
                        if detail.is_empty() { String::new() } else { format!(" ('{detail}')") }
                    ));
                    if code >= 500 && attempt < tries {
                        std::thread::sleep(Duration::from_millis(50 * attempt as u64));
                        continue;
                    }
                    return Err(e);
                }
                Err(ureq::Error::Transport(t)) => {
                    let kind = t.kind();
                    let detail = t.message().map(|m| super::reply::clip(m, 80)).unwrap_or_default();
                    let e = Error::Camera(format!(
                        "{what}: {} unreachable or not answering ({kind}{}) after {attempt} tr{}",
                        self.base,
                        if detail.is_empty() { String::new() } else { format!(": {detail}") },
                        if attempt == 1 { "y" } else { "ies" }
                    ));
                    if attempt < tries {
                        std::thread::sleep(Duration::from_millis(50 * attempt as u64));
                        continue;
                    }
                    return Err(e);
                }
            }
        }
    }

    fn ptz(&mut self, query: &str, idempotent: bool) -> Result<()> {
        self.commands += 1;
        match self.get(&format!("/axis-cgi/com/ptz.cgi?camera={}&{query}", self.cfg.camera), idempotent, false)? {
            Reply::Text(t) => {
                super::reply::parse_kv(&t, query)?;
                Ok(())
            }
            Reply::Bytes(..) => Ok(()),
        }
    }

    fn query(&mut self, q: &str) -> Result<String> {
        match self.get(&format!("/axis-cgi/com/ptz.cgi?camera={}&query={q}", self.cfg.camera), true, false)? {
            Reply::Text(t) => Ok(t),
            Reply::Bytes(..) => Err(Error::Camera(format!("query={q}: binary reply"))),
        }
    }
}

pub(crate) fn base64(b: &[u8]) -> String {
    const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for c in b.chunks(3) {
        let n = (c[0] as u32) << 16 | (*c.get(1).unwrap_or(&0) as u32) << 8 | *c.get(2).unwrap_or(&0) as u32;
        s.push(T[(n >> 18) as usize & 63] as char);
        s.push(T[(n >> 12) as usize & 63] as char);
        s.push(if c.len() > 1 { T[(n >> 6) as usize & 63] as char } else { '=' });
        s.push(if c.len() > 2 { T[n as usize & 63] as char } else { '=' });
    }
    s
}

/// Percent-encodes a form value (`application/x-www-form-urlencoded`, space as `%20`).
pub fn form_encode(v: &str) -> String {
    let mut out = String::with_capacity(v.len());
    for b in v.bytes() {
        if b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.' | b'~') {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

fn path_of(base: &str, pq: &str) -> String {
    let rest = base.split_once("://").map(|x| x.1).unwrap_or(base);
    let p = rest.find('/').map(|i| &rest[i..]).unwrap_or("");
    format!("{p}{pq}")
}

fn describe(pq: &str) -> String {
    let p = pq.split('?').next().unwrap_or(pq);
    let q = pq.split_once('?').map(|x| x.1).unwrap_or("");
    let q: Vec<&str> = q.split('&').filter(|s| !s.starts_with("camera=")).collect();
    if q.is_empty() || q == [""] {
        p.to_string()
    } else {
        format!("{p}?{}", q.join("&"))
    }
}

fn read_reply(resp: ureq::Response, binary: bool, what: &str) -> Result<Reply> {
    let declared: Option<usize> = resp.header("Content-Length").and_then(|v| v.trim().parse().ok());
    let truth = sim_truth(&resp);
    let ctype = resp.content_type().to_string();
    let mut buf = Vec::new();
    let mut r = resp.into_reader().take(64 << 20);
    if let Err(e) = r.read_to_end(&mut buf) {
        return Err(Error::Camera(format!("{what}: reply cut short or too slow after {} bytes ({e})", buf.len())));
    }
    if let Some(n) = declared {
        if buf.len() < n {
            return Err(Error::Camera(format!("{what}: truncated reply ({} of {n} bytes)", buf.len())));
        }
    }
    if binary {
        if !ctype.starts_with("image/") {
            let t = String::from_utf8_lossy(&buf);
            return Err(Error::Camera(format!(
                "{what}: expected an image, got '{ctype}' ('{}')",
                super::reply::clip(t.trim(), 80)
            )));
        }
        return Ok(Reply::Bytes(buf, truth));
    }
    match String::from_utf8(buf) {
        Ok(t) => Ok(Reply::Text(t)),
        Err(_) => Err(Error::Camera(format!("{what}: garbled reply (not text)"))),
    }
}

fn sim_truth(resp: &ureq::Response) -> Option<SimTruth> {
    let frame = resp.header("X-Sim-Frame")?.trim().parse().ok()?;
    let pos: Vec<f64> = resp.header("X-Sim-Position")?.split(',').filter_map(|v| v.trim().parse().ok()).collect();
    if pos.len() != 3 {
        return None;
    }
    let target = resp.header("X-Sim-Target").and_then(|t| {
        let v: Vec<f64> = t.split(',').filter_map(|v| v.trim().parse().ok()).collect();
        (v.len() == 4).then(|| BBox::new(v[0], v[1], v[2], v[3]))
    });
    Some(SimTruth {
        frame,
        last: resp.header("X-Sim-Last").map(|v| v.trim() == "1").unwrap_or(false),
        position: PtzPosition { pan: pos[0], tilt: pos[1], zoom: pos[2] },
        target,
    })
}

/// Decodes a JPEG into a [`Frame`].
pub fn decode_jpeg(bytes: &[u8], what: &str) -> Result<Frame> {
    // decoders tolerate truncation (they fill the rest); a complete JPEG ends with EOI
    let end = bytes.iter().rposition(|&b| b != 0).map(|i| i + 1).unwrap_or(0);
    if end < 4 || bytes[..2] != [0xFF, 0xD8] || bytes[end - 2..end] != [0xFF, 0xD9] {
        return Err(Error::Camera(format!(
            "{what}: truncated or garbled JPEG ({} bytes, no start/end-of-image marker)",
            bytes.len()
        )));
    }
    let img = image::load_from_memory_with_format(bytes, image::ImageFormat::Jpeg)
        .map_err(|e| Error::Camera(format!("{what}: garbled JPEG ({} bytes): {e}", bytes.len())))?
        .to_rgb8();
    let (w, h) = img.dimensions();
    Ok(Frame::new(w, h, img.into_raw()))
}

impl Camera for VapixCamera {
    fn position(&mut self) -> Result<PtzPosition> {
        let t = self.query("position")?;
        parse_position(&t)
    }
    fn limits(&mut self) -> Result<PtzLimits> {
        let t = self.query("limits")?;
        parse_limits(&t)
    }
    fn absolute(&mut self, pan: Option<f64>, tilt: Option<f64>, zoom: Option<f64>) -> Result<()> {
        let mut q = Vec::new();
        if let Some(p) = pan {
            q.push(format!("pan={p:.3}"));
        }
        if let Some(t) = tilt {
            q.push(format!("tilt={t:.3}"));
        }
        if let Some(z) = zoom {
            q.push(format!("zoom={}", z.round() as i64));
        }
        if q.is_empty() {
            return Ok(());
        }
        self.ptz(&q.join("&"), true)
    }
    fn relative(&mut self, rpan: f64, rtilt: f64, rzoom: f64) -> Result<()> {
        let mut q = Vec::new();
        if rpan != 0.0 {
            q.push(format!("rpan={rpan:.3}"));
        }
        if rtilt != 0.0 {
            q.push(format!("rtilt={rtilt:.3}"));
        }
        if rzoom.round() != 0.0 {
            q.push(format!("rzoom={}", rzoom.round() as i64));
        }
        if q.is_empty() {
            return Ok(());
        }
        self.ptz(&q.join("&"), false)
    }
    fn continuous(&mut self, p: i32, t: i32) -> Result<()> {
        self.ptz(&format!("continuouspantiltmove={},{}", p.clamp(-100, 100), t.clamp(-100, 100)), true)
    }
    fn continuous_zoom(&mut self, s: i32) -> Result<()> {
        self.ptz(&format!("continuouszoommove={}", s.clamp(-100, 100)), true)
    }
    fn stop(&mut self) -> Result<()> {
        self.ptz("continuouspantiltmove=0,0&continuouszoommove=0", true)
    }
    fn move_dir(&mut self, dir: &str) -> Result<()> {
        const OK: [&str; 10] =
            ["home", "up", "down", "left", "right", "upleft", "upright", "downleft", "downright", "stop"];
        if !OK.contains(&dir) {
            return Err(Error::input(format!("move='{dir}' is not one of {}", OK.join(","))));
        }
        self.ptz(&format!("move={dir}"), false)
    }
    fn center(&mut self, x: f64, y: f64, w: u32, h: u32) -> Result<()> {
        self.ptz(&format!("center={},{}&imagewidth={w}&imageheight={h}", x.round() as i64, y.round() as i64), false)
    }
    fn area_zoom(&mut self, x: f64, y: f64, z: f64, w: u32, h: u32) -> Result<()> {
        self.ptz(
            &format!(
                "areazoom={},{},{}&imagewidth={w}&imageheight={h}",
                x.round() as i64,
                y.round() as i64,
                z.round().max(1.0) as i64
            ),
            false,
        )
    }
    fn preset_set(&mut self, name: &str) -> Result<()> {
        check_preset_name(name)?;
        self.ptz(&format!("setserverpresetname={}", form_encode(name)), true)
    }
    fn preset_goto(&mut self, name: &str) -> Result<()> {
        check_preset_name(name)?;
        self.ptz(&format!("gotoserverpresetname={}", form_encode(name)), true)
    }
    fn preset_remove(&mut self, name: &str) -> Result<()> {
        check_preset_name(name)?;
        self.ptz(&format!("removeserverpresetname={}", form_encode(name)), true)
    }
    fn preset_list(&mut self) -> Result<BTreeMap<u32, String>> {
        let t = self.query("presetposall")?;
        parse_presets(&t)
    }
    fn snapshot(&mut self) -> Result<Snapshot> {
        let pq = format!("/axis-cgi/jpg/image.cgi?camera={}", self.cfg.camera);
        match self.get(&pq, true, true)? {
            Reply::Bytes(b, truth) => {
                let frame = decode_jpeg(&b, "/axis-cgi/jpg/image.cgi")?;
                self.last_size = Some((frame.width, frame.height));
                Ok(Snapshot { frame, truth })
            }
            Reply::Text(_) => Err(Error::Camera("/axis-cgi/jpg/image.cgi: text reply instead of an image".into())),
        }
    }
    fn stream(&mut self) -> Result<FrameStream> {
        let pq = format!("/axis-cgi/mjpg/video.cgi?camera={}", self.cfg.camera);
        let url = format!("{}{pq}", self.base);
        let uri = path_of(&self.base, &pq);
        let what = "/axis-cgi/mjpg/video.cgi";
        for _ in 0..3 {
            let mut req = self.stream_agent.get(&url);
            if let Some(h) = self.auth_header("GET", &uri) {
                req = req.set("Authorization", &h);
            }
            match req.call() {
                Ok(resp) => {
                    let ct = resp.content_type().to_string();
                    let full = resp.header("Content-Type").unwrap_or("").to_string();
                    if !ct.starts_with("multipart/") {
                        return Err(Error::Camera(format!("{what}: expected a multipart stream, got '{ct}'")));
                    }
                    let boundary = parse_auth_params(full.split_once(';').map(|x| x.1).unwrap_or(""))
                        .get("boundary")
                        .cloned()
                        .ok_or_else(|| Error::Camera(format!("{what}: multipart stream without boundary")))?;
                    let reader = BufReader::new(resp.into_reader());
                    return Ok(Box::new(MjpegStream {
                        reader,
                        boundary: format!("--{}", boundary.trim_start_matches("--")),
                        done: false,
                    }));
                }
                Err(ureq::Error::Status(401, resp)) if self.cfg.credentials.is_some() => {
                    let hs: Vec<String> = resp.all("WWW-Authenticate").iter().map(|s| s.to_string()).collect();
                    if !self.take_challenge(&hs, what)? {
                        return Err(Error::Camera(format!("{what}: 401 Unauthorized: credentials refused")));
                    }
                }
                Err(ureq::Error::Status(c, _)) => return Err(Error::Camera(format!("{what}: HTTP {c}"))),
                Err(ureq::Error::Transport(t)) => {
                    return Err(Error::Camera(format!("{what}: {} unreachable ({})", self.base, t.kind())))
                }
            }
        }
        Err(Error::Camera(format!("{what}: 401 Unauthorized: credentials refused")))
    }
    fn commands_sent(&self) -> u64 {
        self.commands
    }
}

fn check_preset_name(n: &str) -> Result<()> {
    let ok = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == ' ';
    if n.trim().is_empty() || n.len() > 31 || !n.chars().all(ok) {
        return Err(Error::input(format!(
            "preset name '{}' must be 1-31 characters of A-Z a-z 0-9 _ - and space",
            super::reply::clip(n, 40)
        )));
    }
    Ok(())
}

/// Parts of a `multipart/x-mixed-replace` MJPEG stream.
struct MjpegStream<R: BufRead> {
    reader: R,
    boundary: String,
    done: bool,
}

impl<R: BufRead> MjpegStream<R> {
    fn next_part(&mut self) -> Result<Option<Snapshot>> {
        let what = "/axis-cgi/mjpg/video.cgi";
        let mut line = String::new();
        // find the boundary line
        loop {
            line.clear();
            let n = self
                .reader
                .read_line(&mut line)
                .map_err(|e| Error::Camera(format!("{what}: stream stalled or broken ({e})")))?;
            if n == 0 {
                return Ok(None);
            }
            let l = line.trim();
            if l == format!("{}--", self.boundary) {
                return Ok(None);
            }
            if l == self.boundary {
                break;
            }
        }
        let mut len = None;
        let mut headers = BTreeMap::new();
        loop {
            line.clear();
            let n = self
                .reader
                .read_line(&mut line)
                .map_err(|e| Error::Camera(format!("{what}: stream stalled in part headers ({e})")))?;
            if n == 0 {
                return Err(Error::Camera(format!("{what}: stream ended inside part headers")));
            }
            let l = line.trim();
            if l.is_empty() {
                break;
            }
            if let Some((k, v)) = l.split_once(':') {
                if k.trim().eq_ignore_ascii_case("content-length") {
                    len = v.trim().parse::<usize>().ok();
                }
                headers.insert(k.trim().to_ascii_lowercase(), v.trim().to_string());
            }
        }
        let len = len.ok_or_else(|| Error::Camera(format!("{what}: part without Content-Length")))?;
        if len > 64 << 20 {
            return Err(Error::Camera(format!("{what}: part of {len} bytes is too large")));
        }
        let mut buf = vec![0u8; len];
        self.reader
            .read_exact(&mut buf)
            .map_err(|e| Error::Camera(format!("{what}: stream stalled or cut inside a frame ({e})")))?;
        let frame = decode_jpeg(&buf, what)?;
        let truth = (|| {
            let frame = headers.get("x-sim-frame")?.parse().ok()?;
            let p: Vec<f64> = headers.get("x-sim-position")?.split(',').filter_map(|v| v.trim().parse().ok()).collect();
            if p.len() != 3 {
                return None;
            }
            let target = headers.get("x-sim-target").and_then(|t| {
                let v: Vec<f64> = t.split(',').filter_map(|v| v.trim().parse().ok()).collect();
                (v.len() == 4).then(|| BBox::new(v[0], v[1], v[2], v[3]))
            });
            Some(SimTruth {
                frame,
                last: headers.get("x-sim-last").map(|v| v == "1").unwrap_or(false),
                position: PtzPosition { pan: p[0], tilt: p[1], zoom: p[2] },
                target,
            })
        })();
        Ok(Some(Snapshot { frame, truth }))
    }
}

impl<R: BufRead + Send> Iterator for MjpegStream<R> {
    type Item = Result<Snapshot>;
    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        match self.next_part() {
            Ok(Some(s)) => Some(Ok(s)),
            Ok(None) => {
                self.done = true;
                None
            }
            Err(e) => {
                self.done = true;
                Some(Err(e))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc2617_example() {
        // RFC 2617 section 3.5
        let r = digest_response(
            "Mufasa",
            "testrealm@host.com",
            "Circle Of Life",
            "GET",
            "/dir/index.html",
            "dcd98b7102dd2f0e8b11d0f600bfb0c093",
            "00000001",
            "0a4f113b",
            Some("auth"),
        );
        assert_eq!(r, "6629fae49393a05397450978507c4ef1");
        let p = parse_auth_params(r#"realm="testrealm@host.com", qop="auth,auth-int", nonce="abc", opaque="5ccc""#);
        assert_eq!(p["realm"], "testrealm@host.com");
        assert_eq!(p["qop"], "auth,auth-int");
        assert_eq!(p["opaque"], "5ccc");
        assert_eq!(base64(b"Aladdin:open sesame"), "QWxhZGRpbjpvcGVuIHNlc2FtZQ==");
    }

    #[test]
    fn url_userinfo_is_split_and_redacted() {
        let (u, c) = split_url("http://root:s%40cret@127.0.0.1:8080/").unwrap();
        assert_eq!(u, "http://127.0.0.1:8080");
        let c = c.unwrap();
        assert_eq!((c.user.as_str(), c.password.as_str()), ("root", "s@cret"));
        assert!(!format!("{c:?}").contains("s@cret") && !format!("{c:?}").contains("root"));
        assert_eq!(redact_url("http://root:x@h:1/a"), "http://***@h:1/a");
        let e = split_url("ftp://root:topsecret@h").unwrap_err().to_string();
        assert!(!e.contains("topsecret"), "{e}");
        let e = split_url("root:topsecret@h").unwrap_err().to_string();
        assert!(!e.contains("topsecret"), "{e}");
    }
}
