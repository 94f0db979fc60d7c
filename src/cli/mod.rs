//! The `covtrack` command line: argument parsing and the subcommands' glue. All the
//! work is done by the library modules; this file only reads options, calls them and
//! prints or writes their results.

pub mod calibrate;
pub mod camera;
pub mod eval;
pub mod gpu;
pub mod lab;
pub mod master;
pub mod optimise;
pub mod opts;
pub mod report;
pub mod track;

pub use opts::{parse_box, SeqOpts, TrackerOpts};

use clap::{CommandFactory, FromArgMatches, Subcommand};
use std::path::PathBuf;
use track::{BenchArgs, InterpArgs, TrackArgs};

#[derive(clap::Parser)]
#[command(name = "covtrack", version, about = "Region-covariance tracking, descriptor optimisation and PTZ control")]
pub struct Cli {
    #[command(subcommand)]
    pub cmd: Cmd,
}

#[derive(Subcommand)]
pub enum Cmd {
    /// Track a target through a sequence (OTB folder, folder of frames, or video file).
    Track(TrackArgs),
    /// Metrics of a results file against ground truth, as JSON.
    Eval {
        #[arg(long)]
        gt: PathBuf,
        #[arg(long)]
        results: PathBuf,
    },
    /// Tracking throughput of the original work's Table 1 feature sets on a sequence.
    Bench(BenchArgs),
    /// Fill a sparse annotation (every k-th frame labelled) by linear interpolation.
    AnnotateInterpolate(InterpArgs),
    /// Print the feature catalogue (names, bits, meaning).
    Features,
    /// GPU figures: per-stage kernel times, windows/s, integral bandwidth vs buffer copy.
    GpuBench(gpu::GpuBenchArgs),
    /// Track several sequences and print a per-sequence accuracy/speed table.
    EvalAll(eval::EvalAllArgs),
    /// One self-contained HTML page: success/precision plots, per-sequence table, speed,
    /// per-attribute plots, optimisation runs.
    Report(report::ReportArgs),
    /// Simulate the lab school: RGB-D recordings of walking children with ground truth.
    LabSim(lab::LabSimArgs),
    /// The master system: RGB-D recording -> people tracked on the floor with ids,
    /// streamed as JSON lines (`--emit stdout|tcp:ADDR`) and written as a track CSV.
    Master(master::MasterArgs),
    /// CLEAR MOT (MOTA, MOTP), IDF1 and identity switches of a track CSV, as JSON.
    MotEval(master::MotEvalArgs),
    /// Occupancy grid, activity, proximity and returns of a track CSV: PNGs with CSV/JSON.
    Analytics(master::AnalyticsArgs),
    #[command(flatten)]
    Opt(optimise::OptCmd),
    #[command(flatten)]
    Camera(camera::CameraCmd),
}

pub fn run(cli: Cli) -> crate::Result<()> {
    match &cli.cmd {
        Cmd::Track(a) => track::cmd_track(a),
        Cmd::Eval { gt, results } => track::cmd_eval(gt, results),
        Cmd::Bench(a) => track::cmd_bench(a),
        Cmd::AnnotateInterpolate(a) => track::cmd_interp(a),
        Cmd::Features => {
            println!("{:<4} {:<5} description", "bit", "name");
            for (i, f) in crate::features::Feature::ALL.iter().enumerate() {
                println!("{:<4} {:<5} {}", i, f.name(), f.description());
            }
            Ok(())
        }
        Cmd::GpuBench(a) => gpu::cmd_gpu_bench(a),
        Cmd::EvalAll(a) => eval::cmd_eval_all(a),
        Cmd::Report(a) => report::cmd_report(a),
        Cmd::LabSim(a) => lab::cmd_lab_sim(a),
        Cmd::Master(a) => master::cmd_master(a),
        Cmd::MotEval(a) => master::cmd_mot_eval(a),
        Cmd::Analytics(a) => master::cmd_analytics(a),
        Cmd::Opt(c) => optimise::run(c),
        Cmd::Camera(c) => camera::run(c),
    }
}

/// Entry point of the binary; returns the exit code.
pub fn main() -> i32 {
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        // Mesa (lavapipe) warns on every Vulkan instance without it. Set here, first
        // thing, while the process has one thread (setting the environment while other
        // threads may read it is unsound); library users set it themselves.
        std::env::set_var("XDG_RUNTIME_DIR", "/tmp");
    }
    let command = Cli::command();
    let matches = command.clone().get_matches();
    let mut cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    // `optimize --resume` refuses the options it cannot apply: it needs to know which
    // were given, not only their values (a default and a given value look the same)
    if let (Cmd::Opt(optimise::OptCmd::Optimize(a)), Some(("optimize", sub)), Some(opt)) =
        (&mut cli.cmd, matches.subcommand(), command.find_subcommand("optimize"))
    {
        a.given = opt
            .get_arguments()
            .map(|arg| arg.get_id().as_str())
            .filter(|id| sub.value_source(id) == Some(clap::parser::ValueSource::CommandLine))
            .map(String::from)
            .collect();
    }
    crate::init_thread_pool();
    match run(cli) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {e}");
            1
        }
    }
}
