//! Lattice builds: only the corners at given columns and rows, with a full build's values
//! there bit for bit (a coarse grid of windows reads few distinct columns and rows).

use super::rows::{lattice_kernel, Flat, Rows};
use super::split::HandOver;

/// [`IntegralTensor::rebuild_lattice`]'s build: `vacc` holds each lattice column's
/// corner block of the row reached, `data` receives them at the lattice rows. With
/// `two_threads`, the helper takes the lattice columns right of the middle pixel,
/// continuing each row's running sums from where this thread's left half ended them
/// (handed over row by row, as in [`build_fused_split`]): the same chains, the same bits.
pub(super) fn build_lattice<const D: usize, const S: usize>(
    feat: &[f64],
    w: usize,
    cols: &[usize],
    rows: &[usize],
    vacc: &mut [f64],
    data: &mut [f64],
    two_threads: bool,
) {
    let nc = cols.len();
    let c = w / 2;
    let split = cols.partition_point(|&x| x <= c);
    if !two_threads || rows.is_empty() || split == 0 || split == nc {
        return build_lattice_one::<D, S>(&mut Flat { feat, n: w * D }, cols, rows, vacc, data);
    }
    let (last_col, last_row) = (cols[nc - 1], rows[rows.len() - 1]);
    let r0 = lattice_zero_row::<S>(nc, rows, data);
    // the lattice rows' blocks, cut at the split column
    let (mut lefts, mut rights): (Vec<&mut [f64]>, Vec<&mut [f64]>) =
        data[r0 * nc * S..rows.len() * nc * S].chunks_mut(nc * S).map(|r| r.split_at_mut(split * S)).unzip();
    let (va, vb) = vacc.split_at_mut(split * S);
    let (ca, cb) = cols.split_at(split);
    let kernel = lattice_kernel::<D, S>();
    let ho = HandOver::<S>::new(last_row);
    // corner row `rows[r0 + ri]` is complete after pixel row `y` = that row - 1
    let is_lattice_row = |ri: usize, y: usize| rows.get(r0 + ri) == Some(&(y + 1));
    ho.join(
        || {
            let mut ri = 0;
            for y in 0..last_row {
                let mut acc = [0.0f64; S];
                kernel(&mut acc, &feat[y * w * D..(y * w + c) * D], 0, ca, va);
                ho.give(y, acc);
                if is_lattice_row(ri, y) {
                    lefts[ri].copy_from_slice(va);
                    ri += 1;
                }
            }
        },
        || {
            let mut ri = 0;
            for y in 0..last_row {
                let Some(mut acc) = ho.take(y) else { return };
                kernel(&mut acc, &feat[(y * w + c) * D..(y * w + last_col) * D], c, cb, vb);
                if is_lattice_row(ri, y) {
                    rights[ri].copy_from_slice(vb);
                    ri += 1;
                }
            }
        },
    );
}

/// Zeroes corner row 0's blocks where it is a lattice row (it is zero in a full build);
/// returns how many lattice rows that settled (0 or 1).
pub(super) fn lattice_zero_row<const S: usize>(nc: usize, rows: &[usize], data: &mut [f64]) -> usize {
    if rows.first() == Some(&0) {
        data[..nc * S].iter_mut().for_each(|v| *v = 0.0);
        1
    } else {
        0
    }
}

/// [`build_lattice`] on one thread, from any row source. Pixels right of the last
/// lattice column and below the last lattice row never reach a lattice corner.
pub(super) fn build_lattice_one<const D: usize, const S: usize>(
    src: &mut impl Rows<D, S>,
    cols: &[usize],
    rows: &[usize],
    vacc: &mut [f64],
    data: &mut [f64],
) {
    let nc = cols.len();
    if nc == 0 || rows.is_empty() {
        return;
    }
    let last_row = rows[rows.len() - 1];
    let mut ri = lattice_zero_row::<S>(nc, rows, data);
    for y in 0..last_row {
        let mut acc = [0.0f64; S];
        src.lattice(y, &mut acc, cols, vacc);
        if rows.get(ri) == Some(&(y + 1)) {
            data[ri * nc * S..(ri + 1) * nc * S].copy_from_slice(vacc);
            ri += 1;
        }
    }
}
