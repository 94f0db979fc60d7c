//! `covtrack gpu-bench`: options parsed and handed to [`crate::gpu::bench`].

use crate::error::Result;
use crate::gpu::bench::{run, BenchOptions};

#[derive(clap::Args, Clone)]
pub struct GpuBenchArgs {
    /// Frame size WxH (synthetic, deterministic noise + gradients).
    #[arg(long, default_value = "640x480")]
    pub frame: String,
    /// Region sides in px (square search regions = 2x the box), comma separated.
    #[arg(long, default_value = "64,128,256")]
    pub regions: String,
    /// Candidate grid step, px.
    #[arg(long, default_value_t = 1)]
    pub step: u32,
    /// Repetitions per case (best is reported).
    #[arg(long, default_value_t = 3)]
    pub repeat: usize,
    /// Only these feature sets (Table 1 names, comma separated); default all five.
    #[arg(long)]
    pub sets: Option<String>,
    #[arg(long)]
    pub json: Option<std::path::PathBuf>,
}

pub fn cmd_gpu_bench(a: &GpuBenchArgs) -> Result<()> {
    run(&BenchOptions {
        frame: a.frame.clone(),
        regions: a.regions.clone(),
        step: a.step,
        repeat: a.repeat,
        sets: a.sets.clone(),
        json: a.json.clone(),
    })
}
