//! Options shared by several subcommands: the tracker's settings (`TrackerOpts`), the
//! sequence to read (`SeqOpts`), box parsing and JSON output.

use crate::backend::Backend;
use crate::distance::Metric;
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use crate::geometry::BBox;
use crate::sequence::Sequence;
use crate::tracker::{ImprovedConfig, Mode, Predict, TrackerConfig};
use clap::Args;
use std::path::{Path, PathBuf};

#[derive(Args, Clone)]
pub struct TrackerOpts {
    /// Features: a list (R,G,B,X,Y,Ix,Iy,Ixx,Iyy,Mag,Dir), a bit string, or `all`.
    #[arg(long, default_value = "all")]
    pub features: String,
    #[arg(long, default_value = "jbld")]
    pub distance: Metric,
    /// Grid step of candidate windows, px.
    #[arg(long, default_value_t = 2)]
    pub step: u32,
    /// Original mode: motion prediction [default: linear]. The improved mode predicts
    /// with a smoothed constant velocity (`--set velocity_gain=G`) and refuses this.
    #[arg(long)]
    pub predict: Option<Predict>,
    /// Original mode: scale factors of candidate windows, comma separated [default:
    /// 0.95,1,1.05]. The improved mode tries `--scale-steps` scales `--scale-ratio` apart
    /// and refuses this.
    #[arg(long)]
    pub scales: Option<String>,
    /// Search region size relative to the last box.
    #[arg(long, default_value_t = 2.0)]
    pub search_factor: f64,
    #[arg(long, default_value = "cpu")]
    pub backend: Backend,
    /// Tracker: `improved` (model update, parts, multi-scale, re-detection) or
    /// `original` (the original work's reference tracker). Default: improved
    /// (`follow`: improved with one scale unless `--scale-steps` is given: the loop
    /// rescales the box from the zoom).
    #[arg(long)]
    pub mode: Option<Mode>,
    /// Improved mode: accepted descriptors averaged into the model (0: fixed model).
    #[arg(long)]
    pub model_window: Option<usize>,
    /// Improved mode: part-based distance (whole box + 4 halves, worst dropped).
    #[arg(long)]
    pub parts: Option<bool>,
    /// Improved mode: number of scales tried per frame.
    #[arg(long)]
    pub scale_steps: Option<usize>,
    /// Improved mode: ratio between neighbouring scales.
    #[arg(long)]
    pub scale_ratio: Option<f64>,
    /// Lost when the match distance exceeds this multiple of the recent median.
    #[arg(long)]
    pub lost_ratio: Option<f64>,
    /// Improved mode: largest search region (x box) while re-detecting.
    #[arg(long)]
    pub max_search_factor: Option<f64>,
    /// Any improved-mode setting NAME=VALUE (repeatable), see `tracker::improved::GENES`.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub set: Vec<String>,
}

impl TrackerOpts {
    pub fn config(&self) -> Result<TrackerConfig> {
        self.config_over(ImprovedConfig::default())
    }

    /// [`Self::config`] with the improved-mode settings the options do not name taken
    /// from `improved` (a command's own defaults) instead of `ImprovedConfig::default()`.
    pub fn config_over(&self, improved: ImprovedConfig) -> Result<TrackerConfig> {
        let mode = self.mode.unwrap_or(Mode::Improved);
        if mode == Mode::Improved {
            // accepted and ignored would be worse than refused: say what applies instead
            if self.predict.is_some() {
                return Err(Error::input(
                    "--predict applies to --mode original only; the improved tracker predicts with a smoothed \
                     constant velocity (--set velocity_gain=G, 0..=1)",
                ));
            }
            if self.scales.is_some() {
                return Err(Error::input(
                    "--scales applies to --mode original only; the improved tracker tries --scale-steps N scales \
                     --scale-ratio R apart",
                ));
            }
        }
        let scales = self
            .scales
            .as_deref()
            .unwrap_or("0.95,1,1.05")
            .split(',')
            .map(|s| s.trim().parse::<f64>().map_err(|_| Error::input(format!("bad scale '{s}' in --scales"))))
            .collect::<Result<Vec<_>>>()?;
        if !(self.search_factor >= 1.0) {
            return Err(Error::input(format!("--search-factor {} must be at least 1", self.search_factor)));
        }
        let mut improved = improved;
        let named = [
            ("model_window", self.model_window.map(|v| v as f64)),
            ("parts", self.parts.map(|b| if b { 1.0 } else { 0.0 })),
            ("scale_steps", self.scale_steps.map(|v| v as f64)),
            ("scale_ratio", self.scale_ratio),
            ("lost_ratio", self.lost_ratio),
            ("max_search_factor", self.max_search_factor),
        ];
        for (n, v) in named {
            if let Some(v) = v {
                improved.set_gene(n, v).map_err(|e| Error::input(format!("--{}: {e}", n.replace('_', "-"))))?;
            }
        }
        for kv in &self.set {
            improved.set_assignment(kv)?;
        }
        let cfg = TrackerConfig {
            features: FeatureSet::parse(&self.features)?,
            metric: self.distance,
            step: self.step.max(1),
            predict: self.predict.unwrap_or(Predict::Linear),
            scales,
            search_factor: self.search_factor,
            mode,
            improved,
        };
        cfg.validate()?;
        Ok(cfg)
    }
}

#[derive(Args, Clone)]
pub struct SeqOpts {
    /// Sequence: OTB folder (img/ + groundtruth_rect.txt), folder of frames, or video.
    pub seq: PathBuf,
    /// Initial box x,y,w,h (OTB convention, 1-based); default: first ground-truth box.
    #[arg(long, allow_hyphen_values = true)]
    pub init: Option<String>,
    /// Ground-truth file (for a folder of frames or a video).
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// Use only the first N frames.
    #[arg(long)]
    pub frames: Option<usize>,
}

impl SeqOpts {
    pub fn open(&self) -> Result<(Sequence, Option<BBox>)> {
        let mut seq = Sequence::open(&self.seq)?;
        if let Some(gt) = &self.gt {
            seq = seq.with_ground_truth(gt)?;
        }
        if self.frames.is_some() {
            seq.truncate(0, self.frames);
        }
        let init = self.init.as_deref().map(parse_box).transpose()?;
        Ok((seq, init))
    }
}

pub fn parse_box(s: &str) -> Result<BBox> {
    let v: Vec<f64> = s
        .split([',', ' '])
        .filter(|p| !p.is_empty())
        .map(|p| match p.trim().parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(v) if v.is_infinite() => Err(Error::input(format!("box value '{p}' in '{s}' is not finite"))),
            _ => Err(Error::input(format!("box value '{p}' in '{s}' is not a number"))),
        })
        .collect::<Result<_>>()?;
    if v.len() != 4 {
        return Err(Error::input(format!("box '{s}' must be x,y,w,h")));
    }
    let b = BBox::new(v[0], v[1], v[2], v[3]);
    if !b.is_valid() {
        return Err(Error::input(format!("box '{s}' has zero or negative size")));
    }
    Ok(b)
}

pub fn write_json<T: serde::Serialize>(p: &Path, v: &T) -> Result<()> {
    let s = serde_json::to_string_pretty(v)?;
    std::fs::write(p, s).map_err(|e| Error::io(p, e))
}
