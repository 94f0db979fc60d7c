//! `covtrack master` (recording -> tracks, JSON lines streamed), `covtrack mot-eval`
//! (CLEAR MOT and IDF1 of a track file) and `covtrack analytics` (occupancy, activity,
//! proximity, returns): options to [`crate::master`] calls and their output.

use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use crate::error::{Error, Result};
use crate::master::analytics::{room_of, write_all, AnalyticsConfig};
use crate::master::mot::{evaluate, id_mapping};
use crate::master::tracks::{format_tracks, read_tracks};
use crate::master::{run_recording, MasterConfig, Recording};

#[derive(clap::Args, Clone, Debug)]
pub struct MasterArgs {
    /// Recording folder(s) with sensorK/ folders (a lab-sim recording); several are run
    /// one after another, each with its own tracks.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Track CSV (frame,id,x,y,z,height); with several folders, DIR's name is prefixed.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Stream targets as JSON lines: `stdout` or `tcp:HOST:PORT` (connects to a listener,
    /// e.g. `follow --master tcp:...`).
    #[arg(long)]
    pub emit: Option<String>,
    /// Summary JSON (speed, settings, and MOT metrics when world_tracks.csv is beside).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Only the first N frames.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Pace the frames at the recording's fps (as live sensors would deliver them).
    #[arg(long)]
    pub realtime: bool,
    /// Use every STRIDE-th pixel (default 2 for frames over 320 px wide, else 1).
    #[arg(long)]
    pub stride: Option<usize>,
    /// Weight of the covariance-descriptor distance in the association cost.
    #[arg(long)]
    pub lambda: Option<f64>,
    /// Do not split clusters holding several tracks' predictions.
    #[arg(long)]
    pub no_split: bool,
    /// Settings as JSON (a `MasterConfig`, fields left out keep their defaults; the
    /// summary JSON shows them all); the options above override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Also write every frame's clusters as CSV (frame,x,y,z,top,points), for diagnosis.
    #[arg(long)]
    pub detections: Option<PathBuf>,
}

#[derive(clap::Args, Clone, Debug)]
pub struct MotEvalArgs {
    /// Ground truth (world_tracks.csv).
    #[arg(long)]
    pub gt: PathBuf,
    /// Tracks (covtrack master --out).
    #[arg(long)]
    pub tracks: PathBuf,
    /// Floor-plane distance (metres) under which a track matches a person.
    #[arg(long, default_value_t = 0.5)]
    pub threshold: f64,
}

#[derive(clap::Args, Clone, Debug)]
pub struct AnalyticsArgs {
    /// Track CSV (frame,id,x,y,z,height).
    pub tracks: PathBuf,
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Ground truth to compare the occupancy grid with.
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// world.json of the recording (room size, fps).
    #[arg(long)]
    pub room: Option<PathBuf>,
    /// Grid cell side (metres).
    #[arg(long, default_value_t = 0.5)]
    pub cell: f64,
    /// Proximity radius (metres).
    #[arg(long, default_value_t = 1.0)]
    pub radius: f64,
    /// Frames per second of the tracks (world.json's when --room is given).
    #[arg(long)]
    pub fps: Option<f64>,
}

enum Sink {
    Stdout,
    Tcp(std::io::BufWriter<std::net::TcpStream>),
}

fn connect(addr: &str) -> Result<std::net::TcpStream> {
    let t = Instant::now();
    loop {
        match std::net::TcpStream::connect(addr) {
            Ok(s) => return Ok(s),
            Err(e) if t.elapsed() > Duration::from_secs(30) => {
                return Err(Error::input(format!("--emit tcp:{addr}: cannot connect: {e}")))
            }
            Err(_) => std::thread::sleep(Duration::from_millis(100)),
        }
    }
}

pub fn cmd_master(a: &MasterArgs) -> Result<()> {
    let mut sink = match a.emit.as_deref() {
        None => None,
        Some("stdout") => Some(Sink::Stdout),
        Some(s) if s.starts_with("tcp:") => Some(Sink::Tcp(std::io::BufWriter::new(connect(&s[4..])?))),
        Some(s) => return Err(Error::input(format!("--emit '{s}' must be stdout or tcp:HOST:PORT"))),
    };
    let mut summaries = Vec::new();
    for dir in &a.dirs {
        let rec = Recording::open(dir)?;
        let width = rec.sensors[0].calib.intrinsics.width;
        let mut cfg = match &a.config {
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|e| Error::io(p, e))?;
                serde_json::from_str::<MasterConfig>(&text)
                    .map_err(|e| Error::file(p, Some(e.line()), format!("not a master configuration: {e}")))?
            }
            None => MasterConfig { stride: if width > 320 { 2 } else { 1 }, ..Default::default() },
        };
        if a.no_split {
            cfg.split = false;
        }
        if let Some(s) = a.stride {
            cfg.stride = s;
        }
        if let Some(l) = a.lambda {
            cfg.tracker.lambda = l;
        }
        let stdout = std::io::stdout();
        let mut dets = String::from("frame,x,y,z,top,points\n");
        let keep_dets = a.detections.is_some();
        let mut emit = |r: &crate::master::FrameResult| -> Result<()> {
            if keep_dets {
                for d in &r.detections {
                    dets.push_str(&format!("{},{:.4},{:.4},{:.4},{:.4},{}\n", r.frame, d.x, d.y, d.z, d.top, d.n));
                }
            }
            let Some(sink) = sink.as_mut() else { return Ok(()) };
            let mut text = String::new();
            for t in &r.targets {
                text.push_str(&serde_json::to_string(t)?);
                text.push('\n');
            }
            match sink {
                Sink::Stdout => {
                    let mut o = stdout.lock();
                    o.write_all(text.as_bytes()).and_then(|_| o.flush())
                }
                Sink::Tcp(w) => w.write_all(text.as_bytes()).and_then(|_| w.flush()),
            }
            .map_err(|e| Error::Output(format!("--emit: {e}")))
        };
        let (summary, rows) = run_recording(&rec, cfg, a.frames, a.realtime, &mut emit)?;
        if let Some(p) = &a.detections {
            std::fs::write(p, &dets).map_err(|e| Error::io(p, e))?;
        }
        if let Some(out) = &a.out {
            let path = if a.dirs.len() > 1 {
                let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                out.with_file_name(format!("{name}_{}", out.file_name().unwrap_or_default().to_string_lossy()))
            } else {
                out.clone()
            };
            std::fs::write(&path, format_tracks(&rows)).map_err(|e| Error::io(&path, e))?;
        }
        let mot = match rec.ground_truth() {
            Some(gt) => {
                let g: Vec<_> = read_tracks(&gt)?.into_iter().filter(|r| r.frame <= summary.frames).collect();
                Some(evaluate(&g, &rows, 0.5))
            }
            None => None,
        };
        eprintln!(
            "master {}: {} frames x {} sensors ({}x{}) at {:.1} frames/s ({:.1} ms/frame of processing, decoding on a second thread), {} ids{}",
            dir.display(),
            summary.frames,
            summary.sensors,
            summary.width,
            summary.height,
            summary.fps,
            summary.process_ms,
            summary.ids,
            mot.as_ref()
                .map(|m| format!(
                    "; MOTA {:.3} MOTP {:.3} m IDF1 {:.3} IDSW {}",
                    m.mota, m.motp, m.idf1, m.id_switches
                ))
                .unwrap_or_default()
        );
        summaries.push(serde_json::json!({ "run": summary, "mot": mot }));
    }
    if let Some(j) = &a.json {
        let v = if summaries.len() == 1 { summaries.remove(0) } else { serde_json::Value::Array(summaries) };
        std::fs::write(j, serde_json::to_string_pretty(&v)? + "\n").map_err(|e| Error::io(j, e))?;
    }
    Ok(())
}

pub fn cmd_mot_eval(a: &MotEvalArgs) -> Result<()> {
    if !(a.threshold > 0.0) {
        return Err(Error::input(format!("--threshold {}: must be positive (metres)", a.threshold)));
    }
    let gt = read_tracks(&a.gt)?;
    let hyp = read_tracks(&a.tracks)?;
    let mut out = serde_json::to_value(evaluate(&gt, &hyp, a.threshold))?;
    // which track id each person got: the id `follow --target-id` takes for that child
    let ids: serde_json::Map<String, serde_json::Value> =
        id_mapping(&gt, &hyp, a.threshold).into_iter().map(|(g, h)| (g.to_string(), h.into())).collect();
    out["track_id_of"] = ids.into();
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}

pub fn cmd_analytics(a: &AnalyticsArgs) -> Result<()> {
    let mut cfg = AnalyticsConfig { cell: a.cell, radius: a.radius, ..Default::default() };
    if !(a.cell > 0.0) || !(a.radius > 0.0) {
        return Err(Error::input("--cell and --radius must be positive (metres)"));
    }
    if let Some(r) = &a.room {
        let (room, fps) = room_of(r)?;
        cfg.room = room;
        cfg.fps = fps;
    }
    if let Some(f) = a.fps {
        cfg.fps = f;
    }
    let rows = read_tracks(&a.tracks)?;
    let gt = a.gt.as_ref().map(|g| read_tracks(g)).transpose()?;
    let s = write_all(&rows, gt.as_deref(), &cfg, &a.out)?;
    println!("{}", serde_json::to_string_pretty(&s)?);
    Ok(())
}
