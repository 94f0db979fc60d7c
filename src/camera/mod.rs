//! PTZ cameras: the [`Camera`] interface ([`ptz`]), its VAPIX HTTP implementation
//! ([`vapix`], replies parsed by [`reply`]), the camera geometry ([`geometry`]: intrinsics
//! per zoom, pixel <-> pan/tilt, DLT pose, look-up table) and the procedures that measure
//! it ([`calibrate`]), a simulated PTZ camera served over real HTTP ([`sim`]), closed-loop
//! following ([`follow`]), master input ([`master`]) and preset planning ([`presets`]).
//! The command line for all of it is `crate::cli::camera`.

pub mod calibrate;
pub mod follow;
pub mod geometry;
pub mod master;
pub mod presets;
pub mod ptz;
pub mod reply;
pub mod sim;
pub mod vapix;

pub use ptz::{Camera, FrameStream, PtzLimits, PtzPosition, SimTruth, Snapshot};
