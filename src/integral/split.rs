//! The two-thread full build: the region's rows split between two threads, the second
//! starting from the first's running sums handed over row by row.

use super::rows::row_kernel;

/// The running sums of a row handed from the thread building its left half to the one
/// building its right half, row by row ([`build_fused_split`], [`build_lattice`]).
pub(super) struct HandOver<const S: usize> {
    pub(super) handed: Vec<std::sync::OnceLock<[f64; S]>>,
    /// the left half unwound: the right one stops waiting
    pub(super) abandoned: std::sync::atomic::AtomicBool,
}

impl<const S: usize> HandOver<S> {
    pub(super) fn new(rows: usize) -> HandOver<S> {
        HandOver { handed: (0..rows).map(|_| std::sync::OnceLock::new()).collect(), abandoned: Default::default() }
    }

    /// The left half's running sums at the end of row `y`.
    pub(super) fn give(&self, y: usize, acc: [f64; S]) {
        let _ = self.handed[y].set(acc);
    }

    /// Waits for row `y`'s (`None`: the left half unwound).
    pub(super) fn take(&self, y: usize) -> Option<[f64; S]> {
        use std::sync::atomic::Ordering;
        let mut spins = 0u32;
        loop {
            if let Some(a) = self.handed[y].get() {
                return Some(*a);
            }
            if self.abandoned.load(Ordering::Acquire) {
                return None;
            }
            std::hint::spin_loop();
            // should both threads ever share one core, let the left half run
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(4096) {
                std::thread::yield_now();
            }
        }
    }

    /// Runs `left` here and `right` on the duo helper ([`crate::duo::join`]); should
    /// `left` unwind, `right` is told to stop waiting.
    pub(super) fn join(&self, left: impl FnOnce(), right: impl FnOnce() + Send) {
        struct Guard<'a>(&'a std::sync::atomic::AtomicBool, bool);
        impl Drop for Guard<'_> {
            fn drop(&mut self) {
                if !self.1 {
                    self.0.store(true, std::sync::atomic::Ordering::Release);
                }
            }
        }
        crate::duo::join(
            || {
                let mut g = Guard(&self.abandoned, false);
                left();
                g.1 = true;
            },
            right,
        );
    }
}

/// [`build_fused`] on two threads ([`crate::duo::join`]), the same values: this thread
/// builds the left half of every row's corner blocks, the helper the right half, each
/// right half starting from the running sums its row's left half ended with (handed
/// over row by row, so the helper trails by at most a row). Each value is the same
/// chain of additions as in the one-thread build.
pub(super) fn build_fused_split<const D: usize, const S: usize>(feat: &[f64], w: usize, h: usize, data: &mut [f64]) {
    let row = (w + 1) * S;
    let c = w / 2;
    // corner columns 0..=c (pixels 0..c) on the left, c+1..=w (pixels c..w) on the right
    let (mut lefts, mut rights): (Vec<&mut [f64]>, Vec<&mut [f64]>) =
        data[..(h + 1) * row].chunks_mut(row).map(|r| r.split_at_mut((c + 1) * S)).unzip();
    let ho = HandOver::<S>::new(h);
    let kernel = row_kernel::<D, S>();
    ho.join(
        || {
            for y in 0..h {
                let mut acc = [0.0f64; S];
                let (above, below) = lefts.split_at_mut(y + 1);
                let (up, here) = (&*above[y], &mut *below[0]);
                kernel(&mut acc, &feat[y * w * D..(y * w + c) * D], &mut here[S..], &up[S..]);
                ho.give(y, acc);
            }
        },
        || {
            for y in 0..h {
                let Some(mut acc) = ho.take(y) else { return };
                let (above, below) = rights.split_at_mut(y + 1);
                let (up, here) = (&*above[y], &mut *below[0]);
                kernel(&mut acc, &feat[(y * w + c) * D..(y + 1) * w * D], here, up);
            }
        },
    );
}
