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
//!    descriptors; frames whose match is poor (see [`crate::tracker::Confidence`]) are not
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
//!    box's covariance keep little of where its dark and bright parts lie; the grid does.
//! 9. **Size-normalised coordinates** (`normalise_xy`): the X, Y features' rows and
//!    columns are divided by the window's width/height, so descriptors of windows of
//!    different sizes are comparable (X's variance otherwise grows with w^2 and pins
//!    the scale).
//! 10. **Working resolution** (`work_side`, `work_min`, `work_step`): the tracker works
//!     on the frame area-resampled down by a real factor, chosen on the first frame so the
//!     box's geometric-mean side is about `work_side` px but its short side not below
//!     `work_min` (so the 3 x 3 cells keep 8 px across a thin target), rounded down to a
//!     multiple of `work_step` (1: whole factors only, the exact box filter). A frame's
//!     cost is about proportional to the search region's pixels, so a large box costs
//!     about as much as one of `work_side` px.
//! 11. **Two regions**: the coarse grid's windows are read from integral tensors over
//!     the search region, which CPU engines build only at the grid's corners
//!     ([`crate::engine::lattice_of`]); the fine windows, the descent and the scales from
//!     tensors over the fine windows' neighbourhood (their reach: `REFINE_MOVES` px and
//!     the largest scale's growth), a small fraction of the region. The fine sums count
//!     from that neighbourhood's corner, so they may differ from the region's in the
//!     last bits.
//!
//! All covariances come from the [`CovEngine`] (`score` for the coarse grid of a
//! covariance-only descriptor without ridge, else `covariances`), so the mode runs on
//! every backend.
//!
//! Files: `config.rs` (settings, defaults, the gene table), `parts.rs` (part windows,
//! their combination, the working factor), `appearance.rs` (colour and template models),
//! `search.rs` (window grids), `state.rs` (the per-track state and the per-frame step).
//! The image operations it uses (resampling, grey maps) are in [`crate::image`].

pub mod appearance;
pub mod config;
pub mod parts;
mod search;
pub(crate) mod state;

/// Image operations that lived here before `crate::image`; kept so old paths still work.
pub use appearance::{ColourModel, LikelihoodMap, TemplateModel};
pub use config::{Gene, GeneKind, ImprovedConfig, GENES, MAX_GRID};
pub use parts::{combine_parts, part_rects, part_rects_fixed, parts_fit, scale_xy, working_factor, xy_indices, Parts};
