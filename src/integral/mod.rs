//! Integral tensors (Tuzel, Porikli, Meer 2006): first-order prefix sums `P` of every
//! feature and second-order prefix sums `Q` of every pairwise product, over one region.
//! Any axis-aligned window's covariance then costs `O(d^2)`:
//! `C = (Q_w - P_w P_w^T / n) / (n - 1)` with `P_w`, `Q_w` read from four corners.
//!
//! Storage: `(w+1) x (h+1)` corners, each a block of `d + d(d+1)/2` f64 values (P, then
//! Q's upper triangle row by row), so the four corner reads of a window are four short
//! contiguous runs. Sums are f64 of region-local values: exact enough that the window
//! covariance equals the two-pass direct covariance to ~1e-10 relative (tested).
//!
//! A *lattice* build ([`IntegralTensor::rebuild_lattice`]) stores only the corners at
//! given columns and rows, with a full build's values there bit for bit: a coarse grid
//! of windows reads few distinct columns and rows, and skipping the rest turns a
//! memory-bound pass (every corner's block written) into the per-pixel products alone
//! (measured: a 200 x 140 region, 11 features, 44 of 201 columns: 2.5 -> 0.6 ms).
//!
//! Features come from a stack (pixel-interleaved), from rows written on demand
//! ([`IntegralTensor::rebuild_rows`]), or read in place from whole-image planes
//! ([`IntegralTensor::rebuild_planes`]: the optimiser's trackers, each taking its own
//! features out of one frame's shared images); every way gives the same values.
//!
//! Files: [`tensor`] (the type and its reads), [`rows`] (row sources and kernels), [`full`],
//! [`split`] and [`lattice`] (build strategies).

/// Calls `f::<D, S>` with `S = D + D(D+1)/2`, the values per corner block.
macro_rules! dispatch_ds {
    ($d:expr, $f:ident ( $($args:expr),* )) => {
        match $d {
            1 => $f::<1, 2>($($args),*), 2 => $f::<2, 5>($($args),*), 3 => $f::<3, 9>($($args),*),
            4 => $f::<4, 14>($($args),*), 5 => $f::<5, 20>($($args),*), 6 => $f::<6, 27>($($args),*),
            7 => $f::<7, 35>($($args),*), 8 => $f::<8, 44>($($args),*), 9 => $f::<9, 54>($($args),*),
            10 => $f::<10, 65>($($args),*), 11 => $f::<11, 77>($($args),*), 12 => $f::<12, 90>($($args),*),
            13 => $f::<13, 104>($($args),*), 14 => $f::<14, 119>($($args),*), 15 => $f::<15, 135>($($args),*),
            16 => $f::<16, 152>($($args),*), 17 => $f::<17, 170>($($args),*), 18 => $f::<18, 189>($($args),*),
            19 => $f::<19, 209>($($args),*), 20 => $f::<20, 230>($($args),*), 21 => $f::<21, 252>($($args),*),
            22 => $f::<22, 275>($($args),*), 23 => $f::<23, 299>($($args),*), 24 => $f::<24, 324>($($args),*),
            d => panic!("descriptor dimension {d} outside 1..=24"),
        }
    };
}

mod full;
mod lattice;
mod rows;
mod split;
mod tensor;
#[cfg(test)]
mod tests;

pub use full::{PAR_VALUES, SPLIT_VALUES};
pub use rows::{PlaneCol, PlaneRows};
pub use tensor::{guard_count, upper_index, IntegralTensor, SplitTensor, SubIndex};
