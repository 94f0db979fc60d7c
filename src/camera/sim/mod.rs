//! Simulated PTZ camera served over real HTTP (the VAPIX subset of [`super::vapix`],
//! with Digest or Basic auth). Its "world" is a still image or a tracking sequence
//! played as the wide view (in real time, or one world frame per served image with
//! `Clock::Step`, which makes runs reproducible), or a `lab-sim` recording's 3D room. The
//! view is rendered from pan/tilt/zoom with a pinhole model (world = the image plane of a
//! camera at pan = tilt = 0 with horizontal FOV `world_hfov`; a lab room is ray cast from
//! the head's pose on its mount); the head moves at finite speed; faults are injected as
//! configured from a seeded RNG: per-command offset error, variable stop delay after
//! continuous moves, zoom repeatability error, request latency, dropped commands,
//! unanswered requests, truncated images, garbled position replies, a stalling stream.
//! Served images carry `X-Sim-*` headers with the truth (world frame, true position,
//! ground-truth box projected into the view).

mod auth;
mod commands;
mod config;
mod head;
mod http;
mod mjpeg;
mod nonce;
mod server;

pub use config::{Clock, Faults, LabScene, SimConfig, World};
pub use server::{start, SimHandle};
