//! The HTTP server: start and stop, request dispatch by path, latency and hang faults.

use crate::camera::ptz::PtzPosition;
use crate::error::{Error, Result};
use rand::Rng;
use std::io::Read;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::auth::authorised;
use super::commands::{form_params, ptz, Broken};
use super::config::{Clock, Faults, SimConfig};
use super::head::{uniform, State};
use super::http::{header, lock, text};
use super::mjpeg::MjpegReader;

/// A running simulator; stops when dropped.
pub struct SimHandle {
    pub(super) server: Arc<tiny_http::Server>,
    pub(super) state: Arc<Mutex<State>>,
    pub(super) stop: Arc<AtomicBool>,
    pub(super) thread: Option<std::thread::JoinHandle<()>>,
    pub(super) addr: std::net::SocketAddr,
}

impl SimHandle {
    pub fn addr(&self) -> std::net::SocketAddr {
        self.addr
    }
    /// `http://ADDR` (no credentials).
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }
    /// True head position now.
    pub fn true_position(&self) -> PtzPosition {
        let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        s.sync_real();
        s.pos
    }
    /// (commands received, commands dropped by fault injection)
    pub fn command_counts(&self) -> (u64, u64) {
        let s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        (s.commands, s.dropped)
    }
    /// Changes the faults of the running simulator.
    pub fn set_faults(&self, f: Faults) {
        self.state.lock().unwrap_or_else(|e| e.into_inner()).cfg.faults = f;
    }
    /// Serves until the process ends.
    pub fn wait(mut self) {
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for SimHandle {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        self.server.unblock();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Starts the simulator on `listen` (port 0 = ephemeral).
pub fn start(cfg: SimConfig, listen: &str) -> Result<SimHandle> {
    if !(cfg.fps > 0.0)
        || !(cfg.hfov1 > 0.0 && cfg.hfov1 < 179.0)
        || !(cfg.world_hfov > 0.0 && cfg.world_hfov < 179.0)
        || !(cfg.max_mag >= 1.0)
        || !(cfg.max_speed > 0.0)
    {
        return Err(Error::input(
            "simulator: fps, FOVs (0..179), max magnification (>= 1) and speed (> 0) must be valid",
        ));
    }
    let listener =
        std::net::TcpListener::bind(listen).map_err(|e| Error::input(format!("cannot listen on {listen}: {e}")))?;
    // accepted connections inherit TCP_NODELAY from the listening socket (Linux, the
    // BSDs, Windows): without it a reply written as headers then body waits for the
    // client's delayed ACK on a kept-alive connection (~40 ms per request)
    set_nodelay(&listener);
    let server = tiny_http::Server::from_listener(listener, None)
        .map_err(|e| Error::input(format!("cannot listen on {listen}: {e}")))?;
    let addr = server.server_addr().to_ip().ok_or_else(|| Error::input(format!("{listen} is not an IP address")))?;
    let server = Arc::new(server);
    let state = Arc::new(Mutex::new(State::new(cfg)));
    let stop = Arc::new(AtomicBool::new(false));
    let (srv, st, sp) = (server.clone(), state.clone(), stop.clone());
    let thread = std::thread::spawn(move || {
        for req in srv.incoming_requests() {
            if sp.load(Ordering::SeqCst) {
                break;
            }
            let (st, sp) = (st.clone(), sp.clone());
            std::thread::spawn(move || handle(req, st, sp));
        }
    });
    Ok(SimHandle { server, state, stop, thread: Some(thread), addr })
}

/// Sets TCP_NODELAY on a socket (a listening one: accepted sockets inherit it).
fn set_nodelay(l: &std::net::TcpListener) {
    #[cfg(unix)]
    {
        use std::os::fd::{AsRawFd, FromRawFd};
        // SAFETY: the fd stays owned by `l`; the borrowed TcpStream is never dropped
        // (ManuallyDrop), it only issues setsockopt(IPPROTO_TCP, TCP_NODELAY) on it
        let s = std::mem::ManuallyDrop::new(unsafe { std::net::TcpStream::from_raw_fd(l.as_raw_fd()) });
        let _ = s.set_nodelay(true);
    }
    #[cfg(windows)]
    {
        use std::os::windows::io::{AsRawSocket, FromRawSocket};
        // SAFETY: as above
        let s = std::mem::ManuallyDrop::new(unsafe { std::net::TcpStream::from_raw_socket(l.as_raw_socket()) });
        let _ = s.set_nodelay(true);
    }
}

pub(super) fn handle(mut req: tiny_http::Request, st: Arc<Mutex<State>>, stop: Arc<AtomicBool>) {
    let (latency, hang, path, query) = {
        let mut s = lock(&st);
        let f = s.cfg.faults.clone();
        let lat = uniform(&mut s.rng, f.latency_ms);
        let hang = f.hang_prob > 0.0 && s.rng.gen_bool(f.hang_prob.min(1.0));
        let url = req.url().to_string();
        let (path, query) =
            url.split_once('?').map(|(a, b)| (a.to_string(), b.to_string())).unwrap_or((url.clone(), String::new()));
        if let Err(resp) = authorised(&req, &mut s) {
            drop(s);
            let _ = req.respond(resp);
            return;
        }
        (lat, hang, path, query)
    };
    // VAPIX takes the parameters in the query string or as a form-encoded POST body
    let body = match *req.method() {
        tiny_http::Method::Get | tiny_http::Method::Head => String::new(),
        tiny_http::Method::Post => {
            let ctype = req
                .headers()
                .iter()
                .find(|h| h.field.equiv("Content-Type"))
                .map(|h| h.value.as_str().to_ascii_lowercase())
                .unwrap_or_default();
            if !ctype.is_empty() && !ctype.starts_with("application/x-www-form-urlencoded") {
                let _ = req.respond(text(
                    415,
                    &format!("Error: POST body must be application/x-www-form-urlencoded, not '{ctype}'\n"),
                ));
                return;
            }
            let mut b = String::new();
            if req.as_reader().take(1 << 20).read_to_string(&mut b).is_err() {
                let _ = req.respond(text(400, "Error: unreadable POST body\n"));
                return;
            }
            b
        }
        _ => {
            let _ = req.respond(text(405, "Error: method not allowed (GET or POST)\n"));
            return;
        }
    };
    if hang {
        // hold the connection without answering, then close it
        let until = Instant::now() + Duration::from_secs(10);
        while Instant::now() < until && !stop.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(50));
        }
        return;
    }
    if latency > 0.0 {
        std::thread::sleep(Duration::from_secs_f64(latency / 1e3));
    }
    let mut params = form_params(&query);
    params.extend(form_params(&body));
    match path.as_str() {
        "/axis-cgi/com/ptz.cgi" => {
            let r = ptz(&st, &params);
            let _ = match r {
                Ok(Some(body)) => req.respond(text(200, &body)),
                Ok(None) => req.respond(tiny_http::Response::empty(204)),
                Err((code, msg)) => req.respond(text(code, &format!("Error: {msg}\n"))),
            };
        }
        "/axis-cgi/jpg/image.cgi" => {
            let r = {
                let mut s = lock(&st);
                let trunc = s.cfg.faults.truncate_prob > 0.0 && {
                    let p = s.cfg.faults.truncate_prob.min(1.0);
                    s.rng.gen_bool(p)
                };
                s.image().map(|x| (x, trunc))
            };
            match r {
                Ok(((jpeg, hs), trunc)) => {
                    let n = jpeg.len();
                    // a truncated reply: half the bytes, then the connection breaks
                    let body: Box<dyn Read + Send> = if trunc {
                        Box::new(std::io::Cursor::new(jpeg[..n / 2].to_vec()).chain(Broken))
                    } else {
                        Box::new(std::io::Cursor::new(jpeg))
                    };
                    let mut resp = tiny_http::Response::new(
                        tiny_http::StatusCode(200),
                        vec![header("Content-Type", "image/jpeg")],
                        body,
                        Some(n),
                        None,
                    );
                    for (k, v) in hs {
                        resp.add_header(header(&k, &v));
                    }
                    let _ = req.respond(resp);
                }
                Err(e) => {
                    let _ = req.respond(text(500, &format!("Error: {e}\n")));
                }
            }
        }
        "/axis-cgi/mjpg/video.cgi" => {
            let (stall, real, fps) = {
                let s = lock(&st);
                (s.cfg.faults.stream_stall_after, s.cfg.clock == Clock::Real, s.cfg.fps)
            };
            let reader = MjpegReader {
                st: st.clone(),
                stop: stop.clone(),
                buf: Vec::new(),
                pos: 0,
                sent: 0,
                stall,
                real,
                period: 1.0 / fps,
                last: None,
                ended: false,
            };
            let resp = tiny_http::Response::new(
                tiny_http::StatusCode(200),
                vec![header("Content-Type", "multipart/x-mixed-replace; boundary=simboundary")],
                reader,
                None,
                None,
            );
            let _ = req.respond(resp);
        }
        _ => {
            let _ = req.respond(text(404, "Not Found\n"));
        }
    }
}
