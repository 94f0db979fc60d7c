//! Full builds: every corner of the region, one thread (fused prefix sums row by row) or,
//! for very large regions, a two-pass build parallel over rows and columns.

use super::rows::{accumulate_pixel, Rows};
use crate::features::MAX_FEATURES;

/// Prefix sums in one pass (regions below [`PAR_VALUES`]): each corner block is the
/// row's running sums plus the block above, `acc + above`, the same additions as the
/// two-pass [`build_fixed`], so the same values. With the block size `S` known at compile
/// time the loops unroll and the running sums can live in registers.
pub(super) fn build_fused<const D: usize, const S: usize>(
    src: &mut impl Rows<D, S>,
    w: usize,
    h: usize,
    data: &mut [f64],
) {
    debug_assert_eq!(S, D + D * (D + 1) / 2);
    let row = (w + 1) * S;
    for y in 0..h {
        let mut acc = [0.0f64; S];
        let (above, below) = data.split_at_mut((y + 1) * row);
        let up = &above[y * row..(y + 1) * row];
        let here = &mut below[..row];
        src.fused(y, &mut acc, &mut here[S..], &up[S..]);
    }
}

/// Integral tensors of at least this many values are built on two threads when the
/// engine allows it ([`IntegralTensor::rebuild_with`]): about 0.1 ms of work, so the
/// hand-over per row costs little.
pub const SPLIT_VALUES: usize = 150_000;

/// Integral tensors of at least this many values are built with two threads.
pub const PAR_VALUES: usize = 8_000_000;

/// Prefix sums for a fixed dimension `D`. Small regions: one fused pass. Large ones: two
/// passes that each run in parallel and give the same bits: (1) every row's running
/// sums of features and products, written into that row; (2) each row adds the
/// finished row above it.
pub(super) fn build_fixed<const D: usize>(feat: &[f64], w: usize, h: usize, data: &mut [f64]) {
    use rayon::prelude::*;
    let s = D + D * (D + 1) / 2;
    let row = (w + 1) * s;
    let row_pass = |(y, here_row): (usize, &mut [f64])| {
        let mut acc = [0.0f64; MAX_FEATURES + MAX_FEATURES * (MAX_FEATURES + 1) / 2];
        let acc = &mut acc[..s];
        for x in 0..w {
            let f: &[f64; D] = feat[(y * w + x) * D..(y * w + x + 1) * D].try_into().unwrap();
            accumulate_pixel(acc, f);
            let o = (x + 1) * s;
            here_row[o..o + s].copy_from_slice(acc);
        }
    };
    let rows = &mut data[row..];
    rows.par_chunks_mut(row).enumerate().for_each(row_pass);
    // vertical pass: split the columns among threads, each walks all rows
    let mid = (row / 2 / s) * s;
    let ptr = SyncPtr(data.as_mut_ptr());
    let len = data.len();
    let pass = move |c0: usize, c1: usize| {
        for y in 1..h {
            for c in c0..c1 {
                let i = (y + 1) * row + c;
                debug_assert!(i < len);
                // SAFETY: i and i - row are in bounds ((h+1) rows of `row` values);
                // the two threads touch disjoint column ranges [c0, c1).
                unsafe { *ptr.at(i) += *ptr.at(i - row) };
            }
        }
    };
    rayon::join(|| pass(0, mid), || pass(mid, row));
}

/// A raw pointer the two halves of the vertical pass share: they write disjoint column
/// ranges of every row, so no element is accessed by both threads.
#[derive(Clone, Copy)]
pub(super) struct SyncPtr(pub(super) *mut f64);
unsafe impl Send for SyncPtr {}
unsafe impl Sync for SyncPtr {}
impl SyncPtr {
    #[inline(always)]
    pub(super) unsafe fn at(&self, i: usize) -> *mut f64 {
        self.0.add(i)
    }
}
