//! What an evaluated chromosome is: a [`Record`] (cost and accuracy measurements,
//! aggregated over the study's sequences), and the two minimised objectives picked from
//! it ([`Objectives`]: which accuracy, which cost).

use crate::features::FeatureSet;
use serde::{Deserialize, Serialize};
use std::str::FromStr;

/// Which accuracy objective is minimised.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum AccuracyKind {
    /// 1 - success AUC (IoU based; penalises collapsed boxes)
    #[default]
    Iou,
    /// mean centre location error, px (the original work's objective)
    Cle,
}

/// Which cost objective is minimised.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum CostMode {
    /// measured standalone per-frame tracking time, ms (median of repeats on sampled frames)
    Measured,
    /// counted work per frame: candidates x d^2 + region pixels x d(d+1)/2 (deterministic)
    Counted,
    /// MCT from a linear model fitted to the MCTs measured for some genotypes (the first
    /// ones, then one in several; see [`super::cost_model`]); the final front is measured
    #[default]
    Calibrated,
}

impl CostMode {
    /// The cost is an MCT in ms (measured or modelled).
    pub fn is_mct(self) -> bool {
        matches!(self, CostMode::Measured | CostMode::Calibrated)
    }
}

/// Where a record's MCT comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum MctSource {
    /// not measured (counted cost mode, or no step could be timed): `mct_ms` is NaN
    #[default]
    None,
    /// measured (`scoring::measure_mct`)
    Measured,
    /// predicted by the calibrated cost model
    Model,
}

impl MctSource {
    pub fn name(self) -> &'static str {
        match self {
            MctSource::None => "none",
            MctSource::Measured => "measured",
            MctSource::Model => "model",
        }
    }
}

impl FromStr for AccuracyKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        <AccuracyKind as clap::ValueEnum>::from_str(s, true)
    }
}

/// One evaluated chromosome; every value is the mean over the study's sequences.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Record {
    pub set: FeatureSet,
    /// standalone per-frame tracking time, ms (NaN when not measured)
    pub mct_ms: f64,
    /// whether `mct_ms` was measured or predicted
    #[serde(default)]
    pub mct_src: MctSource,
    /// counted work units per tracked frame
    pub work: f64,
    /// mean centre location error, px
    pub cle: f64,
    /// precision at 20 px
    pub p20: f64,
    /// success AUC
    pub auc: f64,
    /// the last box is below a quarter of the initial box's area on some sequence
    pub collapsed: bool,
    /// last box area / initial box area (smallest over sequences)
    pub final_area_ratio: f64,
}

/// Picks the two minimised objectives (cost, accuracy) from records.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct Objectives {
    pub accuracy: AccuracyKind,
    pub cost: CostMode,
}

impl Objectives {
    pub fn cost(&self, r: &Record) -> f64 {
        match self.cost {
            CostMode::Measured | CostMode::Calibrated => r.mct_ms,
            CostMode::Counted => r.work,
        }
    }
    pub fn accuracy(&self, r: &Record) -> f64 {
        match self.accuracy {
            AccuracyKind::Iou => 1.0 - r.auc,
            AccuracyKind::Cle => r.cle,
        }
    }
    /// `[cost, accuracy]`, non-finite values replaced by a large finite number so that
    /// sorting and dominance stay total.
    pub fn point(&self, r: &Record) -> [f64; 2] {
        let fix = |v: f64| if v.is_finite() { v } else { 1e300 };
        [fix(self.cost(r)), fix(self.accuracy(r))]
    }
    pub fn cost_label(&self) -> &'static str {
        match self.cost {
            CostMode::Measured | CostMode::Calibrated => "MCT, ms/frame",
            CostMode::Counted => "work units/frame",
        }
    }
    pub fn accuracy_label(&self) -> &'static str {
        match self.accuracy {
            AccuracyKind::Iou => "1 - success AUC",
            AccuracyKind::Cle => "mean centre error, px",
        }
    }
}
