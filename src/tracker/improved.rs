//! The improved tracker (`Mode::Improved`, the default). Per frame:
//! 1. **Prediction**: smoothed constant velocity (`velocity_gain`); while lost, the
//!    search stays on the last accepted centre.
//! 2. **Coarse search**: whole-box windows on a grid of `coarse_frac` x the box side
//!    over `search_factor` x the box (grown by `search_grow` per lost frame up to
//!    `max_search_factor`: re-detection); the step grows so there are at most
//!    `max_coarse` windows, so a large region stays cheap.
//! 3. **Fine search** around the `top_k` best coarse windows on a `step` px grid, then a
//!    local descent at 1 px (to the best of the 8 neighbours while one is better, at
//!    most `REFINE_MOVES` moves), then `scale_steps` scales (ratio `scale_ratio`) at the best position; size
//!    follows the winning scale with rate `scale_lr`. A changed size must win by a margin
//!    (`scale_penalty`, and `grow_penalty` more for a larger one): a slightly larger
//!    window still holds the whole target, and without the margin the box creeps up.
//! 4. **Part-based distance** (`parts`): the whole box plus `grid` x `grid` cells
//!    (`grid` < 2: the top/bottom/left/right halves), each with its own model; the
//!    distance is the sum over parts minus the worst part (Tuzel, Porikli, Meer 2006),
//!    so a partly hidden target still matches. A covariance barely changes when the
//!    window slides over the target; the cells keep the layout and localise.
//! 5. **Means** (`mean_weight`): each descriptor is the Gaussian embedding of
//!    (window mean, covariance) into SPD(d+1), the mean taken relative to the first
//!    frame's and scaled by `mean_weight` (0: covariance only); X and Y have no mean
//!    (it is only the window's position). A covariance ignores the target's colour.
//!    Each part covariance's diagonal gets a relative ridge (`ridge`): small cells with
//!    11 features have tiny eigenvalues whose noise the LogDet distances amplify.
//! 6. **Model update on the SPD manifold** (Porikli, Tuzel, Meer 2006): the model of
//!    each part is the weighted log-Euclidean mean of the first frame's descriptor
//!    (weight `anchor_weight`, against drift) and the last `model_window` accepted
//!    descriptors; frames whose match is poor (see [`super::Confidence`]) are not
//!    taken in, so an occluder does not become the model.
//! 7. **Colour** (`colour_weight`): every cost is also multiplied by `1 + w (1 - L)`, L
//!    the window's mean target likelihood under colour histograms of the target and of
//!    the ring around it (Staple-like; the histograms follow accepted frames at rate
//!    `colour_lr`). Covariances of the parts say little about which colours a window
//!    holds when the target turns or blurs; the histograms do, and know the background.
//! 8. **Template** (`template_weight`): every cost is also multiplied by
//!    `1 + w (1 - NCC) / 2`, NCC the normalised cross-correlation of the window's 8 x 8
//!    grid of cell grey means with the target's (a grey integral over the search region;
//!    the template follows accepted frames at rate `template_lr`). The histograms and a
//!    box's covariance keep little of where its dark and bright parts lie; the grid does
//!    (measured: TRE-10 mean AUC 0.590 -> 0.616 over the eight shared sequences).
//! 9. **Size-normalised coordinates** (`normalise_xy`): the X, Y features' rows and
//!    columns are divided by the window's width/height, so descriptors of windows of
//!    different sizes are comparable (X's variance otherwise grows with w^2 and pins
//!    the scale).
//! 10. **Working resolution** (`work_side`, `work_min`, `work_step`): the tracker works
//!    on the frame area-resampled down by a real factor, chosen on the first frame so the
//!    box's geometric-mean side is about `work_side` px but its short side not below
//!    `work_min` (so the 3 x 3 cells keep 8 px across a thin target), rounded down to a
//!    multiple of `work_step` (1: whole factors only, the exact box filter, as before
//!    real factors). A frame's cost is about proportional to the search region's pixels:
//!    Dog1's 51 x 36 box, tracked at 39 x 27 instead of full size, and Tiger1's 76 x 84
//!    at 2.44x down instead of 2x, each run about 1.7-2x faster (eval-all, same minute:
//!    Dog1 261 -> 448, Tiger1 309 -> 400 frames/s), at the same mean accuracy over the
//!    eight shared sequences (TRE-10 AUC 0.616 -> 0.615, one pass 0.633 -> 0.633).
//!
//! 11. **Two regions**: the coarse grid's windows are read from integral tensors over
//!    the search region, which CPU engines build only at the grid's corners
//!    ([`crate::engine::lattice_of`]); the fine windows, the descent and the scales from
//!    tensors over the fine windows' neighbourhood (their reach: `REFINE_MOVES` px and
//!    the largest scale's growth), a small fraction of the region. The fine sums now
//!    count from that neighbourhood's corner, so they differ from the region's in the
//!    last bits; every box of the eight shared sequences' one-pass tracks came out the
//!    same as before.
//!
//! All covariances come from the [`CovEngine`] (`score` for the coarse grid of a
//! covariance-only descriptor without ridge, else `covariances`), so the mode runs on
//! every backend.

use super::{min_window_ok, validate_box, Assessment, Confidence, TrackerConfig};
use crate::covariance::SymMat;
use crate::distance::{log_euclidean_mean_of_logs, spd_log, Model};
use crate::engine::{CovEngine, PackedCovs, WindowBatch};
use crate::error::{Error, Result};
use crate::features::{Feature, FeatureSet, Frame};
use crate::geometry::{BBox, IRect};
use nalgebra::DMatrix;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Settings of the improved mode (and of the confidence / lost state, used by both
/// modes). Every numeric field is a gene the optimiser may vary: see [`GENES`].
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
    /// 3 x 3 grid; with 20, Couple's 25 px wide box lost TRE-10 AUC 0.55 -> 0.49)
    #[serde(default)]
    pub work_min: f64,
    /// the working factor is rounded down to a multiple of this (1: whole factors, the
    /// exact box filter; less: area resampling by a real factor, so a target between
    /// one and two times `work_side` is also reduced). Absent from a stored config
    /// (written when factors were whole), it reads as 1, so that run replays as it ran.
    #[serde(default = "whole_factors")]
    pub work_step: f64,
    /// a changed size must beat the current one by this fraction of its cost
    pub scale_penalty: f64,
    /// and a larger one by this much more: a window a little larger than the target
    /// still holds all of it and matches nearly as well, so without it the box creeps
    /// up (measured: larger than the truth on 7 of the 8 shared sequences)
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
            scale_steps: 3,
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

/// One optimisable setting: field name in [`ImprovedConfig`], kind and sensible range.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Gene {
    pub name: &'static str,
    pub kind: GeneKind,
    pub min: f64,
    pub max: f64,
}

/// The improved mode's optimisable settings with their ranges (the optimiser's genes,
/// next to the feature bits and `TrackerConfig::{step, search_factor, metric}`).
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

/// Largest part grid (`grid` x `grid` cells).
pub const MAX_GRID: usize = 4;
/// Most parts of a window: the whole box and the cells of the largest grid.
const MAX_PARTS: usize = 1 + MAX_GRID * MAX_GRID;
/// Packed upper triangle of the largest descriptor.
const PACKED_MAX: usize = crate::features::MAX_FEATURES * (crate::features::MAX_FEATURES + 1) / 2;

/// Per-thread scratch of the window scoring loop (reused without re-zeroing: every
/// entry read is written first).
struct PartScratch {
    /// four parts' descriptors
    q: [[f64; PACKED_MAX]; 4],
    /// their factorisations' lanes
    l8: crate::covariance::Lanes8,
}

impl Default for PartScratch {
    fn default() -> Self {
        PartScratch { q: [[0.0; PACKED_MAX]; 4], l8: Default::default() }
    }
}

thread_local! {
    static PART_SCRATCH: std::cell::RefCell<Box<PartScratch>> = std::cell::RefCell::new(Box::default());
}

/// Sub-windows of `r`: the whole window, then (with `parts`) the `grid` x `grid` cells
/// row by row (they tile `r`), or for `grid` < 2 the top, bottom, left and right halves.
pub fn part_rects(r: &IRect, parts: bool, grid: usize) -> Vec<IRect> {
    part_rects_fixed(r, parts, grid).to_vec()
}

/// [`part_rects`] without an allocation (the scoring loop's).
#[derive(Clone, Copy)]
pub struct Parts {
    n: usize,
    r: [IRect; MAX_PARTS],
}

impl std::ops::Deref for Parts {
    type Target = [IRect];
    fn deref(&self) -> &[IRect] {
        &self.r[..self.n]
    }
}

impl Parts {
    #[inline(always)]
    fn push(&mut self, r: IRect) {
        self.r[self.n] = r;
        self.n += 1;
    }
}

/// [`part_rects`] in a fixed-size list.
#[inline(always)]
pub fn part_rects_fixed(r: &IRect, parts: bool, grid: usize) -> Parts {
    let mut v = Parts { n: 0, r: [IRect::new(0, 0, 0, 0); MAX_PARTS] };
    v.push(*r);
    if !parts {
        return v;
    }
    if grid >= 2 {
        let g = grid.min(MAX_GRID) as i32;
        for j in 0..g {
            let (y0, y1) = (r.y + j * r.h / g, r.y + (j + 1) * r.h / g);
            for i in 0..g {
                let (x0, x1) = (r.x + i * r.w / g, r.x + (i + 1) * r.w / g);
                v.push(IRect::new(x0, y0, x1 - x0, y1 - y0));
            }
        }
        return v;
    }
    let (hw, hh) = (r.w / 2, r.h / 2);
    v.push(IRect::new(r.x, r.y, r.w, hh));
    v.push(IRect::new(r.x, r.y + hh, r.w, r.h - hh));
    v.push(IRect::new(r.x, r.y, hw, r.h));
    v.push(IRect::new(r.x + hw, r.y, r.w - hw, r.h));
    v
}

fn whole_factors() -> f64 {
    1.0
}

/// The working-resolution factor (>= 1) for an initial box of `w` x `h` full-frame px:
/// the frame is resampled so that the box's geometric-mean side becomes `work_side`
/// (0: full size) and its shorter side stays at least `work_min`, the factor rounded
/// down to a multiple of `work_step` (so nearby boxes share one working frame).
pub fn working_factor(w: f64, h: f64, ic: &ImprovedConfig) -> f64 {
    if !(ic.work_side > 0.0) {
        return 1.0;
    }
    let mut f = (w * h).sqrt() / ic.work_side;
    if ic.work_min > 0.0 {
        f = f.min(w.min(h) / ic.work_min);
    }
    let q = ic.work_step;
    ((f / q + 1e-9).floor() * q).max(1.0)
}

/// Whether every part of a `w x h` window is a valid window for `d` features.
pub fn parts_fit(w: i32, h: i32, d: usize, grid: usize) -> bool {
    if grid >= 2 {
        let g = grid.min(MAX_GRID) as i32;
        return min_window_ok(w / g, h / g, d);
    }
    min_window_ok(w / 2, h, d) && min_window_ok(w, h / 2, d)
}

/// Combined part distance: the sum over parts minus the worst (one part: itself).
pub fn combine_parts(ds: &[f64]) -> f64 {
    if ds.len() <= 1 {
        return ds.first().copied().unwrap_or(f64::INFINITY);
    }
    if ds.iter().any(|d| !d.is_finite()) {
        return f64::INFINITY;
    }
    let worst = ds.iter().cloned().fold(f64::MIN, f64::max);
    ds.iter().sum::<f64>() - worst
}

/// Scales X by `sx` and Y by `sy` (rows and columns): `C <- S C S`, `S = diag(s)`.
pub fn scale_xy(c: &mut SymMat, xy: (Option<usize>, Option<usize>), sx: f64, sy: f64) {
    let d = c.d;
    let mut s = [1.0f64; crate::features::MAX_FEATURES];
    if let Some(i) = xy.0 {
        s[i] = sx;
    }
    if let Some(i) = xy.1 {
        s[i] = sy;
    }
    for i in 0..d {
        for j in 0..d {
            c.a[i * d + j] *= s[i] * s[j];
        }
    }
}

/// Positions of X and Y in the ordered feature list of `set`.
pub fn xy_indices(set: FeatureSet) -> (Option<usize>, Option<usize>) {
    let fs = set.features();
    (fs.iter().position(|f| *f == Feature::X), fs.iter().position(|f| *f == Feature::Y))
}

/// Box-filter downscale by an integer factor `k` (the last partial row/column dropped).
/// Row by row: the `k` source rows are summed into a row of u32 (a vectorisable loop),
/// then each output pixel's `k` neighbouring sums; rounding `(sum + n/2) / n` per
/// channel. With `two_threads`, a large frame's output rows in two halves at once
/// ([`crate::duo::split`]; each output row is computed the same way wherever it is).
pub fn downscale_with(frame: &Frame, k: u32, two_threads: bool) -> Frame {
    if k <= 1 {
        return frame.clone();
    }
    let (fw, fh) = (frame.width as usize, frame.height as usize);
    let k = k as usize;
    let (w, h) = ((fw / k).max(1), (fh / k).max(1));
    let n = (k * k) as u32;
    let mut rgb = vec![0u8; w * h * 3];
    // x / n by a multiply and shift (a division per channel was most of the time):
    // with m = ceil(2^32 / n), floor(x m / 2^32) = floor(x / n) for x < 2^32 / n, and
    // x <= 255 n + n / 2 here, so for n < 4096
    let m = ((1u64 << 32) + n as u64 - 1) / n as u64;
    let div = |x: u32| if n < 4096 { ((x as u64 * m) >> 32) as u8 } else { (x / n) as u8 };
    let rows = |first: usize, part: &mut [u8]| {
        let mut acc = vec![0u32; fw * 3];
        for (i, out) in part.chunks_exact_mut(w * 3).enumerate() {
            let y = first + i;
            acc.iter_mut().for_each(|a| *a = 0);
            for yy in 0..k {
                let sy = (y * k + yy).min(fh - 1);
                let row = &frame.rgb[sy * fw * 3..(sy + 1) * fw * 3];
                for (a, &v) in acc.iter_mut().zip(row) {
                    *a += v as u32;
                }
            }
            let put = |o: &mut [u8], px: [u32; 3]| {
                for c in 0..3 {
                    o[c] = div(px[c] + n / 2);
                }
            };
            if w * k <= fw {
                for (o, blk) in out.chunks_exact_mut(3).zip(acc[..w * k * 3].chunks_exact(3 * k)) {
                    let mut px = [0u32; 3];
                    for p in blk.chunks_exact(3) {
                        px[0] += p[0];
                        px[1] += p[1];
                        px[2] += p[2];
                    }
                    put(o, px);
                }
            } else {
                // a frame narrower than k: its last column repeats
                for (x, o) in out.chunks_exact_mut(3).enumerate() {
                    let mut px = [0u32; 3];
                    for sx in (x * k..(x + 1) * k).map(|c| c.min(fw - 1)) {
                        px[0] += acc[sx * 3];
                        px[1] += acc[sx * 3 + 1];
                        px[2] += acc[sx * 3 + 2];
                    }
                    put(o, px);
                }
            }
        }
    };
    if two_threads && fw * fh >= SPLIT_PIXELS && h >= 2 {
        crate::duo::split(&mut rgb, w * 3, rows);
    } else {
        rows(0, &mut rgb);
    }
    Frame::new(w as u32, h as u32, rgb)
}

/// Source pixels from which [`downscale_with`] may use two threads.
const SPLIT_PIXELS: usize = 40_000;

/// Area resampling down by a real factor `s` >= 1 (OpenCV's INTER_AREA): output pixel
/// (x, y) is the mean of the source over [x s, (x+1) s) x [y s, (y+1) s), partial
/// source pixels weighted by their overlap; the output is `floor(W / s)` x
/// `floor(H / s)` (at least 1 x 1). An integer `s` is [`downscale_with`] (the exact box
/// filter); 1 is the frame itself. Rows are computed the same way on either thread.
pub fn resample_with(frame: &Frame, s: f64, two_threads: bool) -> Frame {
    if !(s > 1.0) {
        return frame.clone();
    }
    if s.fract() == 0.0 && s <= u32::MAX as f64 {
        return downscale_with(frame, s as u32, two_threads);
    }
    let (fw, fh) = (frame.width as usize, frame.height as usize);
    let (w, h) = (((fw as f64 / s).floor() as usize).max(1), ((fh as f64 / s).floor() as usize).max(1));
    let taps = area_taps(w, fw, s);
    let row_taps = area_taps(h, fh, s);
    let mut rgb = vec![0u8; w * h * 3];
    let rows = |first: usize, part: &mut [u8]| {
        let mut acc = vec![0f32; fw * 3];
        for (i, out) in part.chunks_exact_mut(w * 3).enumerate() {
            acc.iter_mut().for_each(|a| *a = 0.0);
            let (y0, ws) = &row_taps[first + i];
            for (j, &wt) in ws.iter().enumerate() {
                let row = &frame.rgb[(y0 + j) * fw * 3..(y0 + j + 1) * fw * 3];
                for (a, &v) in acc.iter_mut().zip(row) {
                    *a += wt * v as f32;
                }
            }
            for (o, (x0, ws)) in out.chunks_exact_mut(3).zip(&taps) {
                let mut px = [0f32; 3];
                for (j, &wt) in ws.iter().enumerate() {
                    let a = &acc[(x0 + j) * 3..(x0 + j) * 3 + 3];
                    px[0] += wt * a[0];
                    px[1] += wt * a[1];
                    px[2] += wt * a[2];
                }
                for c in 0..3 {
                    o[c] = (px[c] + 0.5).clamp(0.0, 255.0) as u8;
                }
            }
        }
    };
    if two_threads && fw * fh >= SPLIT_PIXELS && h >= 2 {
        crate::duo::split(&mut rgb, w * 3, rows);
    } else {
        rows(0, &mut rgb);
    }
    Frame::new(w as u32, h as u32, rgb)
}

/// Per output index 0..n: the first source index and the weights of the source
/// pixels [i s, (i+1) s) overlaps (summing to 1), clamped to the `len` source pixels.
fn area_taps(n: usize, len: usize, s: f64) -> Vec<(usize, Vec<f32>)> {
    (0..n)
        .map(|i| {
            let (a, b) = (i as f64 * s, ((i + 1) as f64 * s).min(len as f64));
            let first = (a.floor() as usize).min(len - 1);
            let last = ((b.ceil() as usize).max(first + 1)).min(len);
            let span = (b - a).max(1e-9);
            let ws = (first..last)
                .map(|c| (((c + 1) as f64).min(b) - (c as f64).max(a)).max(0.0) / span)
                .map(|v| v as f32)
                .collect();
            (first, ws)
        })
        .collect()
}

/// Colour histograms (8 x 8 x 8 RGB bins) of the target box and of the ring around it
/// (the box grown to twice its size, minus the box); a pixel's target likelihood is
/// `p_t / (p_t + p_b)` of its bin's normalised frequencies (0.5 where neither has seen it).
#[derive(Clone, Debug)]
pub struct ColourModel {
    fg: Vec<f64>,
    bg: Vec<f64>,
}

#[inline]
fn colour_bin(p: &[u8]) -> usize {
    ((p[0] as usize >> 5) << 6) | ((p[1] as usize >> 5) << 3) | (p[2] as usize >> 5)
}

/// Prefix sums of the target likelihood over a region: window means in O(1).
pub struct LikelihoodMap(PixelSums);

impl LikelihoodMap {
    /// Mean likelihood over `r` (clipped to the map's region; 0.5 outside it).
    pub fn mean(&self, r: &IRect) -> f64 {
        let c = r.intersect(&self.0.region);
        if c.area() == 0 {
            return 0.5;
        }
        self.0.sum(&c) / c.area() as f64
    }
}

impl ColourModel {
    fn histograms(frame: &Frame, r: &IRect) -> (Vec<f64>, Vec<f64>) {
        let mut fg = vec![0.0; 512];
        let mut bg = vec![0.0; 512];
        let ring = IRect::new(r.x - r.w / 2, r.y - r.h / 2, 2 * r.w, 2 * r.h).intersect(&frame.bounds());
        let fw = frame.width as usize;
        for y in ring.y..ring.y + ring.h {
            for x in ring.x..ring.x + ring.w {
                let i = (y as usize * fw + x as usize) * 3;
                let b = colour_bin(&frame.rgb[i..i + 3]);
                let inside = x >= r.x && x < r.x + r.w && y >= r.y && y < r.y + r.h;
                if inside {
                    fg[b] += 1.0;
                } else {
                    bg[b] += 1.0;
                }
            }
        }
        for h in [&mut fg, &mut bg] {
            let n: f64 = h.iter().sum();
            if n > 0.0 {
                h.iter_mut().for_each(|v| *v /= n);
            }
        }
        (fg, bg)
    }

    pub fn new(frame: &Frame, r: &IRect) -> ColourModel {
        let (fg, bg) = Self::histograms(frame, r);
        ColourModel { fg, bg }
    }

    /// Blends in the histograms of box `r` with rate `lr`.
    pub fn update(&mut self, frame: &Frame, r: &IRect, lr: f64) {
        let (fg, bg) = Self::histograms(frame, r);
        for (h, new) in [(&mut self.fg, fg), (&mut self.bg, bg)] {
            for (a, b) in h.iter_mut().zip(new) {
                *a = (1.0 - lr) * *a + lr * b;
            }
        }
    }

    /// Target likelihood of every pixel of `region`, as prefix sums.
    pub fn likelihood_integral(&self, frame: &Frame, region: &IRect) -> LikelihoodMap {
        let lik: Vec<f64> =
            self.fg.iter().zip(&self.bg).map(|(f, b)| if f + b > 0.0 { f / (f + b) } else { 0.5 }).collect();
        LikelihoodMap(PixelSums::new(frame, region, |p| lik[colour_bin(p)]))
    }
}

/// Prefix sums over a region of a value of each pixel's RGB: sums over rectangles in O(1)
/// (the colour likelihood's and the template's grey maps).
pub struct PixelSums {
    region: IRect,
    /// row-major, `(w + 1) x (h + 1)`, zero first row and column
    sums: Vec<f64>,
}

impl PixelSums {
    fn new(frame: &Frame, region: &IRect, value: impl Fn(&[u8]) -> f64) -> PixelSums {
        let (w, h) = (region.w as usize, region.h as usize);
        let w1 = w + 1;
        let fw = frame.width as usize;
        let px = |y: usize| {
            let row = (region.y as usize + y) * fw + region.x as usize;
            frame.rgb[row * 3..(row + w) * 3].chunks_exact(3)
        };
        // appended row by row (no zero-fill of the whole first); four rows at a time,
        // their running sums interleaved (four independent chains of additions instead
        // of one; each value is the same chain as row by row: the row's running sum,
        // added to the value above)
        let mut sums = Vec::with_capacity(w1 * (h + 1));
        sums.resize(w1, 0.0);
        let mut y = 0;
        // four rows' values, each row's first (its zero column) never written
        let mut rows = vec![0.0f64; if h >= 4 { 4 * w1 } else { 0 }];
        while y + 4 <= h {
            let mut acc = [0.0f64; 4];
            let (mut r0, mut r1, mut r2, mut r3) = (px(y), px(y + 1), px(y + 2), px(y + 3));
            let up = &sums[y * w1..(y + 1) * w1];
            for x in 0..w {
                let v = [
                    value(r0.next().unwrap()),
                    value(r1.next().unwrap()),
                    value(r2.next().unwrap()),
                    value(r3.next().unwrap()),
                ];
                for k in 0..4 {
                    acc[k] += v[k];
                }
                let s0 = up[x + 1] + acc[0];
                let s1 = s0 + acc[1];
                let s2 = s1 + acc[2];
                let s3 = s2 + acc[3];
                rows[x + 1] = s0;
                rows[w1 + x + 1] = s1;
                rows[2 * w1 + x + 1] = s2;
                rows[3 * w1 + x + 1] = s3;
            }
            sums.extend_from_slice(&rows);
            y += 4;
        }
        for y in y..h {
            let mut acc = 0.0;
            sums.push(0.0);
            for (x, p) in px(y).enumerate() {
                acc += value(p);
                let v = sums[y * w1 + x + 1] + acc;
                sums.push(v);
            }
        }
        PixelSums { region: *region, sums }
    }

    /// Sum over `r` (frame coordinates, inside the region).
    #[inline]
    fn sum(&self, r: &IRect) -> f64 {
        let w1 = self.region.w as usize + 1;
        let (x0, y0) = ((r.x - self.region.x) as usize, (r.y - self.region.y) as usize);
        let (x1, y1) = (x0 + r.w as usize, y0 + r.h as usize);
        self.sums[y1 * w1 + x1] - self.sums[y0 * w1 + x1] - self.sums[y1 * w1 + x0] + self.sums[y0 * w1 + x0]
    }
}

/// Cells per side of the template's grid.
pub const TEMPLATE_GRID: usize = 8;
const TEMPLATE_CELLS: usize = TEMPLATE_GRID * TEMPLATE_GRID;

/// Prefix sums of grey intensity (the mean of R, G, B) over a region: cell means in O(1).
/// The sums are of `R + G + B`, integers, so exact (below 2^53: any frame), and a
/// cell's mean is its sum divided by `3 x area` once. A map may be a view of a larger
/// one ([`GreyMap::view`]): the same cell means (the sums are exact), the same region.
#[derive(Clone)]
pub struct GreyMap {
    sums: std::sync::Arc<PixelSums>,
    /// the area cells are read in (inside the sums')
    region: IRect,
}

impl GreyMap {
    pub fn new(frame: &Frame, region: &IRect) -> GreyMap {
        GreyMap {
            sums: std::sync::Arc::new(PixelSums::new(frame, region, |p| {
                (p[0] as u32 + p[1] as u32 + p[2] as u32) as f64
            })),
            region: *region,
        }
    }

    /// This map limited to `region` (inside its own): cells outside it are not read, as
    /// with a map of `region` alone.
    pub fn view(&self, region: &IRect) -> GreyMap {
        assert!(self.region.contains_rect(region), "grey map view {region:?} outside {:?}", self.region);
        GreyMap { sums: self.sums.clone(), region: *region }
    }

    /// The window's grid of [`TEMPLATE_GRID`]^2 cell means (not normalised); `None`
    /// when a cell lies outside the map.
    fn cell_means(&self, r: &IRect) -> Option<[f64; TEMPLATE_CELLS]> {
        let g = TEMPLATE_GRID as i32;
        if !self.region.contains_rect(r) || r.w < g || r.h < g {
            return None;
        }
        const G1: usize = TEMPLATE_GRID + 1;
        let xs: [i32; G1] = std::array::from_fn(|i| r.x + i as i32 * r.w / g);
        let ys: [i32; G1] = std::array::from_fn(|j| r.y + j as i32 * r.h / g);
        // the grid's corner sums, read once each (a cell's four corners are shared with
        // its neighbours'), then each cell's sum from its four
        let (reg, w1) = (&self.sums.region, self.sums.region.w as usize + 1);
        let mut c = [0.0; G1 * G1];
        for (j, y) in ys.iter().enumerate() {
            let row = &self.sums.sums[(y - reg.y) as usize * w1..];
            for (i, x) in xs.iter().enumerate() {
                c[j * G1 + i] = row[(x - reg.x) as usize];
            }
        }
        // 3 x a cell's area in f64 (exact: small integers), so the loop vectorises
        let wx: [f64; TEMPLATE_GRID] = std::array::from_fn(|i| 3.0 * (xs[i + 1] - xs[i]) as f64);
        let mut v = [0.0; TEMPLATE_CELLS];
        for j in 0..TEMPLATE_GRID {
            let hy = (ys[j + 1] - ys[j]) as f64;
            for i in 0..TEMPLATE_GRID {
                let sum = c[(j + 1) * G1 + i + 1] - c[j * G1 + i + 1] - c[(j + 1) * G1 + i] + c[j * G1 + i];
                v[j * TEMPLATE_GRID + i] = sum / (wx[i] * hy);
            }
        }
        Some(v)
    }

    /// The window's grid of [`TEMPLATE_GRID`]^2 cell means, row by row, centred and of
    /// unit norm; `None` when it is flat or a cell lies outside the map.
    pub fn cells(&self, r: &IRect) -> Option<[f64; TEMPLATE_CELLS]> {
        let mut v = self.cell_means(r)?;
        normalise(&mut v).then_some(v)
    }
}

/// Centres `v` and scales it to unit norm; false when it is flat.
fn normalise(v: &mut [f64]) -> bool {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    v.iter_mut().for_each(|x| *x -= m);
    let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    if !(n > 1e-9) {
        return false;
    }
    v.iter_mut().for_each(|x| *x /= n);
    true
}

/// The target's grid of cell intensities (see [`GreyMap::cells`]), blended over accepted
/// frames; windows are compared with it by normalised cross-correlation. Coarse (a few
/// px a cell at the working resolution), so it tolerates small deformation, and
/// scale-free (the grid divides whatever window it is given).
#[derive(Clone, Debug)]
pub struct TemplateModel {
    t: [f64; TEMPLATE_CELLS],
}

impl TemplateModel {
    pub fn new(frame: &Frame, r: &IRect) -> Option<TemplateModel> {
        GreyMap::new(frame, r).cells(r).map(|t| TemplateModel { t })
    }

    /// NCC of window `r` with the template, -1..=1 (0 where it cannot be computed or
    /// the window is flat). One pass over the cell means `c`: the template has zero
    /// mean and unit norm, so `sum (c - mean) t / |c - mean| = sum c t / sqrt(sum c^2 -
    /// (sum c)^2 / n)` (the scoring loop calls this for every candidate window).
    pub fn ncc(&self, map: &GreyMap, r: &IRect) -> f64 {
        let Some(c) = map.cell_means(r) else { return 0.0 };
        let (mut ct, mut s1, mut s2) = (0.0, 0.0, 0.0);
        for (a, b) in c.iter().zip(&self.t) {
            ct += a * b;
            s1 += a;
            s2 += a * a;
        }
        let n = (s2 - s1 * s1 / TEMPLATE_CELLS as f64).max(0.0).sqrt();
        if !(n > 1e-9) {
            return 0.0;
        }
        (ct / n).clamp(-1.0, 1.0)
    }

    /// Blends in box `r` with rate `lr`.
    pub fn update(&mut self, frame: &Frame, r: &IRect, lr: f64) {
        self.update_from(None, frame, r, lr)
    }

    /// [`Self::update`], the cells read from `map` where it covers `r` (the frame's
    /// map over the search region: its sums are exact, so the same cells as a map of
    /// `r` alone).
    pub fn update_from(&mut self, map: Option<&GreyMap>, frame: &Frame, r: &IRect, lr: f64) {
        let cells = match map {
            Some(m) if m.region.contains_rect(r) => m.cells(r),
            _ => GreyMap::new(frame, r).cells(r),
        };
        if let Some(c) = cells {
            let mut t = self.t;
            t.iter_mut().zip(c).for_each(|(a, b)| *a = (1.0 - lr) * *a + lr * b);
            if normalise(&mut t) {
                self.t = t;
            }
        }
    }
}

fn rect_centre(r: &IRect) -> (f64, f64) {
    (r.x as f64 + r.w as f64 / 2.0, r.y as f64 + r.h as f64 / 2.0)
}

/// Window of size `ww x wh` centred (as near as integers allow) at `c`, inside `frame`.
fn window_at(frame: &IRect, c: (f64, f64), ww: i32, wh: i32) -> IRect {
    let ww = ww.clamp(2, frame.w);
    let wh = wh.clamp(2, frame.h);
    let x = ((c.0 - ww as f64 / 2.0).round() as i32).clamp(0, frame.w - ww);
    let y = ((c.1 - wh as f64 / 2.0).round() as i32).clamp(0, frame.h - wh);
    IRect::new(x, y, ww, wh)
}

/// Grid of `ww x wh` windows with steps `sx, sy` centred in `region` (which holds one).
fn grid(region: &IRect, ww: i32, wh: i32, sx: i32, sy: i32) -> Vec<IRect> {
    let nx = (region.w - ww) / sx + 1;
    let ny = (region.h - wh) / sy + 1;
    let ox = region.x + (region.w - ww - (nx - 1) * sx) / 2;
    let oy = region.y + (region.h - wh - (ny - 1) * sy) / 2;
    let mut v = Vec::with_capacity((nx * ny) as usize);
    for j in 0..ny {
        for i in 0..nx {
            v.push(IRect::new(ox + i * sx, oy + j * sy, ww, wh));
        }
    }
    v
}

fn union_all(ws: &[IRect]) -> IRect {
    ws.iter().skip(1).fold(ws[0], |a, b| a.union(b))
}

/// Most 1 px moves of the local descent after the fine grid.
const REFINE_MOVES: usize = 4;

/// Fraction of the median coarse distance below which the confidence reference never
/// falls.
const REF_FLOOR_FRAC: f64 = 0.02;

/// One frame's outcome of the improved tracker.
pub(crate) struct ImprovedStep {
    pub(crate) bbox: BBox,
    pub(crate) distance: f64,
    pub(crate) candidates: usize,
    pub(crate) assessment: Assessment,
    pub(crate) model_updated: bool,
}

#[derive(Clone)]
pub(crate) struct ImprovedState {
    set: FeatureSet,
    d: usize,
    xy: (Option<usize>, Option<usize>),
    /// positions of X and Y (they get no mean in the embedding)
    xy_pos: (Option<usize>, Option<usize>),
    use_parts: bool,
    grid: usize,
    /// parts per window
    np: usize,
    /// mean weight of the embedding (0: plain covariances)
    beta: f64,
    /// relative ridge on the diagonal of the part covariances
    ridge: f64,
    /// per part: the first frame's feature means (origin of the embedding's means)
    mu0: Vec<Vec<f64>>,
    /// per part: log of the first frame's (normalised) descriptor
    anchor_logs: Vec<DMatrix<f64>>,
    /// per accepted frame, per part: logs of the descriptors
    recent: VecDeque<Vec<DMatrix<f64>>>,
    /// per part: current model (normalised coordinates)
    models: Vec<Model>,
    size: (f64, f64),
    min_size: (f64, f64),
    /// continuous 0-based centre of the last box
    centre: (f64, f64),
    /// last accepted centre (search anchor while lost)
    anchor_centre: (f64, f64),
    velocity: (f64, f64),
    /// working-resolution factor >= 1 (frames are area-resampled down by it)
    k: f64,
    /// colour histograms of the target and its surround (with `colour_weight` > 0)
    colour: Option<ColourModel>,
    /// grid of cell intensities of the target (with `template_weight` > 0)
    template: Option<TemplateModel>,
    pub(crate) bbox: BBox,
}

/// Scored candidate: window and combined distance, plus where its part covariances are
/// (materialised only for the winner: copying every candidate's was a third of the time).
struct Scored {
    win: IRect,
    dist: f64,
    /// distance with the spatial prior (what is minimised)
    cost: f64,
    /// the batch's covariances and this window's first part in them
    src: std::sync::Arc<PackedCovs>,
    first: usize,
}

/// [`ImprovedState::descriptor_packed`] for `D = st.d` known at compile time (its loops
/// unrolled; the same operations, so the same values).
#[inline(always)]
fn descriptor_fixed<const D: usize>(
    st: &ImprovedState,
    covs: &PackedCovs,
    i: usize,
    pr: &IRect,
    part: usize,
    out: &mut [f64; PACKED_MAX],
) -> usize {
    let d = D;
    let t = d * (d + 1) / 2;
    let c = &covs.data[i * t..(i + 1) * t];
    let ridge = 1.0 + st.ridge;
    let mut s = [1.0f64; crate::features::MAX_FEATURES];
    if let Some(k) = st.xy.0 {
        s[k] = 1.0 / pr.w as f64;
    }
    if let Some(k) = st.xy.1 {
        s[k] = 1.0 / pr.h as f64;
    }
    let embed = st.beta != 0.0;
    let mut delta = [0.0f64; crate::features::MAX_FEATURES];
    if embed {
        for (k, (m, m0)) in covs.mean(i).iter().zip(&st.mu0[part]).enumerate() {
            if Some(k) != st.xy_pos.0 && Some(k) != st.xy_pos.1 {
                delta[k] = st.beta * (m - m0);
            }
        }
    }
    let scaled = |k: usize, a: usize, b: usize| c[k] * (s[a] * s[b]) * if a == b { ridge } else { 1.0 };
    let mut k = 0;
    if !embed {
        for a in 0..d {
            for b in a..d {
                out[k] = scaled(k, a, b);
                k += 1;
            }
        }
        return d;
    }
    let mut o = 0;
    for a in 0..d {
        for b in a..d {
            out[o] = scaled(k, a, b) + delta[a] * delta[b];
            k += 1;
            o += 1;
        }
        out[o] = delta[a];
        o += 1;
    }
    out[o] = 1.0;
    d + 1
}

impl ImprovedState {
    pub(crate) fn new(
        cfg: &TrackerConfig,
        engine: &mut dyn CovEngine,
        full: &Frame,
        init: BBox,
    ) -> Result<ImprovedState> {
        let set = cfg.features;
        let d = set.len();
        let ic = &cfg.improved;
        let r0 = validate_box(&init, full, d)?;
        if ic.mean_weight > 0.0 && d + 1 > crate::features::MAX_FEATURES {
            return Err(Error::input(format!(
                "mean_weight > 0 embeds {d} features in {} dimensions, more than {}; set mean_weight=0",
                d + 1,
                crate::features::MAX_FEATURES
            )));
        }
        let mut k = working_factor(r0.w as f64, r0.h as f64, ic);
        // never so small that the parts (or the window) stop being valid
        while k > 1.0 && ic.parts && !parts_fit((r0.w as f64 / k) as i32, (r0.h as f64 / k) as i32, d, ic.grid) {
            k = (k - ic.work_step).max(1.0);
        }
        let scaled = engine.downscaled(full, k);
        let frame: &Frame = &scaled;
        let kf = k;
        let winit = BBox::new((r0.x as f64) / kf + 1.0, (r0.y as f64) / kf + 1.0, r0.w as f64 / kf, r0.h as f64 / kf);
        let r = validate_box(&winit, frame, d)?;
        let use_parts = ic.parts && parts_fit(r.w, r.h, d, ic.grid);
        let xy = if ic.normalise_xy { xy_indices(set) } else { (None, None) };
        let np = part_rects(&r, use_parts, ic.grid).len();
        let mut st = ImprovedState {
            set,
            d,
            xy,
            xy_pos: xy_indices(set),
            use_parts,
            grid: ic.grid,
            np,
            beta: ic.mean_weight,
            ridge: ic.ridge,
            mu0: Vec::new(),
            anchor_logs: Vec::new(),
            recent: VecDeque::new(),
            models: Vec::new(),
            size: (r.w as f64, r.h as f64),
            min_size: (0.0, 0.0),
            centre: rect_centre(&r),
            anchor_centre: rect_centre(&r),
            velocity: (0.0, 0.0),
            k,
            colour: (ic.colour_weight > 0.0).then(|| ColourModel::new(frame, &r)),
            template: if ic.template_weight > 0.0 { TemplateModel::new(frame, &r) } else { None },
            bbox: BBox::from_irect(&r0),
        };
        // smallest size: parts (if used) stay valid windows, and at most 4x shrinkage
        let side = |k: f64| ((d + 2) as f64).sqrt().ceil() * k;
        let k = if !use_parts {
            1.0
        } else if ic.grid >= 2 {
            ic.grid.min(MAX_GRID) as f64
        } else {
            2.0
        };
        st.min_size = ((r.w as f64 / 4.0).max(side(k)).max(2.0 * k), (r.h as f64 / 4.0).max(side(k)).max(2.0 * k));
        let covs = st.part_covs(engine, frame, &[r], None)?;
        st.mu0 = (0..np).map(|k| covs.mean(k).to_vec()).collect();
        for (k, pr) in part_rects(&r, use_parts, ic.grid).iter().enumerate() {
            let c = st.descriptor(&covs, k, pr, k);
            st.anchor_logs.push(spd_log(&c));
            st.models.push(Model::new(cfg.metric, c));
        }
        Ok(st)
    }

    /// Moves the track to `init` (full-frame coordinates of `full`), keeping the models,
    /// their history and the scale limits; the motion estimate restarts.
    pub(crate) fn reseat(&mut self, full: &Frame, init: BBox) -> Result<()> {
        let r0 = validate_box(&init, full, self.d)?;
        let kf = self.k;
        let c = rect_centre(&r0);
        let (fw, fh) = ((full.width as f64 / kf).floor().max(1.0), (full.height as f64 / kf).floor().max(1.0));
        self.centre = ((c.0 / kf).clamp(0.0, fw), (c.1 / kf).clamp(0.0, fh));
        self.anchor_centre = self.centre;
        self.velocity = (0.0, 0.0);
        self.size = ((r0.w as f64 / kf).clamp(self.min_size.0, fw), (r0.h as f64 / kf).clamp(self.min_size.1, fh));
        self.bbox = BBox::from_irect(&r0);
        Ok(())
    }

    pub(crate) fn set_whole_model(&mut self, m: Model) {
        self.models[0] = m;
    }

    pub(crate) fn whole_model(&self) -> &Model {
        &self.models[0]
    }

    /// Descriptor of window `i` of `covs` (rectangle `pr`) as part `part` of a window:
    /// its covariance, size-normalised, and with `beta` > 0 embedded with its mean.
    fn descriptor(&self, covs: &PackedCovs, i: usize, pr: &IRect, part: usize) -> SymMat {
        let mut u = [0.0f64; PACKED_MAX];
        let e = self.descriptor_packed(covs, i, pr, part, &mut u);
        SymMat::from_upper(e, &u)
    }

    /// [`Self::descriptor`] as a packed upper triangle (the scoring loop: no matrix
    /// copies); returns its dimension (`d`, or `d + 1` embedded). The same values as
    /// `SymMat::gaussian_embedding` of the normalised covariance.
    #[inline(always)]
    fn descriptor_packed(
        &self,
        covs: &PackedCovs,
        i: usize,
        pr: &IRect,
        part: usize,
        out: &mut [f64; PACKED_MAX],
    ) -> usize {
        crate::dispatch_d!(self.d, descriptor_fixed(self, covs, i, pr, part, out))
    }

    /// Distance of part `part`'s model to window `i` of `covs` (`u`: scratch, reused by
    /// the caller across parts: zeroing a fresh one per part was a memset per distance).
    #[inline(always)]
    fn part_distance(&self, covs: &PackedCovs, i: usize, pr: &IRect, part: usize, u: &mut [f64; PACKED_MAX]) -> f64 {
        let e = self.descriptor_packed(covs, i, pr, part, u);
        self.models[part].distance_packed(&u[..e * (e + 1) / 2])
    }

    /// One batch's covariances and means from the engine, checked to cover its windows.
    fn batch_covs(&self, engine: &mut dyn CovEngine, frame: &Frame, batch: &WindowBatch) -> Result<PackedCovs> {
        let covs = engine
            .covariances(frame, self.set, std::slice::from_ref(batch))?
            .pop()
            .ok_or_else(|| Error::Other("backend returned no covariances".into()))?;
        if covs.len() != batch.windows.len() || covs.means.len() != covs.len() * covs.d {
            return Err(Error::Other(format!(
                "backend returned {} covariances for {} windows",
                covs.len(),
                batch.windows.len()
            )));
        }
        Ok(covs)
    }

    /// Covariances of every part of every window, one engine call, over `region` (the
    /// frame's search region, so the engine can reuse its tensors) or the windows' union.
    fn part_covs(
        &self,
        engine: &mut dyn CovEngine,
        frame: &Frame,
        wins: &[IRect],
        region: Option<IRect>,
    ) -> Result<PackedCovs> {
        let mut windows = Vec::with_capacity(wins.len() * self.np);
        for w in wins {
            windows.extend_from_slice(&part_rects_fixed(w, self.use_parts, self.grid));
        }
        let u = union_all(&windows);
        let region = region.map_or(u, |r| if r.contains_rect(&u) { r } else { r.union(&u) });
        self.batch_covs(engine, frame, &WindowBatch { region, windows, sub: self.set })
    }

    /// The combined part distance of window `win`, the `i`-th of `covs`' batch (the
    /// scoring loop's body; `sc`: the thread's scratch).
    #[inline(always)]
    fn window_distance(&self, covs: &PackedCovs, win: &IRect, i: usize, sc: &mut PartScratch) -> f64 {
        let np = self.np;
        let parts = part_rects_fixed(win, self.use_parts, self.grid);
        let mut ds = [0.0f64; MAX_PARTS];
        let t = |e: usize| e * (e + 1) / 2;
        // four parts at a time, then two (their factorisations interleave)
        let mut k = 0;
        while k + 3 < parts.len() {
            let four = std::array::from_fn(|j| (i * np + k + j, parts[k + j], k + j));
            [ds[k], ds[k + 1], ds[k + 2], ds[k + 3]] = self.four_distances(covs, four, sc);
            k += 4;
        }
        let [u, v, ..] = &mut sc.q;
        while k + 1 < parts.len() {
            let e = self.descriptor_packed(covs, i * np + k, &parts[k], k, u);
            let f = self.descriptor_packed(covs, i * np + k + 1, &parts[k + 1], k + 1, v);
            let ms = &self.models[k..k + 2];
            [ds[k], ds[k + 1]] = Model::distance_packed2(&ms[0], &ms[1], &u[..t(e)], &v[..t(f)]);
            k += 2;
        }
        if k < parts.len() {
            ds[k] = self.part_distance(covs, i * np + k, &parts[k], k, u);
        }
        combine_parts(&ds[..np])
    }

    /// Distances of four windows of `covs`' batch, each `(index, rectangle, part)`, to
    /// their parts' models (the four factorisations interleave; the same values as one
    /// at a time): the four-at-once step of [`Self::window_distance`] and
    /// [`Self::whole_distances`].
    #[inline(always)]
    fn four_distances(&self, covs: &PackedCovs, four: [(usize, IRect, usize); 4], sc: &mut PartScratch) -> [f64; 4] {
        let t = |e: usize| e * (e + 1) / 2;
        let PartScratch { q, l8 } = sc;
        let mut e = [0usize; 4];
        for (j, (i, r, part)) in four.iter().enumerate() {
            e[j] = self.descriptor_packed(covs, *i, r, *part, &mut q[j]);
        }
        let ms = four.map(|(_, _, part)| &self.models[part]);
        Model::distance_packed4(ms, [&q[0][..t(e[0])], &q[1][..t(e[1])], &q[2][..t(e[2])], &q[3][..t(e[3])]], l8)
    }

    /// [`Self::window_distance`] compiled for AVX2 (the same operations, so the same
    /// bits: lanes of the factorisations in wider registers).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn window_distance_avx2(&self, covs: &PackedCovs, win: &IRect, i: usize, sc: &mut PartScratch) -> f64 {
        self.window_distance(covs, win, i, sc)
    }

    /// Whole-box distances (part 0's model) of windows `wins`, the `first`-th onwards of
    /// `covs`' batch, into `out`: four at a time (their factorisations interleave; the
    /// same values as one at a time).
    #[inline(always)]
    fn whole_distances(&self, covs: &PackedCovs, wins: &[IRect], first: usize, out: &mut [f64], sc: &mut PartScratch) {
        let mut k = 0;
        while k + 3 < wins.len() {
            let four = std::array::from_fn(|j| (first + k + j, wins[k + j], 0));
            let v = self.four_distances(covs, four, sc);
            out[k..k + 4].copy_from_slice(&v);
            k += 4;
        }
        for k in k..wins.len() {
            out[k] = self.part_distance(covs, first + k, &wins[k], 0, &mut sc.q[0]);
        }
    }

    /// [`Self::whole_distances`] compiled for AVX2 (the same operations, so the same bits).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn whole_distances_avx2(
        &self,
        covs: &PackedCovs,
        wins: &[IRect],
        first: usize,
        out: &mut [f64],
        sc: &mut PartScratch,
    ) {
        self.whole_distances(covs, wins, first, out, sc)
    }

    /// The coarse grid's raw distances: each whole-box window of `batch` (all of size
    /// `size`) to the whole-box model (part 0), the same descriptor the fine stage
    /// scores (X, Y normalised by the window size, ridge, means).
    fn coarse_distances(
        &self,
        engine: &mut dyn CovEngine,
        frame: &Frame,
        batch: &WindowBatch,
        size: (i32, i32),
    ) -> Result<Vec<f64>> {
        if self.beta == 0.0 && self.ridge == 0.0 {
            // the fused path: the model brought to this window size instead of every
            // candidate normalised (a congruence, under which JBLD is invariant; the
            // candidates' relative ridge has no such counterpart, so it takes the other
            // path)
            let mut cm = self.models[0].cov;
            if self.xy != (None, None) {
                scale_xy(&mut cm, self.xy, size.0 as f64, size.1 as f64);
            }
            return engine.score(frame, self.set, batch, &Model::new(self.models[0].metric, cm));
        }
        // whole-box descriptors as the fine stage scores them (normalised, ridge, means)
        let covs = self.batch_covs(engine, frame, batch)?;
        let mut raw = vec![0.0; batch.windows.len()];
        #[cfg(target_arch = "x86_64")]
        let avx2 = std::is_x86_feature_detected!("avx2");
        raw.par_chunks_mut(64).zip(batch.windows.par_chunks(64)).enumerate().for_each(|(c, (out, wins))| {
            PART_SCRATCH.with(|sc| {
                let sc = &mut *sc.borrow_mut();
                #[cfg(target_arch = "x86_64")]
                if avx2 {
                    // SAFETY: the CPU has AVX2 (checked above)
                    return unsafe { self.whole_distances_avx2(&covs, wins, c * 64, out, sc) };
                }
                self.whole_distances(&covs, wins, c * 64, out, sc)
            })
        });
        Ok(raw)
    }

    /// Scores windows with the part models; returns them in input order.
    fn score_parts(
        &self,
        engine: &mut dyn CovEngine,
        frame: &Frame,
        wins: &[IRect],
        region: IRect,
        prior: &(dyn Fn(&IRect) -> f64 + Sync),
    ) -> Result<Vec<Scored>> {
        let covs = std::sync::Arc::new(self.part_covs(engine, frame, wins, Some(region))?);
        let split = engine.split_windows() && crate::duo::prefer();
        let np = self.np;
        #[cfg(target_arch = "x86_64")]
        let avx2 = std::is_x86_feature_detected!("avx2");
        let score = |i: usize| {
            PART_SCRATCH.with(|sc| {
                let sc = &mut *sc.borrow_mut();
                #[cfg(target_arch = "x86_64")]
                if avx2 {
                    // SAFETY: the CPU has AVX2 (checked above)
                    return unsafe { self.window_distance_avx2(&covs, &wins[i], i, sc) };
                }
                self.window_distance(&covs, &wins[i], i, sc)
            })
        };
        let dists: Vec<f64> = if split {
            let mut d = vec![0.0; wins.len()];
            crate::duo::fill(&mut d, score);
            d
        } else {
            (0..wins.len()).into_par_iter().map(score).collect()
        };
        Ok(wins
            .iter()
            .zip(dists)
            .enumerate()
            .map(|(i, (w, dist))| Scored { win: *w, dist, cost: dist * prior(w), src: covs.clone(), first: i * np })
            .collect())
    }

    /// The normalised part covariances of a scored window (as they were scored).
    fn part_covariances(&self, s: &Scored) -> Vec<SymMat> {
        part_rects(&s.win, self.use_parts, self.grid)
            .iter()
            .enumerate()
            .map(|(k, pr)| self.descriptor(&s.src, s.first + k, pr, k))
            .collect()
    }

    fn best(scored: Vec<Scored>) -> Option<Scored> {
        let mut best: Option<Scored> = None;
        for s in scored {
            if s.cost.is_nan() {
                continue;
            }
            if best.as_ref().map_or(true, |b| s.cost < b.cost) {
                best = Some(s);
            }
        }
        best
    }

    pub(crate) fn step(
        &mut self,
        cfg: &TrackerConfig,
        conf: &mut Confidence,
        engine: &mut dyn CovEngine,
        full: &Frame,
    ) -> Result<ImprovedStep> {
        // all of this frame's engine calls see the same frame (and mostly one region)
        engine.same_frame(true);
        let r = self.step_frame(cfg, conf, engine, full);
        engine.same_frame(false);
        r
    }

    fn step_frame(
        &mut self,
        cfg: &TrackerConfig,
        conf: &mut Confidence,
        engine: &mut dyn CovEngine,
        full: &Frame,
    ) -> Result<ImprovedStep> {
        let ic = &cfg.improved;
        let scaled_frame;
        let frame = if self.k > 1.0 {
            scaled_frame = engine.downscaled(full, self.k);
            &*scaled_frame
        } else {
            full
        };
        let bounds = frame.bounds();
        // fine step in working pixels (a downscaled frame is searched at 1 px)
        let fs = ((cfg.step.max(1) as f64 / self.k).round() as i32).max(1);
        let lost = conf.lost_frames;
        // 1. prediction and search region
        let pred = if lost > 0 {
            self.anchor_centre
        } else {
            (self.centre.0 + self.velocity.0, self.centre.1 + self.velocity.1)
        };
        let pred = (pred.0.clamp(0.0, bounds.w as f64), pred.1.clamp(0.0, bounds.h as f64));
        let base = cfg.search_factor * ic.search_scale;
        let factor = if lost > 0 {
            (base * ic.search_grow.powi(lost.min(64) as i32)).min(ic.max_search_factor.max(base))
        } else {
            base
        };
        let ww = (self.size.0.round() as i32).clamp(2, bounds.w);
        let wh = (self.size.1.round() as i32).clamp(2, bounds.h);
        let sw = (self.size.0 * factor).round().max(ww as f64);
        let sh = (self.size.1 * factor).round().max(wh as f64);
        let mut region =
            IRect::new((pred.0 - sw / 2.0).round() as i32, (pred.1 - sh / 2.0).round() as i32, sw as i32, sh as i32)
                .intersect(&bounds);
        if region.w < ww {
            region.x = (pred.0.round() as i32 - ww / 2).clamp(0, bounds.w - ww);
            region.w = ww;
        }
        if region.h < wh {
            region.y = (pred.1.round() as i32 - wh / 2).clamp(0, bounds.h - wh);
            region.h = wh;
        }
        // 2. coarse grid, whole-box model at this window size
        let mut sx = ((ww as f64 * ic.coarse_frac).round() as i32).max(fs);
        let mut sy = ((wh as f64 * ic.coarse_frac).round() as i32).max(fs);
        loop {
            let n = (((region.w - ww) / sx + 1) * ((region.h - wh) / sy + 1)) as usize;
            if n <= ic.max_coarse.max(1) {
                break;
            }
            let k = (n as f64 / ic.max_coarse.max(1) as f64).sqrt();
            sx = ((sx as f64 * k).ceil() as i32).max(sx + 1);
            sy = ((sy as f64 * k).ceil() as i32).max(sy + 1);
        }
        let coarse = grid(&region, ww, wh, sx, sy);
        // the region all of this frame's windows lie in: fine positions reach half a
        // coarse step beyond the coarse grid, scales half their growth beyond that
        let smax = ic.scale_ratio.powf((ic.scale_steps.max(1) / 2) as f64 + 0.5);
        // how far the largest scale's window reaches past the current one, per side
        let gx = ((self.size.0 * smax - ww as f64) / 2.0).ceil().max(0.0) as i32;
        let gy = ((self.size.1 * smax - wh as f64) / 2.0).ceil().max(0.0) as i32;
        let mx = (sx + 1) / 2 + gx + 1;
        let my = (sy + 1) / 2 + gy + 1;
        let region = IRect::new(region.x - mx, region.y - my, region.w + 2 * mx, region.h + 2 * my).intersect(&bounds);
        let batch = WindowBatch { region, windows: coarse, sub: self.set };
        let mw = ic.motion_weight;
        let (pw, ph) = (self.size.0.max(1.0), self.size.1.max(1.0));
        let colour_map = self.colour.as_ref().map(|cm| cm.likelihood_integral(frame, &region));
        let cw = ic.colour_weight;
        let grey_map = self.template.as_ref().map(|_| engine.grey_map(frame, &region));
        let (tw, template) = (ic.template_weight, self.template.as_ref());
        let prior = |r: &IRect| {
            let c = rect_centre(r);
            let mut p = 1.0 + mw * (((c.0 - pred.0) / pw).powi(2) + ((c.1 - pred.1) / ph).powi(2));
            if let Some(m) = &colour_map {
                p *= 1.0 + cw * (1.0 - m.mean(r));
            }
            if let (Some(t), Some(g)) = (template, &grey_map) {
                p *= 1.0 + tw * (1.0 - t.ncc(g, r)) / 2.0;
            }
            p
        };
        let raw = self.coarse_distances(engine, frame, &batch, (ww, wh))?;
        // reference floor: 2% of the median coarse distance (background vs model)
        let finite: Vec<f64> = raw.iter().copied().filter(|d| d.is_finite()).collect();
        if !finite.is_empty() {
            conf.set_floor(REF_FLOOR_FRAC * crate::metrics::median(&finite));
        }
        let ds: Vec<f64> = raw.iter().zip(&batch.windows).map(|(d, w)| d * prior(w)).collect();
        let mut order: Vec<usize> = (0..ds.len()).filter(|&i| !ds[i].is_nan()).collect();
        order.sort_by(|&a, &b| ds[a].total_cmp(&ds[b]).then(a.cmp(&b)));
        let mut tops: Vec<IRect> = Vec::new();
        for &i in &order {
            let w = batch.windows[i];
            if tops.iter().all(|t| (t.x - w.x).abs() > sx || (t.y - w.y).abs() > sy) {
                tops.push(w);
                if tops.len() >= ic.top_k.max(1) {
                    break;
                }
            }
        }
        if tops.is_empty() {
            return Err(Error::Other("no candidate window could be scored".into()));
        }
        // 3a. fine positions around the coarse maxima, with parts
        let mut fine: Vec<IRect> = Vec::new();
        // the best position lies within half a coarse step of a coarse maximum
        let (kx, ky) = ((sx + 1) / 2 / fs, (sy + 1) / 2 / fs);
        for t in &tops {
            for j in -ky..=ky {
                for i in -kx..=kx {
                    let x = (t.x + i * fs).clamp(0, bounds.w - ww);
                    let y = (t.y + j * fs).clamp(0, bounds.h - wh);
                    fine.push(IRect::new(x, y, ww, wh));
                }
            }
        }
        fine.sort_by_key(|r| (r.y, r.x));
        fine.dedup();
        // the rest of the frame's windows lie within the fine windows, the local
        // descent's reach and the scales' growth: one integral tensor over that (the
        // coarse grid's, over the search region, is built only at its windows' corners)
        let fu = union_all(&fine);
        let (fx, fy) = (REFINE_MOVES as i32 + gx + 1, REFINE_MOVES as i32 + gy + 1);
        let fine_region = IRect::new(fu.x - fx, fu.y - fy, fu.w + 2 * fx, fu.h + 2 * fy).intersect(&bounds);
        let mut candidates = batch.windows.len() + fine.len();
        let mut best1 = Self::best(self.score_parts(engine, frame, &fine, fine_region, &prior)?)
            .ok_or_else(|| Error::Other("no fine window could be scored".into()))?;
        // 3a'. local descent at 1 px from the best fine window (the cells' descriptors
        // change quickly with position, and a fine step above 1 px can straddle the
        // minimum): the 8 neighbours, moving while one is better, a few moves at most
        let mut seen: Vec<(i32, i32)> = fine.iter().map(|r| (r.x, r.y)).collect();
        for _ in 0..REFINE_MOVES {
            let b = best1.win;
            let mut near = Vec::new();
            for (i, j) in [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)] {
                let (x, y) = ((b.x + i).clamp(0, bounds.w - ww), (b.y + j).clamp(0, bounds.h - wh));
                if !seen.contains(&(x, y)) {
                    seen.push((x, y));
                    near.push(IRect::new(x, y, ww, wh));
                }
            }
            if near.is_empty() {
                break;
            }
            candidates += near.len();
            match Self::best(self.score_parts(engine, frame, &near, fine_region, &prior)?) {
                Some(n) if n.cost < best1.cost => best1 = n,
                _ => break,
            }
        }
        // 3b. scales at the best position
        let c1 = rect_centre(&best1.win);
        let m = (ic.scale_steps.max(1) as i32 - 1) / 2;
        let mut scaled: Vec<(f64, IRect)> = Vec::new();
        for k in 0..ic.scale_steps.max(1) as i32 {
            if k == m && ic.scale_steps % 2 == 1 {
                continue; // scale 1 is best1 itself
            }
            let s = ic.scale_ratio.powf((k - m) as f64 - if ic.scale_steps % 2 == 0 { 0.5 } else { 0.0 });
            let w = (self.size.0 * s).max(self.min_size.0).round() as i32;
            let h = (self.size.1 * s).max(self.min_size.1).round() as i32;
            let r = window_at(&bounds, c1, w, h);
            if (r.w, r.h) != (ww, wh)
                && (!self.use_parts || parts_fit(r.w, r.h, self.d, self.grid))
                && min_window_ok(r.w, r.h, self.d)
            {
                scaled.push((s, r));
            }
        }
        let mut best = best1;
        let mut best_scale = 1.0;
        if !scaled.is_empty() {
            // a change of size has to earn its place (see `scale_penalty`, `grow_penalty`)
            let size_cost = |s: f64| {
                1.0 + if s > 1.0 {
                    ic.scale_penalty + ic.grow_penalty
                } else if s < 1.0 {
                    ic.scale_penalty
                } else {
                    0.0
                }
            };
            let mut best_cost = best.cost;
            let wins: Vec<IRect> = scaled.iter().map(|s| s.1).collect();
            candidates += wins.len();
            for (sc, (s, _)) in self.score_parts(engine, frame, &wins, fine_region, &prior)?.into_iter().zip(&scaled) {
                let c = sc.cost * size_cost(*s);
                if c < best_cost {
                    best_cost = c;
                    best = sc;
                    best_scale = *s;
                }
            }
        }
        // 4. confidence, state, model update
        let a = conf.assess(best.dist);
        let new_centre = rect_centre(&best.win);
        let old = self.centre;
        if a.state != super::TrackState::Lost {
            let s = best_scale.powf(ic.scale_lr);
            self.size = (
                (self.size.0 * s).clamp(self.min_size.0, bounds.w as f64),
                (self.size.1 * s).clamp(self.min_size.1, bounds.h as f64),
            );
        }
        self.centre = new_centre;
        if a.accept {
            let g = ic.velocity_gain;
            self.velocity = (
                g * (new_centre.0 - old.0) + (1.0 - g) * self.velocity.0,
                g * (new_centre.1 - old.1) + (1.0 - g) * self.velocity.1,
            );
            self.anchor_centre = new_centre;
        } else if a.state == super::TrackState::Lost {
            self.velocity = (0.0, 0.0);
        } else {
            self.velocity = (0.5 * self.velocity.0, 0.5 * self.velocity.1);
        }
        let mut updated = false;
        if a.accept && ic.model_window > 0 {
            // descriptors in the model's coordinates: normalised by their window size
            self.recent.push_back(self.part_covariances(&best).iter().map(spd_log).collect());
            while self.recent.len() > ic.model_window {
                self.recent.pop_front();
            }
            let n = self.recent.len() as f64;
            let mut w = vec![ic.anchor_weight];
            w.extend(std::iter::repeat((1.0 - ic.anchor_weight) / n).take(self.recent.len()));
            for k in 0..self.models.len() {
                let mut logs: Vec<&DMatrix<f64>> = vec![&self.anchor_logs[k]];
                logs.extend(self.recent.iter().map(|r| &r[k]));
                if let Some(mean) = log_euclidean_mean_of_logs(&logs, &w) {
                    self.models[k] = Model::new(cfg.metric, mean);
                }
            }
            updated = true;
        }
        if a.accept {
            if let Some(cm) = self.colour.as_mut() {
                cm.update(frame, &best.win, ic.colour_lr);
            }
            if let Some(t) = self.template.as_mut() {
                t.update_from(grey_map.as_ref(), frame, &best.win, ic.template_lr);
            }
        }
        let kf = self.k;
        let (w, h) = (self.size.0 * kf, self.size.1 * kf);
        let c = (new_centre.0 * kf, new_centre.1 * kf);
        self.bbox = BBox::new(c.0 - w / 2.0 + 1.0, c.1 - h / 2.0 + 1.0, w, h);
        Ok(ImprovedStep { bbox: self.bbox, distance: best.dist, candidates, assessment: a, model_updated: updated })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_view_of_a_whole_frame_grey_map_reads_as_a_map_of_its_region() {
        let rgb: Vec<u8> = (0..60 * 50 * 3).map(|i| (i * 37 % 251) as u8).collect();
        let f = Frame::new(60, 50, rgb);
        let region = IRect::new(7, 5, 40, 33);
        let (whole, own) = (GreyMap::new(&f, &f.bounds()), GreyMap::new(&f, &region));
        let view = whole.view(&region);
        for r in [IRect::new(7, 5, 16, 16), IRect::new(20, 9, 27, 29), IRect::new(30, 20, 8, 8)] {
            assert_eq!(
                view.cell_means(&r).map(|c| c.map(f64::to_bits)),
                own.cell_means(&r).map(|c| c.map(f64::to_bits)),
                "{r:?}"
            );
            assert!(view.cell_means(&r).is_some());
        }
        // outside the region: nothing, as with the region's own map (the whole map has it)
        let out = IRect::new(40, 30, 16, 16);
        assert!(view.cell_means(&out).is_none() && own.cell_means(&out).is_none());
        assert!(whole.cell_means(&out).is_some());
    }

    #[test]
    fn parts_cover_the_window() {
        let r = IRect::new(3, 4, 11, 9);
        let p = part_rects(&r, true, 0);
        assert_eq!(p.len(), 5);
        assert_eq!(p[0], r);
        // top + bottom and left + right tile the window exactly
        assert_eq!(p[1].area() + p[2].area(), r.area());
        assert_eq!(p[3].area() + p[4].area(), r.area());
        assert_eq!(p[1].union(&p[2]), r);
        assert_eq!(p[3].union(&p[4]), r);
        assert_eq!(part_rects(&r, false, 3), vec![r]);
        assert!(parts_fit(20, 20, 11, 0) && !parts_fit(4, 4, 11, 0));
        // g x g cells tile the window: no overlap, no gap, whatever the remainder
        for g in 2..=MAX_GRID {
            for r in [IRect::new(3, 4, 11, 9), IRect::new(0, 0, 17, 50), IRect::new(5, 2, 8, 8)] {
                let p = part_rects(&r, true, g);
                assert_eq!(p.len(), 1 + g * g);
                assert_eq!(p[0], r);
                assert_eq!(p[1..].iter().map(|c| c.area()).sum::<i64>(), r.area(), "{g}: {r:?}");
                assert_eq!(union_all(&p[1..]), r);
                for (i, a) in p[1..].iter().enumerate() {
                    for b in &p[i + 2..] {
                        assert_eq!(a.intersect(b).area(), 0, "{a:?} overlaps {b:?}");
                    }
                }
            }
        }
        assert!(parts_fit(30, 30, 11, 3) && !parts_fit(9, 9, 11, 3));
    }

    #[test]
    fn packed_descriptor_is_the_gaussian_embedding() {
        // the scoring loop's packed descriptor == SymMat::gaussian_embedding of the
        // normalised covariance with the mean offset; X, Y get no mean
        let set = FeatureSet::parse("R,X,Y,Ix").unwrap();
        let mut frame_rgb = Vec::new();
        for i in 0..40 * 30 {
            frame_rgb.extend([(i * 7 % 251) as u8, (i * 13 % 241) as u8, (i * 3 % 239) as u8]);
        }
        let frame = Frame::new(40, 30, frame_rgb);
        let mut eng = crate::engine::CpuEngine::new();
        let r = IRect::new(5, 4, 24, 18);
        for (beta, nxy, ridge) in [(0.0, false, 0.0), (1.0, false, 0.01), (0.5, true, 0.1)] {
            let mut cfg = TrackerConfig { features: set, ..Default::default() };
            cfg.improved.mean_weight = beta;
            cfg.improved.ridge = ridge;
            cfg.improved.normalise_xy = nxy;
            let st = ImprovedState::new(&cfg, &mut eng, &frame, BBox::from_irect(&r)).unwrap();
            assert_eq!(st.k, 1.0);
            let w = IRect::new(8, 6, 24, 18);
            let covs = st.part_covs(&mut eng, &frame, &[w], None).unwrap();
            let parts = part_rects(&w, st.use_parts, st.grid);
            assert_eq!(covs.len(), parts.len());
            for (k, pr) in parts.iter().enumerate() {
                let got = st.descriptor(&covs, k, pr, k);
                let mut c = covs.get(k);
                if nxy {
                    scale_xy(&mut c, xy_indices(set), 1.0 / pr.w as f64, 1.0 / pr.h as f64);
                }
                for a in 0..4 {
                    c.set(a, a, c.get(a, a) * (1.0 + cfg.improved.ridge));
                }
                let want = if beta == 0.0 {
                    c
                } else {
                    let m = covs.mean(k);
                    let delta: Vec<f64> =
                        (0..4).map(|i| if i == 1 || i == 2 { 0.0 } else { beta * (m[i] - st.mu0[k][i]) }).collect();
                    assert!(delta[0] != 0.0);
                    c.gaussian_embedding(&delta)
                };
                assert_eq!(got.d, if beta == 0.0 { 4 } else { 5 });
                assert!(got.rel_frobenius(&want) < 1e-14, "beta {beta} part {k}");
                // the model of a part scores the first frame's own part at zero
                let c0 = st.part_covs(&mut eng, &frame, &[r], None).unwrap();
                assert!(
                    st.part_distance(&c0, k, &part_rects(&r, st.use_parts, st.grid)[k], k, &mut [0.0; PACKED_MAX])
                        < 1e-9
                );
            }
        }
    }

    #[test]
    fn coarse_grid_scores_the_fine_stage_descriptor() {
        // the coarse grid's distances (fused or not) are those of the whole-box
        // descriptor the fine stage builds (X, Y normalised, ridge, means), for every
        // combination of means and ridge
        let set = FeatureSet::parse("R,X,Y,Ix").unwrap();
        let rgb: Vec<u8> =
            (0..48 * 36).flat_map(|i| [(i * 7 % 251) as u8, (i * 13 % 241) as u8, (i * 3 % 239) as u8]).collect();
        let frame = Frame::new(48, 36, rgb);
        let mut eng = crate::engine::CpuEngine::new();
        let r = IRect::new(6, 5, 20, 16);
        let wins: Vec<IRect> = (0..9).map(|k| IRect::new(4 + 3 * (k % 3), 3 + 4 * (k / 3), 20, 16)).collect();
        let region = IRect::new(0, 0, 48, 36);
        for (beta, ridge) in [(0.0, 0.0), (0.0, 0.05), (1.0, 0.0), (1.0, 0.05)] {
            let mut cfg = TrackerConfig { features: set, ..Default::default() };
            cfg.improved.mean_weight = beta;
            cfg.improved.ridge = ridge;
            let st = ImprovedState::new(&cfg, &mut eng, &frame, BBox::from_irect(&r)).unwrap();
            let batch = WindowBatch { region, windows: wins.clone(), sub: set };
            let got = st.coarse_distances(&mut eng, &frame, &batch, (20, 16)).unwrap();
            let covs = st.batch_covs(&mut eng, &frame, &batch).unwrap();
            for (i, w) in wins.iter().enumerate() {
                let want = st.part_distance(&covs, i, w, 0, &mut [0.0; PACKED_MAX]);
                assert!(want > 1e-6, "window {w:?}: {want}");
                assert!(
                    (got[i] - want).abs() <= 1e-9 * want,
                    "mean_weight {beta}, ridge {ridge}, window {w:?}: coarse {} vs {want}",
                    got[i]
                );
            }
        }
    }

    #[test]
    fn worst_part_is_discarded() {
        // one occluded part (large distance) does not change the ranking
        let clean = combine_parts(&[1.0, 1.0, 1.0, 1.0, 1.0]);
        let occluded = combine_parts(&[1.0, 1.0, 1.0, 1.0, 50.0]);
        assert_eq!(clean, 4.0);
        assert_eq!(occluded, 4.0);
        assert_eq!(combine_parts(&[2.5]), 2.5);
        assert_eq!(combine_parts(&[1.0, f64::NAN]), f64::INFINITY);
    }

    #[test]
    fn xy_normalisation_is_a_congruence() {
        let set = FeatureSet::parse("R,X,Y").unwrap();
        let xy = xy_indices(set);
        assert_eq!(xy, (Some(1), Some(2)));
        let mut c = SymMat::from_rows(&[vec![4.0, 2.0, 1.0], vec![2.0, 9.0, 0.5], vec![1.0, 0.5, 16.0]]);
        scale_xy(&mut c, xy, 1.0 / 3.0, 0.25);
        assert!((c.get(1, 1) - 1.0).abs() < 1e-12 && (c.get(2, 2) - 1.0).abs() < 1e-12);
        assert!((c.get(0, 1) - 2.0 / 3.0).abs() < 1e-12 && (c.get(0, 0) - 4.0).abs() < 1e-12);
        assert_eq!(xy_indices(FeatureSet::parse("R,G").unwrap()), (None, None));
    }

    #[test]
    fn downscale_averages_blocks() {
        let mut rgb = vec![0u8; 4 * 2 * 3];
        for (i, v) in rgb.iter_mut().enumerate() {
            *v = if (i / 3) % 4 < 2 { 100 } else { 200 };
        }
        let f = Frame::new(4, 2, rgb);
        let g = downscale_with(&f, 2, false);
        assert_eq!((g.width, g.height), (2, 1));
        assert_eq!(g.pixel(0, 0), [100, 100, 100]);
        assert_eq!(g.pixel(1, 0), [200, 200, 200]);
        assert_eq!(downscale_with(&f, 1, false).rgb, f.rgb);
    }

    #[test]
    fn pixel_sums_are_the_row_by_row_chain_bit_for_bit() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        // non-integer values (a likelihood's), so the order of additions shows
        let lik: Vec<f64> = (0..512).map(|_| rng.gen::<f64>()).collect();
        for (fw, fh, region) in [
            (40u32, 30u32, IRect::new(3, 2, 31, 23)),
            (9, 7, IRect::new(0, 0, 9, 7)),
            (12, 4, IRect::new(1, 0, 10, 4)),
            (8, 3, IRect::new(2, 1, 5, 2)),
            (20, 20, IRect::new(4, 4, 0, 0)),
        ] {
            let f = Frame::new(fw, fh, (0..fw * fh * 3).map(|_| rng.gen::<u8>()).collect());
            let value = |p: &[u8]| lik[colour_bin(p)];
            let got = PixelSums::new(&f, &region, value);
            let (w, h) = (region.w as usize, region.h as usize);
            let mut want = vec![0.0f64; (w + 1) * (h + 1)];
            for y in 0..h {
                let mut acc = 0.0;
                for x in 0..w {
                    acc += value(&f.pixel(region.x as u32 + x as u32, region.y as u32 + y as u32));
                    want[(y + 1) * (w + 1) + x + 1] = want[y * (w + 1) + x + 1] + acc;
                }
            }
            assert_eq!(
                got.sums.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                want.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                "{region:?}"
            );
        }
    }

    #[test]
    fn downscale_equals_the_per_pixel_definition() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for (fw, fh, k) in [
            (37u32, 23u32, 2u32),
            (40, 30, 3),
            (5, 9, 4),
            (3, 2, 5),
            (64, 48, 1),
            (150, 70, 7),
            (600, 130, 65),
            (330, 250, 2),
        ] {
            let f = Frame::new(fw, fh, (0..fw * fh * 3).map(|_| rng.gen::<u8>()).collect());
            let g = downscale_with(&f, k, false);
            assert_eq!(downscale_with(&f, k, true).rgb, g.rgb);
            let (w, h) = ((fw / k).max(1), (fh / k).max(1));
            assert_eq!((g.width, g.height), (w, h));
            let n = k * k;
            for y in 0..h {
                for x in 0..w {
                    let mut acc = [0u32; 3];
                    for yy in 0..k {
                        for xx in 0..k {
                            let p = f.pixel((x * k + xx).min(fw - 1), (y * k + yy).min(fh - 1));
                            (0..3).for_each(|c| acc[c] += p[c] as u32);
                        }
                    }
                    assert_eq!(g.pixel(x, y), acc.map(|a| ((a + n / 2) / n) as u8), "{fw}x{fh}/{k} at {x},{y}");
                }
            }
        }
    }

    #[test]
    fn resampling_by_a_real_factor_is_the_area_mean() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for (fw, fh, s) in [(37u32, 23u32, 1.5f64), (40, 30, 1.3125), (64, 48, 2.5), (9, 7, 4.75), (330, 250, 1.0625)] {
            let f = Frame::new(fw, fh, (0..fw * fh * 3).map(|_| rng.gen::<u8>()).collect());
            let g = resample_with(&f, s, false);
            assert_eq!(resample_with(&f, s, true).rgb, g.rgb, "{fw}x{fh}/{s}: two threads differ");
            let (w, h) = ((fw as f64 / s).floor() as u32, (fh as f64 / s).floor() as u32);
            assert_eq!((g.width, g.height), (w, h));
            // the definition: the mean over [x s, (x+1) s) x [y s, (y+1) s), each source
            // pixel weighted by the area it shares with that square
            let overlap =
                |i: u32, c: u32| (((c + 1) as f64).min((i + 1) as f64 * s) - (c as f64).max(i as f64 * s)).max(0.0);
            for y in 0..h {
                for x in 0..w {
                    let mut acc = [0f64; 3];
                    for sy in 0..fh {
                        for sx in 0..fw {
                            let a = overlap(x, sx) * overlap(y, sy);
                            if a > 0.0 {
                                let p = f.pixel(sx, sy);
                                (0..3).for_each(|c| acc[c] += a * p[c] as f64);
                            }
                        }
                    }
                    let want = acc.map(|v| v / (s * s));
                    let got = g.pixel(x, y);
                    for c in 0..3 {
                        // f32 accumulation, rounded to u8: within half a grey level
                        assert!(
                            (got[c] as f64 - want[c]).abs() <= 0.5 + 1e-3,
                            "{fw}x{fh}/{s} at {x},{y}: {} vs {}",
                            got[c],
                            want[c]
                        );
                    }
                }
            }
        }
        // whole factors are the exact box filter, 1 (or less) the frame itself
        let f = Frame::new(40, 30, (0..40 * 30 * 3).map(|i| (i * 7 % 251) as u8).collect());
        assert_eq!(resample_with(&f, 3.0, false).rgb, downscale_with(&f, 3, false).rgb);
        assert_eq!(resample_with(&f, 1.0, false).rgb, f.rgb);
    }

    #[test]
    fn working_factor_follows_the_side_the_short_side_and_the_step() {
        let ic = ImprovedConfig { work_side: 32.0, work_min: 20.0, work_step: 0.0625, ..Default::default() };
        // 51 x 36: geometric-mean side 42.85 -> 1.339, rounded down to 1.3125
        assert_eq!(working_factor(51.0, 36.0, &ic), 1.3125);
        // a thin box: the side rule says 1.40, its 21 px short side at most 1.05
        assert_eq!(working_factor(21.0, 95.0, &ic), 1.0);
        assert_eq!(working_factor(30.0, 95.0, &ic), 1.5);
        // never up, and 0 is full size
        assert_eq!(working_factor(10.0, 12.0, &ic), 1.0);
        assert_eq!(working_factor(500.0, 500.0, &ImprovedConfig { work_side: 0.0, ..ic.clone() }), 1.0);
        // whole factors (work_step 1) as before real factors existed: floor(side / 32)
        let whole = ImprovedConfig { work_step: 1.0, work_min: 0.0, ..ic.clone() };
        assert_eq!(working_factor(76.0, 84.0, &whole), 2.0);
        assert_eq!(working_factor(51.0, 36.0, &whole), 1.0);
        // 76 x 84: side 79.9 -> 2.497 -> 2.4375
        assert_eq!(working_factor(76.0, 84.0, &ImprovedConfig { work_min: 0.0, ..ic.clone() }), 2.4375);
        // a stored config from before real factors reads as whole factors
        let old: ImprovedConfig = serde_json::from_str(r#"{"work_side": 32.0}"#).unwrap();
        assert_eq!((old.work_step, old.work_min), (1.0, 0.0));
        assert!(ImprovedConfig { work_step: 0.0, ..ic.clone() }
            .validate()
            .unwrap_err()
            .to_string()
            .contains("work_step"));
    }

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
    fn colour_likelihood_separates_target_from_background_and_window_means_are_exact() {
        // red target on a blue-green background with a little noise
        let (w, h) = (60u32, 40u32);
        let tgt = IRect::new(20, 12, 16, 12);
        let mut rgb = Vec::new();
        for y in 0..h as i32 {
            for x in 0..w as i32 {
                let n = ((x * 31 + y * 17) % 23) as u8;
                if tgt.contains_rect(&IRect::new(x, y, 1, 1)) {
                    rgb.extend([200 + n, 30 + n, 20]);
                } else {
                    rgb.extend([20, 120 + n, 180 - n]);
                }
            }
        }
        let f = Frame::new(w, h, rgb);
        let cm = ColourModel::new(&f, &tgt);
        let region = IRect::new(5, 3, 50, 34);
        let m = cm.likelihood_integral(&f, &region);
        assert!(m.mean(&tgt) > 0.95, "target {}", m.mean(&tgt));
        let off = IRect::new(38, 3, 16, 12);
        assert!(m.mean(&off) < 0.05, "background {}", m.mean(&off));
        // window means equal the brute-force mean of the per-pixel likelihood
        let lik = |x: i32, y: i32| {
            let i = ((y as u32 * w + x as u32) * 3) as usize;
            let b = colour_bin(&f.rgb[i..i + 3]);
            let (p, q) = (cm.fg[b], cm.bg[b]);
            if p + q > 0.0 {
                p / (p + q)
            } else {
                0.5
            }
        };
        for r in [IRect::new(10, 8, 20, 15), IRect::new(5, 3, 50, 34), IRect::new(30, 20, 7, 3)] {
            let mut s = 0.0;
            for y in r.y..r.y + r.h {
                for x in r.x..r.x + r.w {
                    s += lik(x, y);
                }
            }
            let want = s / r.area() as f64;
            assert!((m.mean(&r) - want).abs() < 1e-12, "{r:?}: {} vs {want}", m.mean(&r));
        }
        // a window partly outside the map is clipped to it; wholly outside: undecided
        assert!((m.mean(&IRect::new(0, 0, 10, 10)) - m.mean(&IRect::new(5, 3, 5, 7))).abs() < 1e-12);
        assert_eq!(m.mean(&IRect::new(56, 38, 3, 2)), 0.5);
        // updating with rate 0 changes nothing, rate 1 takes the new box's histograms
        let mut c2 = cm.clone();
        c2.update(&f, &off, 0.0);
        assert_eq!(c2.fg, cm.fg);
        c2.update(&f, &off, 1.0);
        assert_eq!(c2.fg, ColourModel::new(&f, &off).fg);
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
                ..old
            },
            now
        );
        assert!(now.template_weight > 0.0);
        let back: ImprovedConfig = serde_json::from_str(&serde_json::to_string(&now).unwrap()).unwrap();
        assert_eq!(back, now);
    }

    #[test]
    fn template_cells_are_exact_and_ncc_finds_the_pattern() {
        // a bright/dark layout (a light top over a dark bottom with a bright spot) in a
        // textured frame, and the same colours in another layout further right
        let (w, h) = (80u32, 40u32);
        let tgt = IRect::new(10, 8, 16, 24);
        let val = |x: i32, y: i32| -> [u8; 3] {
            let n = ((x * 13 + y * 7) % 11) as u8;
            if tgt.contains_rect(&IRect::new(x, y, 1, 1)) {
                let (lx, ly) = (x - tgt.x, y - tgt.y);
                if ly < 8 {
                    [220, 200 - n, 190]
                } else if lx > 10 && ly > 16 {
                    [250, 250, 250 - n]
                } else {
                    [40 + n, 30, 20]
                }
            } else if x >= 50 && x < 66 && y >= 8 && y < 32 {
                if y - 8 >= 16 {
                    [220, 200 - n, 190]
                } else {
                    [40 + n, 30, 20]
                } // flipped layout
            } else {
                [100 + n, 110, 120 - n]
            }
        };
        let mut rgb = Vec::new();
        for y in 0..h as i32 {
            for x in 0..w as i32 {
                rgb.extend(val(x, y));
            }
        }
        let f = Frame::new(w, h, rgb);
        let map = GreyMap::new(&f, &f.bounds());
        // cells: the brute-force means of the grey values over the same cells, centred and
        // of unit norm
        let r = IRect::new(7, 5, 21, 29);
        let c = map.cells(&r).unwrap();
        let g = TEMPLATE_GRID as i32;
        let mut want = Vec::new();
        for j in 0..g {
            for i in 0..g {
                let (x0, x1, y0, y1) =
                    (r.x + i * r.w / g, r.x + (i + 1) * r.w / g, r.y + j * r.h / g, r.y + (j + 1) * r.h / g);
                let mut s = 0.0;
                for y in y0..y1 {
                    for x in x0..x1 {
                        let p = val(x, y);
                        s += (p[0] as f64 + p[1] as f64 + p[2] as f64) / 3.0;
                    }
                }
                want.push(s / ((x1 - x0) * (y1 - y0)) as f64);
            }
        }
        let m = want.iter().sum::<f64>() / want.len() as f64;
        let n = want.iter().map(|v| (v - m) * (v - m)).sum::<f64>().sqrt();
        for (a, b) in c.iter().zip(&want) {
            assert!((a - (b - m) / n).abs() < 1e-12);
        }
        // the template matches its own box (NCC 1), less a shifted box, and the flipped
        // layout (same colours, so the histograms cannot tell) is anti-correlated
        let t = TemplateModel::new(&f, &tgt).unwrap();
        assert!((t.ncc(&map, &tgt) - 1.0).abs() < 1e-12);
        let shifted = t.ncc(&map, &IRect::new(tgt.x + 4, tgt.y + 6, tgt.w, tgt.h));
        let flipped = t.ncc(&map, &IRect::new(50, 8, 16, 24));
        assert!(shifted < 0.5 && flipped < 0.0, "shifted {shifted}, flipped {flipped}");
        // flat windows, windows outside the map and windows narrower than the grid: 0
        assert_eq!(t.ncc(&map, &IRect::new(30, 34, 12, 6)), 0.0);
        assert_eq!(t.ncc(&GreyMap::new(&f, &IRect::new(0, 0, 40, 40)), &IRect::new(35, 5, 10, 10)), 0.0);
        assert_eq!(t.ncc(&map, &IRect::new(10, 8, g - 1, 20)), 0.0);
        // updates: rate 0 keeps the template, rate 1 takes the new box; unit norm stays
        let mut t2 = t.clone();
        t2.update(&f, &IRect::new(50, 8, 16, 24), 0.0);
        assert!(t2.t.iter().zip(&t.t).all(|(a, b)| (a - b).abs() < 1e-12));
        t2.update(&f, &IRect::new(50, 8, 16, 24), 0.5);
        assert!((t2.t.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-12);
        t2.update(&f, &IRect::new(50, 8, 16, 24), 1.0);
        assert!((t2.ncc(&map, &IRect::new(50, 8, 16, 24)) - 1.0).abs() < 1e-12);
    }
}
