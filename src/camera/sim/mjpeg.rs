//! The MJPEG stream body (`mjpg/video.cgi`), produced as it is read, with the stall fault.

use std::io::Read;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::head::State;
use super::http::lock;

/// The body of an MJPEG stream, produced as it is read.
pub(super) struct MjpegReader {
    pub(super) st: Arc<Mutex<State>>,
    pub(super) stop: Arc<AtomicBool>,
    pub(super) buf: Vec<u8>,
    pub(super) pos: usize,
    pub(super) sent: usize,
    pub(super) stall: Option<usize>,
    pub(super) real: bool,
    pub(super) period: f64,
    pub(super) last: Option<Instant>,
    pub(super) ended: bool,
}

impl Read for MjpegReader {
    fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
        if self.pos >= self.buf.len() {
            if self.ended || self.stop.load(Ordering::SeqCst) {
                return Ok(0);
            }
            if self.stall.is_some_and(|n| self.sent >= n) {
                // stop sending but keep the connection open for a while
                let until = Instant::now() + Duration::from_secs(20);
                while Instant::now() < until && !self.stop.load(Ordering::SeqCst) {
                    std::thread::sleep(Duration::from_millis(50));
                }
                return Ok(0);
            }
            if self.real {
                if let Some(l) = self.last {
                    let wait = self.period - l.elapsed().as_secs_f64();
                    if wait > 0.0 {
                        std::thread::sleep(Duration::from_secs_f64(wait));
                    }
                }
                self.last = Some(Instant::now());
            }
            let (jpeg, hs, last) = {
                let mut s = lock(&self.st);
                let (j, h) = s.image().map_err(|e| std::io::Error::other(e.to_string()))?;
                let last = h.iter().any(|(k, v)| k == "X-Sim-Last" && v == "1") && !self.real;
                (j, h, last)
            };
            let mut part =
                format!("--simboundary\r\nContent-Type: image/jpeg\r\nContent-Length: {}\r\n", jpeg.len()).into_bytes();
            for (k, v) in hs {
                part.extend_from_slice(format!("{k}: {v}\r\n").as_bytes());
            }
            part.extend_from_slice(b"\r\n");
            part.extend_from_slice(&jpeg);
            part.extend_from_slice(b"\r\n");
            if last {
                part.extend_from_slice(b"--simboundary--\r\n");
                self.ended = true;
            }
            self.buf = part;
            self.pos = 0;
            self.sent += 1;
        }
        let n = out.len().min(self.buf.len() - self.pos);
        out[..n].copy_from_slice(&self.buf[self.pos..self.pos + n]);
        self.pos += n;
        Ok(n)
    }
}
