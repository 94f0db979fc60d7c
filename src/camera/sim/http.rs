//! Small HTTP reply helpers shared by the simulator's request handlers.

use super::head::State;
use std::sync::{Arc, Mutex};

pub(super) fn text(code: u16, body: &str) -> tiny_http::Response<std::io::Cursor<Vec<u8>>> {
    tiny_http::Response::from_string(body).with_status_code(code).with_header(header("Content-Type", "text/plain"))
}

pub(super) fn header(k: &str, v: &str) -> tiny_http::Header {
    tiny_http::Header::from_bytes(k.as_bytes(), v.as_bytes()).expect("valid header")
}

pub(super) fn lock(st: &Arc<Mutex<State>>) -> std::sync::MutexGuard<'_, State> {
    st.lock().unwrap_or_else(|e| e.into_inner())
}
