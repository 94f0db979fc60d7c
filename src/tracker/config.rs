//! Settings of a tracker ([`TrackerConfig`]): the descriptor, metric, search step and
//! region, which mode runs ([`Mode`]), the original mode's motion predictor
//! ([`Predict`]) and scales, and the improved mode's settings ([`ImprovedConfig`]).

use super::improved::config::ImprovedConfig;
use crate::distance::Metric;
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use serde::{Deserialize, Serialize};
use std::str::FromStr;

/// Motion predictor of the original mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Predict {
    /// no motion model: search around the last centre
    None,
    /// `c_{t+1} = 2 c_t - c_{t-1}`
    #[default]
    Linear,
    /// least-squares quadratic through the last 4 centres, extrapolated one step
    Poly2,
}

impl FromStr for Predict {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "none" => Ok(Predict::None),
            "linear" => Ok(Predict::Linear),
            "poly2" => Ok(Predict::Poly2),
            _ => Err(format!("unknown predictor '{s}' (none, linear, poly2)")),
        }
    }
}

/// Which tracking algorithm runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// the original work's tracker (reference; boxes kept unchanged by regression test)
    Original,
    /// model update, parts, coarse-to-fine multi-scale search, re-detection
    #[default]
    Improved,
}

impl FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "original" => Ok(Mode::Original),
            "improved" => Ok(Mode::Improved),
            _ => Err(format!("unknown mode '{s}' (original, improved)")),
        }
    }
}

/// Settings of one tracker (either mode).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackerConfig {
    pub features: FeatureSet,
    pub metric: Metric,
    /// grid step of candidate positions, px (improved mode: the fine grid's step)
    pub step: u32,
    /// motion predictor of the original mode
    pub predict: Predict,
    /// size factors of the candidate windows relative to the last box (original mode)
    pub scales: Vec<f64>,
    /// search region = this factor x the last box, around the prediction (both modes;
    /// the improved mode grows it while the target is lost)
    pub search_factor: f64,
    #[serde(default)]
    pub mode: Mode,
    /// settings of the improved mode and of the confidence/lost state (both modes)
    #[serde(default)]
    pub improved: ImprovedConfig,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            features: FeatureSet::all(),
            metric: Metric::Jbld,
            step: 2,
            predict: Predict::Linear,
            scales: vec![0.95, 1.0, 1.05],
            search_factor: 2.0,
            mode: Mode::default(),
            improved: ImprovedConfig::default(),
        }
    }
}

impl TrackerConfig {
    /// The original work's tracker with its default settings.
    pub fn original() -> TrackerConfig {
        TrackerConfig { mode: Mode::Original, ..TrackerConfig::default() }
    }

    /// Checks every setting; errors name the offending value.
    pub fn validate(&self) -> Result<()> {
        if self.features.is_empty() {
            return Err(Error::input("empty feature set"));
        }
        if self.scales.is_empty() || self.scales.iter().any(|s| !(*s > 0.0) || !s.is_finite()) {
            return Err(Error::input(format!("invalid scales {:?}", self.scales)));
        }
        if !(self.search_factor >= 1.0) || !self.search_factor.is_finite() {
            return Err(Error::input(format!("search factor {} must be at least 1", self.search_factor)));
        }
        self.improved.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_validation_names_the_value() {
        let mut c = TrackerConfig::default();
        assert!(c.validate().is_ok());
        c.search_factor = 0.5;
        assert!(c.validate().unwrap_err().to_string().contains("0.5"));
        let mut c = TrackerConfig::default();
        c.improved.scale_ratio = 0.9;
        assert!(c.validate().unwrap_err().to_string().contains("0.9"));
        assert_eq!("original".parse::<Mode>(), Ok(Mode::Original));
        assert!("fast".parse::<Mode>().is_err());
    }
}
