//! HTTP authentication of the simulator (Digest with qop=auth, or Basic).

use super::head::State;
use super::http::{header, text};

pub(super) fn authorised(
    req: &tiny_http::Request,
    s: &State,
) -> std::result::Result<(), tiny_http::Response<std::io::Cursor<Vec<u8>>>> {
    let Some((user, pass)) = s.cfg.auth.clone() else { return Ok(()) };
    let realm = "AXIS_SIM";
    let challenge = if s.cfg.basic_auth {
        format!("Basic realm=\"{realm}\"")
    } else {
        format!("Digest realm=\"{realm}\", nonce=\"{}\", qop=\"auth\", algorithm=MD5", s.nonce)
    };
    let deny = || Err(text(401, "Unauthorized").with_header(header("WWW-Authenticate", &challenge)));
    let Some(h) = req.headers().iter().find(|h| h.field.equiv("Authorization")) else { return deny() };
    let v = h.value.as_str();
    let (scheme, params) = v.split_once(' ').unwrap_or((v, ""));
    if s.cfg.basic_auth {
        if scheme.eq_ignore_ascii_case("basic") && params.trim() == basic_token(&user, &pass) {
            return Ok(());
        }
        return deny();
    }
    if !scheme.eq_ignore_ascii_case("digest") {
        return deny();
    }
    let p = crate::camera::vapix::parse_auth_params(params);
    let get = |k: &str| p.get(k).map(String::as_str).unwrap_or("");
    if get("username") != user || get("realm") != realm || get("nonce") != s.nonce || get("uri") != req.url() {
        return deny();
    }
    let qop = p.get("qop").map(String::as_str);
    let expect = crate::camera::vapix::digest_response(
        &user,
        realm,
        &pass,
        req.method().as_str(),
        req.url(),
        &s.nonce,
        get("nc"),
        get("cnonce"),
        qop,
    );
    if get("response") == expect {
        Ok(())
    } else {
        deny()
    }
}

pub(super) fn basic_token(u: &str, p: &str) -> String {
    // same encoding the client uses
    crate::camera::vapix::base64(format!("{u}:{p}").as_bytes())
}
