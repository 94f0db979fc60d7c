//! HTTP authentication of the simulator (Digest with qop=auth, or Basic).
//!
//! Digest nonces are random per process (not derived from the seed), each challenge
//! issues a fresh one, and each is good for `nonce_uses` requests or
//! `nonce_lifetime_s` seconds; after that a correct response is answered 401 with
//! `stale=true` and a new nonce (the client recomputes without asking for the
//! password again). The nonce count `nc` must grow with every request under a nonce,
//! so a captured `Authorization` header does not replay.

use super::head::State;
use super::http::{header, text};
use super::nonce::Nonces;

const REALM: &str = "AXIS_SIM";
type Denied = tiny_http::Response<std::io::Cursor<Vec<u8>>>;

pub(super) fn authorised(req: &tiny_http::Request, s: &mut State) -> std::result::Result<(), Denied> {
    let Some((user, pass)) = s.cfg.auth.clone() else { return Ok(()) };
    let basic = s.cfg.basic_auth;
    let (max_uses, lifetime) = (s.cfg.nonce_uses.max(1), s.cfg.nonce_lifetime_s);
    let Some(h) = req.headers().iter().find(|h| h.field.equiv("Authorization")) else {
        return deny(&mut s.nonces, basic, false);
    };
    let v = h.value.as_str();
    let (scheme, params) = v.split_once(' ').unwrap_or((v, ""));
    if basic {
        if scheme.eq_ignore_ascii_case("basic") && params.trim() == basic_token(&user, &pass) {
            return Ok(());
        }
        return deny(&mut s.nonces, basic, false);
    }
    if !scheme.eq_ignore_ascii_case("digest") {
        return deny(&mut s.nonces, basic, false);
    }
    let p = crate::camera::vapix::parse_auth_params(params);
    let get = |k: &str| p.get(k).map(String::as_str).unwrap_or("");
    if get("username") != user || get("realm") != REALM || get("uri") != req.url() || get("qop") != "auth" {
        return deny(&mut s.nonces, basic, false);
    }
    let nonce = get("nonce").to_string();
    let expect = crate::camera::vapix::digest_response(
        &user,
        REALM,
        &pass,
        req.method().as_str(),
        req.url(),
        &nonce,
        get("nc"),
        get("cnonce"),
        Some("auth"),
    );
    if get("response") != expect {
        return deny(&mut s.nonces, basic, false);
    }
    let Ok(nc) = u64::from_str_radix(get("nc"), 16) else { return deny(&mut s.nonces, basic, false) };
    let Some(info) = s.nonces.map.get_mut(&nonce) else {
        // the password was right, the nonce is not ours (any more): ask again, stale
        return deny(&mut s.nonces, basic, true);
    };
    if nc <= info.max_nc {
        // a replayed (or reordered) request
        return deny(&mut s.nonces, basic, false);
    }
    if info.uses >= max_uses || info.issued.elapsed().as_secs_f64() > lifetime {
        s.nonces.map.remove(&nonce);
        return deny(&mut s.nonces, basic, true);
    }
    info.max_nc = nc;
    info.uses += 1;
    Ok(())
}

fn deny(nonces: &mut Nonces, basic: bool, stale: bool) -> std::result::Result<(), Denied> {
    let challenge = if basic {
        format!("Basic realm=\"{REALM}\"")
    } else {
        let n = nonces.issue();
        format!(
            "Digest realm=\"{REALM}\", nonce=\"{n}\", qop=\"auth\", algorithm=MD5{}",
            if stale { ", stale=true" } else { "" }
        )
    };
    Err(text(401, "Unauthorized").with_header(header("WWW-Authenticate", &challenge)))
}

pub(super) fn basic_token(u: &str, p: &str) -> String {
    // same encoding the client uses
    crate::camera::vapix::base64(format!("{u}:{p}").as_bytes())
}
