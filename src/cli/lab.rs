//! `covtrack lab-sim`: options parsed into [`crate::lab::RecordOptions`] and handed to
//! [`crate::lab::record`], with a progress bar and a one-line summary.

use std::path::PathBuf;

use crate::error::Result;
use crate::lab::{record, DepthModel, RecordOptions, RgbFormat, WorldSettings};

#[derive(clap::Args, Clone, Debug)]
pub struct LabSimArgs {
    /// Children in the room (2 to 12; children 1 and 2 wear the same clothes and cross).
    #[arg(long, default_value_t = 4)]
    pub people: usize,
    /// RGB-D sensors (1 to 8: corners first, then wall middles, 2.2 m up).
    #[arg(long, default_value_t = 2)]
    pub sensors: usize,
    #[arg(long, default_value_t = 600)]
    pub frames: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
    /// The child the ground truth follows (1-based id).
    #[arg(long, default_value_t = 1)]
    pub target: u16,
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    #[arg(long, default_value_t = 640)]
    pub width: u32,
    #[arg(long, default_value_t = 480)]
    pub height: u32,
    /// Colour frames as JPEG (the default).
    #[arg(long, conflicts_with = "png")]
    pub jpg: bool,
    /// Colour frames as PNG.
    #[arg(long)]
    pub png: bool,
    #[arg(long, default_value_t = 90)]
    pub jpeg_quality: u8,
    /// Depth without noise and holes (quantisation and range kept).
    #[arg(long)]
    pub noise_free: bool,
}

pub fn cmd_lab_sim(a: &LabSimArgs) -> Result<()> {
    let opts = RecordOptions {
        world: WorldSettings { seed: a.seed, people: a.people, frames: a.frames, fps: a.fps, ..Default::default() },
        sensors: a.sensors,
        width: a.width,
        height: a.height,
        target: a.target,
        rgb: if a.png { RgbFormat::Png } else { RgbFormat::Jpeg },
        jpeg_quality: a.jpeg_quality,
        model: if a.noise_free { DepthModel::noise_free() } else { DepthModel::kinect_v1() },
    };
    opts.check()?;
    let pb = crate::progress_bar(Some(a.frames as u64), "lab-sim");
    let summary = record(&opts, &a.out, &|n| pb.set_position(n))?;
    pb.finish_and_clear();
    println!(
        "wrote {} frames x {} sensors to {} in {:.1} s ({:.1} frames/s per sensor, writing included); target {} labelled in {:?} frames",
        summary.frames,
        summary.sensors,
        a.out.display(),
        summary.seconds,
        summary.frames as f64 / summary.seconds.max(1e-9),
        a.target,
        summary.labelled
    );
    Ok(())
}
