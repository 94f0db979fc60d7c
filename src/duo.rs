//! Two-way fork-join for the tracker's per-frame hot path.
//!
//! A frame of the reference tracker is 0.1-0.5 ms of work in three short sections
//! (features, integral tensors, candidate windows). rayon's idle workers fall asleep
//! within tens of microseconds, and waking one costs about as much as the section it
//! was woken for, so on small frames rayon made tracking slower, not faster. [`join`]
//! hands its second closure to one helper thread that keeps spinning for
//! [`SPIN`] after each job (so back-to-back frames never wait for a wake-up) and then
//! parks. If the helper is busy (another thread's join, or a join nested in one) or
//! has not picked the job up by the time the caller is done with its own half, the
//! caller runs both halves itself: a join never waits for a sleeping thread.
//!
//! Results do not depend on who runs which half: each half is the same code on the
//! same data. Large frames on machines with more than two cores go to rayon instead
//! (see `engine`).

use std::cell::UnsafeCell;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU8, Ordering::*};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// How long the helper spins for new work after each job before it parks.
pub const SPIN: Duration = Duration::from_millis(1);

const IDLE: u8 = 0;
const CLAIMED: u8 = 1;
const POSTED: u8 = 2;
const TAKEN: u8 = 3;
const DONE: u8 = 4;

/// On cache lines of its own: the helper polls `state` while the caller works.
#[repr(align(128))]
struct Shared {
    state: AtomicU8,
    job: AtomicPtr<()>,
    parked: AtomicBool,
    thread: std::thread::Thread,
}

/// A job on the caller's stack; `run` first so the helper can call it type-erased.
#[repr(C)]
struct Job<F, R> {
    run: unsafe fn(*const ()),
    f: UnsafeCell<Option<F>>,
    out: UnsafeCell<Option<std::thread::Result<R>>>,
}

unsafe fn run_job<F: FnOnce() -> R, R>(p: *const ()) {
    // SAFETY: `p` points to a live `Job<F, R>` (the caller waits for DONE before the job
    // leaves its stack) and only the helper touches `f` and `out` between TAKEN and DONE.
    let job = unsafe { &*(p as *const Job<F, R>) };
    let f = unsafe { (*job.f.get()).take() }.expect("job run twice");
    let r = catch_unwind(AssertUnwindSafe(f));
    unsafe { *job.out.get() = Some(r) };
}

fn shared() -> Option<&'static Shared> {
    static S: OnceLock<Option<&'static Shared>> = OnceLock::new();
    *S.get_or_init(|| {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        if cores < 2 || std::env::var("COVTRACK_NO_HELPER").is_ok() {
            return None;
        }
        let (tx, rx) = std::sync::mpsc::channel::<&'static Shared>();
        let handle = std::thread::Builder::new()
            .name("covtrack-duo".into())
            .spawn(move || helper_loop(rx.recv().expect("duo helper start")))
            .ok()?;
        let s: &'static Shared = Box::leak(Box::new(Shared {
            state: AtomicU8::new(IDLE),
            job: AtomicPtr::new(std::ptr::null_mut()),
            parked: AtomicBool::new(false),
            thread: handle.thread().clone(),
        }));
        tx.send(s).ok()?;
        Some(s)
    })
}

fn helper_loop(sh: &'static Shared) {
    loop {
        let mut last = Instant::now();
        let mut n = 0u32;
        loop {
            if sh.state.load(Acquire) == POSTED && sh.state.compare_exchange(POSTED, TAKEN, AcqRel, Relaxed).is_ok() {
                let p = sh.job.load(Acquire) as *const ();
                // SAFETY: a POSTED job's first field is its `run` function (repr(C)).
                let run = unsafe { *(p as *const unsafe fn(*const ())) };
                unsafe { run(p) };
                sh.state.store(DONE, Release);
                last = Instant::now();
                continue;
            }
            std::hint::spin_loop();
            n = n.wrapping_add(1);
            if n.is_multiple_of(64) && last.elapsed() > SPIN {
                break;
            }
        }
        sh.parked.store(true, SeqCst);
        if sh.state.load(SeqCst) != POSTED {
            std::thread::park();
        }
        sh.parked.store(false, SeqCst);
    }
}

/// Runs `a` on this thread and `b` on the helper if it is free, else both here.
/// Returns both results; a panic in either is re-raised here after both are done.
pub fn join<A, B, RA, RB>(a: A, b: B) -> (RA, RB)
where
    A: FnOnce() -> RA,
    B: FnOnce() -> RB + Send,
    RB: Send,
{
    let Some(sh) = shared() else { return (a(), b()) };
    if sh.state.compare_exchange(IDLE, CLAIMED, Acquire, Relaxed).is_err() {
        return (a(), b());
    }
    let job = Job { run: run_job::<B, RB>, f: UnsafeCell::new(Some(b)), out: UnsafeCell::new(None) };
    sh.job.store(&job as *const Job<B, RB> as *mut (), Release);
    sh.state.store(POSTED, SeqCst);
    if sh.parked.load(SeqCst) {
        sh.thread.unpark();
    }
    let ra = catch_unwind(AssertUnwindSafe(a));
    let rb = if sh.state.compare_exchange(POSTED, IDLE, AcqRel, Acquire).is_ok() {
        // not picked up: take it back and run it here
        // SAFETY: the helper never saw the job (it is no longer POSTED).
        let f = unsafe { (*job.f.get()).take() }.expect("job taken back twice");
        catch_unwind(AssertUnwindSafe(f))
    } else {
        let mut spins = 0u32;
        while sh.state.load(Acquire) != DONE {
            std::hint::spin_loop();
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(4096) {
                std::thread::yield_now();
            }
        }
        // SAFETY: DONE: the helper has written `out` and no longer touches the job.
        let r = unsafe { (*job.out.get()).take() }.expect("helper finished without a result");
        sh.state.store(IDLE, Release);
        r
    };
    match (ra, rb) {
        (Ok(a), Ok(b)) => (a, b),
        (Err(p), _) | (_, Err(p)) => resume_unwind(p),
    }
}

/// Splits `data` (made of `unit`-sized pieces) into two halves at a unit boundary and
/// calls `f(first_unit, half)` on each, the second half on the helper.
pub fn split<T: Send>(data: &mut [T], unit: usize, f: impl Fn(usize, &mut [T]) + Sync) {
    let units = data.len().checked_div(unit).unwrap_or(0);
    let mid = units / 2;
    let (lo, hi) = data.split_at_mut(mid * unit);
    let f = &f;
    join(|| f(0, lo), move || f(mid, hi));
}

/// Sets `out[i] = f(i)` for every `i`: the first half here, the second on the helper
/// (where it is free). The way to split a frame's per-window work on a two-core
/// machine: rayon's second worker would share its core with the spinning helper.
pub fn fill<R: Send>(out: &mut [R], f: impl Fn(usize) -> R + Sync) {
    split(out, 1, |first, half| half.iter_mut().enumerate().for_each(|(i, o)| *o = f(first + i)));
}

/// Whether per-window work should go to [`fill`] rather than rayon: with two threads
/// or fewer (this machine) the helper is the second core; with more, rayon scales.
pub fn prefer() -> bool {
    rayon::current_num_threads() <= 2
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn join_runs_both_and_keeps_order() {
        for i in 0..2000u64 {
            let (a, b) = join(|| i * 2, move || i * 3);
            assert_eq!((a, b), (i * 2, i * 3));
        }
    }

    #[test]
    fn nested_and_concurrent_joins() {
        let hs: Vec<_> = (0..4)
            .map(|t| {
                std::thread::spawn(move || {
                    let mut s = 0u64;
                    for i in 0..500u64 {
                        let (a, (b, c)) = join(|| i + t, move || join(|| i * 2, move || i * 3));
                        s += a + b + c;
                    }
                    s
                })
            })
            .collect();
        for (t, h) in hs.into_iter().enumerate() {
            let want: u64 = (0..500u64).map(|i| i + t as u64 + i * 5).sum();
            assert_eq!(h.join().unwrap(), want);
        }
    }

    #[test]
    fn split_covers_every_unit_once() {
        let mut v = vec![0u32; 37 * 3];
        split(&mut v, 3, |first, half| {
            for (k, c) in half.chunks_mut(3).enumerate() {
                c.iter_mut().for_each(|x| *x += (first + k) as u32 + 1);
            }
        });
        for (k, c) in v.chunks(3).enumerate() {
            assert!(c.iter().all(|&x| x == k as u32 + 1), "{k}: {c:?}");
        }
    }

    #[test]
    fn panics_propagate_after_both_halves() {
        let r = std::panic::catch_unwind(|| join(|| 1, || -> i32 { panic!("boom") }));
        assert!(r.is_err());
        // the helper is still usable
        assert_eq!(join(|| 1, || 2), (1, 2));
    }
}
