//! Settings of the improved tracker ([`ImprovedConfig`]) with their defaults and checks,
//! and the table of named settings ([`GENES`]) through which `--set NAME=VALUE` changes
//! them (the optimiser varies the descriptor's feature bits; these stay fixed per run).

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Settings of the improved mode (and of the confidence / lost state, used by both
/// modes). Every numeric field can be set by name: see [`GENES`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ImprovedConfig {
    /// part-based distance (whole box + cells), worst part discarded
    pub parts: bool,
    /// cells per side of the part grid (< 2: the four halves instead)
    pub grid: usize,
    /// weight of the window mean in the descriptor (Gaussian embedding; 0: covariance only)
    pub mean_weight: f64,
    /// relative ridge on each part covariance's diagonal, `C_aa (1 + ridge)`: small cells
    /// with many features have tiny, noisy eigenvalues that LogDet distances amplify
    pub ridge: f64,
    /// T: accepted descriptors kept for the model mean (0: fixed first-frame model)
    pub model_window: usize,
    /// weight of the first frame's descriptor in the model mean, 0..=1
    pub anchor_weight: f64,
    /// accept (update model/reference) when distance <= this x reference
    pub accept_ratio: f64,
    /// lost when distance > this x reference
    pub lost_ratio: f64,
    /// while lost, recovered when distance <= this x reference
    pub recover_ratio: f64,
    /// recent (not lost) distances whose median is the reference
    pub ref_window: usize,
    /// lost frames in a row after which the reference is rebuilt (0: never)
    pub lost_timeout: usize,
    /// scales tried in the fine stage (odd numbers keep the current size)
    pub scale_steps: usize,
    /// ratio between neighbouring scales (> 1)
    pub scale_ratio: f64,
    /// rate at which the size follows the winning scale, 0..=1
    pub scale_lr: f64,
    /// search factor multiplier per lost frame (re-detection)
    pub search_grow: f64,
    /// largest search factor while lost
    pub max_search_factor: f64,
    /// coarse grid step as a fraction of the box side
    pub coarse_frac: f64,
    /// most coarse windows per frame (the step grows beyond)
    pub max_coarse: usize,
    /// coarse maxima refined in the fine stage
    pub top_k: usize,
    /// divide X, Y by the window size
    pub normalise_xy: bool,
    /// weight of the newest displacement in the smoothed velocity, 0..=1 (0: no motion model)
    pub velocity_gain: f64,
    /// search region = `TrackerConfig::search_factor` x this x the box
    pub search_scale: f64,
    /// spatial prior: costs are distances x (1 + this x ((dx/w)^2 + (dy/h)^2)), with
    /// (dx, dy) the offset from the predicted centre (0: flat prior)
    pub motion_weight: f64,
    /// working resolution: frames are resampled down by a factor (see `work_step`) so
    /// the initial box's geometric-mean side is at most about this many px (0: full size)
    pub work_side: f64,
    /// and so that its shorter side stays at least this many px (0: no such bound): a
    /// thin target keeps the columns (or rows) its parts need (24: 8 px per cell of the
    /// 3 x 3 grid)
    #[serde(default)]
    pub work_min: f64,
    /// the working factor is rounded down to a multiple of this (1: whole factors, the
    /// exact box filter; less: area resampling by a real factor, so a target between
    /// one and two times `work_side` is also reduced). Absent from a stored config
    /// (written when factors were whole), it reads as 1, so that run replays as it ran.
    #[serde(default = "whole_factors")]
    pub work_step: f64,
    /// largest enlargement of a small target's frame (1: never enlarged): a box whose
    /// geometric-mean side is below `work_side` is worked on enlarged up to this factor
    /// (bilinear, over the search region only), so a 10 px target still has pixels enough
    /// for its parts and derivatives. Absent from a stored config, it reads as 1.
    #[serde(default = "whole_factors")]
    pub work_up: f64,
    /// a changed size must beat the current one by this fraction of its cost
    pub scale_penalty: f64,
    /// and a larger one by this much more: a window a little larger than the target
    /// still holds all of it and matches nearly as well, so without it the box creeps
    /// up (grows larger than the target)
    pub grow_penalty: f64,
    /// weight of the colour term: costs are multiplied by `1 + this x (1 - L)`, L the
    /// window's mean target likelihood from colour histograms of the target and of the
    /// ring around it (0: off)
    pub colour_weight: f64,
    /// rate at which the colour histograms follow accepted frames, 0..=1
    pub colour_lr: f64,
    /// weight of the template term: costs are multiplied by `1 + this x (1 - NCC) / 2`,
    /// NCC the normalised cross-correlation of the window's grid of cell intensities with
    /// the target's (0: off). Absent from a stored config (one written before the term
    /// existed), it reads as 0, so an old report's or checkpoint's tracker replays as it ran.
    #[serde(default)]
    pub template_weight: f64,
    /// rate at which the template follows accepted frames, 0..=1
    pub template_lr: f64,
}

impl Default for ImprovedConfig {
    fn default() -> Self {
        ImprovedConfig {
            parts: true,
            grid: 3,
            mean_weight: 1.0,
            ridge: 0.001,
            model_window: 10,
            anchor_weight: 0.3,
            accept_ratio: 2.0,
            lost_ratio: 3.0,
            recover_ratio: 1.5,
            ref_window: 20,
            lost_timeout: 30,
            scale_steps: 5,
            scale_ratio: 1.03,
            scale_lr: 0.25,
            search_grow: 1.5,
            max_search_factor: 5.0,
            coarse_frac: 0.2,
            max_coarse: 300,
            top_k: 2,
            normalise_xy: false,
            velocity_gain: 0.5,
            search_scale: 1.5,
            motion_weight: 0.5,
            work_side: 32.0,
            work_min: 24.0,
            work_step: 1.0 / 16.0,
            work_up: 1.0,
            scale_penalty: 0.01,
            grow_penalty: 0.02,
            colour_weight: 0.5,
            colour_lr: 0.04,
            template_weight: 1.0,
            template_lr: 0.01,
        }
    }
}

/// Kind of a gene.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum GeneKind {
    Bool,
    Int,
    Real,
}

/// One named setting: field name in [`ImprovedConfig`], kind and sensible range.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Gene {
    pub name: &'static str,
    pub kind: GeneKind,
    pub min: f64,
    pub max: f64,
}

/// The improved mode's named settings with their ranges, as `--set NAME=VALUE` changes
/// them. The optimiser does not vary them: its genes are the 11 feature bits only.
pub const GENES: &[Gene] = &[
    Gene { name: "parts", kind: GeneKind::Bool, min: 0.0, max: 1.0 },
    Gene { name: "grid", kind: GeneKind::Int, min: 0.0, max: MAX_GRID as f64 },
    Gene { name: "mean_weight", kind: GeneKind::Real, min: 0.0, max: 4.0 },
    Gene { name: "ridge", kind: GeneKind::Real, min: 0.0, max: 0.1 },
    Gene { name: "model_window", kind: GeneKind::Int, min: 0.0, max: 30.0 },
    Gene { name: "anchor_weight", kind: GeneKind::Real, min: 0.0, max: 1.0 },
    Gene { name: "accept_ratio", kind: GeneKind::Real, min: 1.0, max: 4.0 },
    Gene { name: "lost_ratio", kind: GeneKind::Real, min: 1.5, max: 8.0 },
    Gene { name: "recover_ratio", kind: GeneKind::Real, min: 1.0, max: 4.0 },
    Gene { name: "ref_window", kind: GeneKind::Int, min: 3.0, max: 60.0 },
    Gene { name: "lost_timeout", kind: GeneKind::Int, min: 0.0, max: 200.0 },
    Gene { name: "scale_steps", kind: GeneKind::Int, min: 1.0, max: 9.0 },
    Gene { name: "scale_ratio", kind: GeneKind::Real, min: 1.005, max: 1.15 },
    Gene { name: "scale_lr", kind: GeneKind::Real, min: 0.0, max: 1.0 },
    Gene { name: "search_grow", kind: GeneKind::Real, min: 1.0, max: 3.0 },
    Gene { name: "max_search_factor", kind: GeneKind::Real, min: 1.0, max: 10.0 },
    Gene { name: "coarse_frac", kind: GeneKind::Real, min: 0.05, max: 0.5 },
    Gene { name: "max_coarse", kind: GeneKind::Int, min: 50.0, max: 2000.0 },
    Gene { name: "top_k", kind: GeneKind::Int, min: 1.0, max: 5.0 },
    Gene { name: "normalise_xy", kind: GeneKind::Bool, min: 0.0, max: 1.0 },
    Gene { name: "velocity_gain", kind: GeneKind::Real, min: 0.0, max: 1.0 },
    Gene { name: "search_scale", kind: GeneKind::Real, min: 1.0, max: 3.0 },
    Gene { name: "motion_weight", kind: GeneKind::Real, min: 0.0, max: 4.0 },
    Gene { name: "work_side", kind: GeneKind::Real, min: 0.0, max: 128.0 },
    Gene { name: "work_min", kind: GeneKind::Real, min: 0.0, max: 64.0 },
    Gene { name: "work_step", kind: GeneKind::Real, min: 0.0625, max: 1.0 },
    Gene { name: "work_up", kind: GeneKind::Real, min: 1.0, max: 4.0 },
    Gene { name: "scale_penalty", kind: GeneKind::Real, min: 0.0, max: 0.5 },
    Gene { name: "grow_penalty", kind: GeneKind::Real, min: 0.0, max: 0.5 },
    Gene { name: "colour_weight", kind: GeneKind::Real, min: 0.0, max: 4.0 },
    Gene { name: "colour_lr", kind: GeneKind::Real, min: 0.0, max: 1.0 },
    Gene { name: "template_weight", kind: GeneKind::Real, min: 0.0, max: 4.0 },
    Gene { name: "template_lr", kind: GeneKind::Real, min: 0.0, max: 1.0 },
];

impl ImprovedConfig {
    /// Sets a gene by name (booleans: value >= 0.5; integers rounded).
    pub fn set_gene(&mut self, name: &str, v: f64) -> Result<()> {
        if !v.is_finite() {
            return Err(Error::input(format!("gene {name}: value {v} is not finite")));
        }
        let u = v.round().max(0.0) as usize;
        let b = v >= 0.5;
        let mut c = self.clone();
        let s = &mut c;
        match name {
            "parts" => s.parts = b,
            "grid" => s.grid = u,
            "mean_weight" => s.mean_weight = v,
            "ridge" => s.ridge = v,
            "model_window" => s.model_window = u,
            "anchor_weight" => s.anchor_weight = v,
            "accept_ratio" => s.accept_ratio = v,
            "lost_ratio" => s.lost_ratio = v,
            "recover_ratio" => s.recover_ratio = v,
            "ref_window" => s.ref_window = u,
            "lost_timeout" => s.lost_timeout = u,
            "scale_steps" => s.scale_steps = u,
            "scale_ratio" => s.scale_ratio = v,
            "scale_lr" => s.scale_lr = v,
            "search_grow" => s.search_grow = v,
            "max_search_factor" => s.max_search_factor = v,
            "coarse_frac" => s.coarse_frac = v,
            "max_coarse" => s.max_coarse = u,
            "top_k" => s.top_k = u,
            "normalise_xy" => s.normalise_xy = b,
            "velocity_gain" => s.velocity_gain = v,
            "search_scale" => s.search_scale = v,
            "motion_weight" => s.motion_weight = v,
            "work_side" => s.work_side = v,
            "work_min" => s.work_min = v,
            "work_step" => s.work_step = v,
            "work_up" => s.work_up = v,
            "scale_penalty" => s.scale_penalty = v,
            "grow_penalty" => s.grow_penalty = v,
            "colour_weight" => s.colour_weight = v,
            "colour_lr" => s.colour_lr = v,
            "template_weight" => s.template_weight = v,
            "template_lr" => s.template_lr = v,
            _ => {
                let names: Vec<&str> = GENES.iter().map(|g| g.name).collect();
                return Err(Error::input(format!("unknown tracker gene '{name}' (known: {})", names.join(", "))));
            }
        }
        c.validate()?;
        *self = c;
        Ok(())
    }

    /// Applies a `NAME=VALUE` assignment (`true`/`false` for booleans), as given to
    /// `--set`; errors quote the assignment.
    pub fn set_assignment(&mut self, kv: &str) -> Result<()> {
        let (n, v) = kv.split_once('=').ok_or_else(|| Error::input(format!("--set '{kv}': expected NAME=VALUE")))?;
        let v: f64 = match v.trim() {
            "true" => 1.0,
            "false" => 0.0,
            t => t.parse().map_err(|_| Error::input(format!("--set '{kv}': '{t}' is not a number")))?,
        };
        self.set_gene(n.trim(), v).map_err(|e| Error::input(format!("--set '{kv}': {e}")))
    }

    /// Checks ranges; errors name the setting and its value.
    pub fn validate(&self) -> Result<()> {
        let bad = |n: &str, v: f64, why: &str| Err(Error::input(format!("tracker setting {n} = {v}: {why}")));
        let unit = [
            ("anchor_weight", self.anchor_weight),
            ("scale_lr", self.scale_lr),
            ("velocity_gain", self.velocity_gain),
            ("colour_lr", self.colour_lr),
            ("template_lr", self.template_lr),
        ];
        for (n, v) in unit {
            if !(0.0..=1.0).contains(&v) {
                return bad(n, v, "must be in 0..=1");
            }
        }
        for (n, v) in [
            ("accept_ratio", self.accept_ratio),
            ("lost_ratio", self.lost_ratio),
            ("recover_ratio", self.recover_ratio),
            ("search_grow", self.search_grow),
            ("max_search_factor", self.max_search_factor),
        ] {
            if !(v >= 1.0) || !v.is_finite() {
                return bad(n, v, "must be a finite number >= 1");
            }
        }
        if self.grid > MAX_GRID {
            return bad("grid", self.grid as f64, &format!("must be at most {MAX_GRID}"));
        }
        let non_negative = [
            ("ridge", self.ridge),
            ("mean_weight", self.mean_weight),
            ("motion_weight", self.motion_weight),
            ("work_side", self.work_side),
            ("work_min", self.work_min),
            ("scale_penalty", self.scale_penalty),
            ("grow_penalty", self.grow_penalty),
            ("colour_weight", self.colour_weight),
            ("template_weight", self.template_weight),
        ];
        for (n, v) in non_negative {
            if !(v >= 0.0) || !v.is_finite() {
                return bad(n, v, "must be a finite number >= 0");
            }
        }
        if !(self.work_step > 0.0 && self.work_step <= 1.0) {
            return bad("work_step", self.work_step, "must be in (0, 1]");
        }
        if !(self.work_up >= 1.0 && self.work_up <= MAX_WORK_UP) {
            return bad("work_up", self.work_up, &format!("must be in 1..={MAX_WORK_UP}"));
        }
        if !(self.search_scale >= 1.0) || !self.search_scale.is_finite() {
            return bad("search_scale", self.search_scale, "must be a finite number >= 1");
        }
        if !(self.scale_ratio > 1.0) || !self.scale_ratio.is_finite() {
            return bad("scale_ratio", self.scale_ratio, "must be > 1");
        }
        if !(self.coarse_frac > 0.0 && self.coarse_frac <= 1.0) {
            return bad("coarse_frac", self.coarse_frac, "must be in (0, 1]");
        }
        for (n, v) in [
            ("scale_steps", self.scale_steps),
            ("max_coarse", self.max_coarse),
            ("top_k", self.top_k),
            ("ref_window", self.ref_window),
        ] {
            if v == 0 {
                return bad(n, 0.0, "must be at least 1");
            }
        }
        Ok(())
    }
}

/// Largest enlargement of a small target's frame (`work_up`).
pub const MAX_WORK_UP: f64 = 4.0;

/// Largest part grid (`grid` x `grid` cells).
pub const MAX_GRID: usize = 4;

/// `work_step` of a stored config that has none (see there).
fn whole_factors() -> f64 {
    1.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn genes_round_trip_and_reject_bad_values() {
        let mut c = ImprovedConfig::default();
        for g in GENES {
            let v = if g.kind == GeneKind::Bool { 0.0 } else { g.max };
            c.set_gene(g.name, v).unwrap();
        }
        assert!(!c.parts && !c.normalise_xy);
        assert_eq!(c.model_window, 30);
        assert!(c.set_gene("anchor_weight", 1.5).unwrap_err().to_string().contains("1.5"));
        assert!(c.set_gene("bogus", 1.0).unwrap_err().to_string().contains("bogus"));
    }

    #[test]
    fn stored_configs_without_the_template_read_as_template_off() {
        let old: ImprovedConfig = serde_json::from_str(r#"{"colour_weight": 0.5}"#).unwrap();
        assert_eq!(old.template_weight, 0.0);
        let now = ImprovedConfig::default();
        assert_eq!(
            ImprovedConfig {
                template_weight: now.template_weight,
                work_min: now.work_min,
                work_step: now.work_step,
                work_up: now.work_up,
                ..old
            },
            now
        );
        assert!(now.template_weight > 0.0);
        let back: ImprovedConfig = serde_json::from_str(&serde_json::to_string(&now).unwrap()).unwrap();
        assert_eq!(back, now);
    }
}
