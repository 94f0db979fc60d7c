//! Population pass on the GPU: many chromosomes' trackers, one GPU call per round.
//!
//! Scoring chromosomes one by one on the GPU pays a submission and a readback for
//! every engine call of every tracker (several per frame). Here every tracker of a pass
//! runs on its own thread with a [`Coalesced`] engine, which hands its calls to the
//! pass's coordinator (the calling thread, which owns the backend's engine) and waits.
//! Once every tracker is either waiting or done with the frame, the coordinator makes
//! *one* engine call per working frame for all waiting requests (the union of their
//! feature sets; the GPU engine builds feature images and integral tensors once over
//! the bounding box of their regions where that is smaller than the regions together;
//! asked again in halves, recursively, where the call fails, e.g. for more than the
//! device's buffer limit),
//! and hands each tracker its batches' covariances, still the device's f32 results
//! ([`RawCovs`]), which each tracker unpacks on its own thread (the coordinator, which
//! all trackers wait on, only reads them back). Rounds repeat until every tracker has
//! finished the frame. The distances stay on the trackers' threads (the CPU, in
//! parallel). With `groups` > 1 the trackers form groups whose rounds are called
//! separately, so the engine answers one group while the others compute.
//!
//! Results are those of scoring each chromosome alone on the same engine (tested on
//! lavapipe): the GPU's feature images are per-pixel functions of the frame (X, Y taken
//! back to each batch's own region exactly), and a window's covariance comes from exact
//! integer sums, so the other batches of a call change no value. Working frames and
//! grey maps come from the pass's [`FrameShared`] (kept by the sequence between passes,
//! as in the CPU pass), the same pixels as a standalone tracker's.

use super::scoring::load::LoadedSeq;
use super::scoring::pass::Track;
use crate::engine::{work_units, CovEngine, FrameShared, PackedCovs, RawCovs, WindowBatch};
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use crate::geometry::IRect;
use crate::image::Frame;
use crate::image::GreyMap;
use crate::tracker::{Tracker, TrackerConfig};
use std::sync::mpsc::{channel, sync_channel, Receiver, Sender, SyncSender};
use std::sync::Arc;

struct Request {
    /// the tracker's group (see [`track_population_coalesced`])
    group: usize,
    /// the frame the covariances are of (the sequence's, or a working frame downscaled
    /// from it), shared with the tracker
    frame: Arc<Frame>,
    set: FeatureSet,
    batches: Vec<WindowBatch>,
    /// the batches' covariances, unpacked by the tracker (on its own thread)
    reply: SyncSender<Result<Vec<RawCovs>>>,
}

enum Msg {
    Call(Request),
    /// the tracker finished the frame (`fatal`: it could not even start)
    Idle {
        group: usize,
        fatal: bool,
    },
}

/// Tells the coordinator a tracker thread is done if it panics, so the round it was in
/// completes; the coordinator then stops the pass and the join re-raises the panic.
struct PanicGuard(Sender<Msg>, usize);

impl Drop for PanicGuard {
    fn drop(&mut self) {
        if std::thread::panicking() {
            let _ = self.0.send(Msg::Idle { group: self.1, fatal: true });
        }
    }
}

/// What a tracker thread is told to do next.
struct Step {
    k: usize,
    shared: Arc<FrameShared>,
}

/// A tracker's engine in the pass: covariances from the coordinator, working frames and
/// grey maps from the frame's [`FrameShared`], work counted as a standalone run counts it.
/// Not a wrapper of another engine but the trackers' end of the pass's channel to the
/// coordinator (which owns the backend's engine), so it stays with the pass.
struct Coalesced {
    tx: Sender<Msg>,
    group: usize,
    /// the frame being tracked
    full: Arc<Frame>,
    shared: Arc<FrameShared>,
    backend: &'static str,
    device: String,
    work: f64,
}

impl CovEngine for Coalesced {
    fn backend(&self) -> &'static str {
        self.backend
    }
    fn device(&self) -> String {
        self.device.clone()
    }
    fn covariances(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<PackedCovs>> {
        for b in batches {
            self.work += work_units(b.windows.len(), b.region.area(), b.sub.len());
        }
        let (reply, rx) = sync_channel(1);
        let lost = || Error::Gpu("population pass: the coordinator stopped".into());
        // the tracker asks about the frame it was given or one downscaled from it; any
        // other (none today) is copied rather than lent
        let frame = if std::ptr::eq(Arc::as_ptr(&self.full), frame) {
            self.full.clone()
        } else {
            self.shared.downscaled_handle(frame).unwrap_or_else(|| Arc::new(frame.clone()))
        };
        self.tx
            .send(Msg::Call(Request { group: self.group, frame, set, batches: batches.to_vec(), reply }))
            .map_err(|_| lost())?;
        Ok(rx.recv().map_err(|_| lost())??.into_iter().map(RawCovs::unpack).collect())
    }
    fn downscaled(&mut self, frame: &Frame, k: f64) -> Arc<Frame> {
        self.shared.downscaled(frame, k)
    }
    fn downscaled_region(&mut self, _: &Frame, _: f64, _: &IRect) -> Option<Arc<Frame>> {
        // the pass's GPU calls name the one shared working frame
        None
    }
    fn grey_map(&mut self, frame: &Frame, region: &IRect) -> GreyMap {
        self.shared.grey_map(frame, region)
    }
    fn split_windows(&self) -> bool {
        // the pass's trackers keep the cores busy
        false
    }
}

fn copy_err(e: &Error) -> Error {
    match e {
        Error::Gpu(s) => Error::Gpu(s.clone()),
        e => Error::Tracking(e.to_string()),
    }
}

/// Answers `reqs` (all on `frame`) with one engine call; a failed call (one request's
/// bad batch, or more than the device's buffer limit, which the GPU engine checks
/// before it allocates) is asked again in halves of neighbouring regions, so an error
/// reaches only the requests that cause it. Returns the number of calls made.
fn answer(engine: &mut dyn CovEngine, frame: &Frame, mut reqs: Vec<Request>) -> usize {
    let set = reqs.iter().fold(FeatureSet::EMPTY, |u, r| u.union(r.set));
    let counts: Vec<usize> = reqs.iter().map(|r| r.batches.len()).collect();
    let mut all = Vec::with_capacity(counts.iter().sum());
    for r in reqs.iter_mut() {
        all.append(&mut r.batches);
    }
    match engine.covariances_raw(frame, set, &all) {
        Ok(covs) => {
            let mut it = covs.into_iter();
            for (r, n) in reqs.into_iter().zip(counts) {
                let _ = r.reply.send(Ok(it.by_ref().take(n).collect()));
            }
            1
        }
        Err(_) if reqs.len() > 1 => {
            let mut back = all.into_iter();
            for (r, n) in reqs.iter_mut().zip(counts) {
                r.batches = back.by_ref().take(n).collect();
            }
            reqs.sort_by_key(|r| r.batches.first().map(|b| (b.region.x, b.region.y, b.region.w, b.region.h)));
            let rest = reqs.split_off(reqs.len() / 2);
            1 + answer(engine, frame, reqs) + answer(engine, frame, rest)
        }
        Err(e) => {
            for r in reqs {
                let _ = r.reply.send(Err(copy_err(&e)));
            }
            1
        }
    }
}

/// Counts of a pass, for reports and tests.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PassStats {
    /// engine calls the coordinator made
    pub calls: u64,
    /// trackers' requests they answered
    pub requests: u64,
    /// rounds (all waiting trackers of a group answered at once)
    pub rounds: u64,
    /// seconds the coordinator spent in engine calls (the trackers waiting); the rest
    /// of the pass is the trackers' own (CPU) work
    pub engine_s: f64,
}

/// Tracks every set of `sets` over `seq` in one pass, coalescing the trackers' engine
/// calls onto `engine` (see the module header). A failed call is asked again in halves,
/// so an error reaches only the trackers whose requests cause it, as when each
/// chromosome is scored alone (which records it as that track's failure).
///
/// `groups` (at least 1) splits the trackers into that many groups (tracker `j` in
/// group `j % groups`) whose rounds are called separately: while the engine answers one
/// group, the others' trackers do their own (CPU) work, so the two overlap, at the price
/// of more calls. The tracks are the same for any number of groups.
pub fn track_population_coalesced(
    seq: &LoadedSeq,
    base: &TrackerConfig,
    sets: &[FeatureSet],
    engine: &mut dyn CovEngine,
    groups: usize,
) -> Result<(Vec<Track>, PassStats)> {
    let union = sets.iter().fold(FeatureSet::EMPTY, |u, s| u.union(*s));
    let n = seq.frames.len();
    let groups = groups.clamp(1, sets.len().max(1));
    let group_of = |j: usize| j % groups;
    let sizes: Vec<usize> = (0..groups).map(|g| (0..sets.len()).filter(|&j| group_of(j) == g).count()).collect();
    let (backend, device) = (engine.backend(), engine.device());
    let mut stats = PassStats::default();
    let (tx, rx): (Sender<Msg>, Receiver<Msg>) = channel();
    std::thread::scope(|scope| -> Result<(Vec<Track>, PassStats)> {
        let mut steps: Vec<Sender<Step>> = Vec::with_capacity(sets.len());
        let mut handles = Vec::with_capacity(sets.len());
        for (j, &s) in sets.iter().enumerate() {
            let group = group_of(j);
            let (stx, srx) = channel::<Step>();
            steps.push(stx);
            let tx = tx.clone();
            let device = device.clone();
            let cfg = TrackerConfig { features: s, ..base.clone() };
            handles.push(
                std::thread::Builder::new()
                    .stack_size(8 << 20)
                    .spawn_scoped(scope, move || -> Result<Track> {
                        let _guard = PanicGuard(tx.clone(), group);
                        let mut tracker: Option<Tracker> = None;
                        let mut track = Track { set: s, boxes: Vec::with_capacity(n), work: 0.0, error: None };
                        let mut init_err = None;
                        let mut eng: Option<Coalesced> = None;
                        while let Ok(Step { k, shared }) = srx.recv() {
                            let e = eng.get_or_insert_with(|| Coalesced {
                                tx: tx.clone(),
                                group,
                                full: seq.frames[k].clone(),
                                shared: shared.clone(),
                                backend,
                                device: device.clone(),
                                work: 0.0,
                            });
                            e.shared = shared;
                            e.full = seq.frames[k].clone();
                            let frame = &seq.frames[k];
                            let mut fatal = false;
                            if k == 0 {
                                match Tracker::new(cfg.clone(), e, frame, seq.init) {
                                    Ok(t) => {
                                        track.boxes.push(Some(t.bbox));
                                        tracker = Some(t);
                                    }
                                    Err(err) => {
                                        init_err = Some(Error::input(format!(
                                            "{}: frame 1, features {s}: {err}",
                                            seq.path.display()
                                        )));
                                        fatal = true;
                                    }
                                }
                            } else {
                                match tracker.as_mut().map(|t| t.step(e, frame)) {
                                    Some(Ok(r)) => track.boxes.push(Some(r.bbox)),
                                    Some(Err(err)) => {
                                        track.error = Some(format!("frame {}: {err}", k + 1));
                                        tracker = None;
                                        track.boxes.push(None);
                                    }
                                    None => track.boxes.push(None),
                                }
                            }
                            if tx.send(Msg::Idle { group, fatal }).is_err() {
                                break;
                            }
                        }
                        if let Some(err) = init_err {
                            return Err(err);
                        }
                        track.work = eng.map_or(0.0, |e| e.work) / (n.max(2) - 1) as f64;
                        Ok(track)
                    })
                    .map_err(|e| Error::Tracking(format!("population pass: starting a tracker thread: {e}")))?,
            );
        }
        drop(tx);
        'frames: for k in 0..n {
            let shared = Arc::new(FrameShared::with_prep(union, sets.len(), seq.prep.frame(k)));
            for st in &steps {
                if st.send(Step { k, shared: shared.clone() }).is_err() {
                    break 'frames;
                }
            }
            // per group: trackers done with the frame, requests waiting
            let mut idle = vec![0usize; groups];
            let mut fatal = false;
            let mut pending: Vec<Vec<Request>> = (0..groups).map(|_| Vec::new()).collect();
            while idle.iter().sum::<usize>() < sets.len() {
                let g = match rx.recv() {
                    Ok(Msg::Call(r)) => {
                        let g = r.group;
                        pending[g].push(r);
                        g
                    }
                    Ok(Msg::Idle { group, fatal: f }) => {
                        idle[group] += 1;
                        fatal |= f;
                        group
                    }
                    // every tracker thread ended (one panicked): the join below says why
                    Err(_) => break 'frames,
                };
                if !pending[g].is_empty() && pending[g].len() + idle[g] == sizes[g] {
                    stats.rounds += 1;
                    stats.requests += pending[g].len() as u64;
                    // one call per working frame (the full frame, each downscaled one)
                    let mut by_frame: Vec<(Arc<Frame>, Vec<Request>)> = Vec::new();
                    for r in pending[g].drain(..) {
                        match by_frame.iter_mut().find(|b| Arc::ptr_eq(&b.0, &r.frame)) {
                            Some(b) => b.1.push(r),
                            None => by_frame.push((r.frame.clone(), vec![r])),
                        }
                    }
                    for (frame, reqs) in by_frame {
                        let t0 = std::time::Instant::now();
                        stats.calls += answer(engine, &frame, reqs) as u64;
                        stats.engine_s += t0.elapsed().as_secs_f64();
                    }
                }
            }
            if fatal {
                break;
            }
        }
        drop(steps);
        let mut tracks = Vec::with_capacity(handles.len());
        let mut first_err = None;
        for h in handles {
            match h.join() {
                Ok(Ok(t)) => tracks.push(t),
                Ok(Err(e)) => {
                    first_err.get_or_insert(e);
                }
                Err(p) => std::panic::resume_unwind(p),
            }
        }
        if let Some(e) = first_err {
            return Err(e);
        }
        Ok((tracks, stats))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::CpuEngine;
    use crate::optimiser::scoring::load::load_sequence;
    use crate::optimiser::scoring::pass::track_independent;
    use std::path::Path;

    fn crossing(frames: usize) -> LoadedSeq {
        load_sequence(&Path::new(env!("CARGO_MANIFEST_DIR")).join("testdata/Crossing"), Some(frames)).unwrap()
    }

    fn sets() -> Vec<FeatureSet> {
        ["R,G,B,X,Y", "G,Iy,Iyy", "X,Y,Mag", "all", "B,Y,Ixx,Dir"]
            .iter()
            .map(|s| FeatureSet::parse(s).unwrap())
            .collect()
    }

    /// The CPU engine with a buffer limit (a call over it fails, as on the GPU), counting
    /// calls, failing every call that
    /// asks for `bad` after its first `ok_calls` such calls (when `empty`, answering
    /// those batches with no covariances, which the original tracker does not expect:
    /// it panics).
    struct Faulty {
        inner: CpuEngine,
        cap: Option<u64>,
        calls: usize,
        /// the most one batch alone needs
        largest: u64,
        bad: FeatureSet,
        ok_calls: usize,
        empty: bool,
    }

    fn faulty(cap: Option<u64>, bad: FeatureSet, ok_calls: usize, empty: bool) -> Faulty {
        Faulty { inner: CpuEngine::new(), cap, calls: 0, largest: 0, bad, ok_calls, empty }
    }

    impl CovEngine for Faulty {
        fn backend(&self) -> &'static str {
            "test"
        }
        fn device(&self) -> String {
            "test engine".into()
        }
        fn covariances(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<PackedCovs>> {
            self.calls += 1;
            // the integral tensors of the call's distinct regions, as the GPU checks them
            let need = |set: FeatureSet, r: &IRect| {
                let d = set.len() as u64;
                (d + d * (d + 1) / 2) * (r.w as u64 + 1) * (r.h as u64 + 1) * 8
            };
            for b in batches {
                self.largest = self.largest.max(need(b.sub, &b.region));
            }
            if let Some(cap) = self.cap {
                let mut regions: Vec<IRect> = batches.iter().map(|b| b.region).collect();
                regions.sort_by_key(|r| (r.x, r.y, r.w, r.h));
                regions.dedup();
                let bytes: u64 = regions.iter().map(|r| need(set, r)).sum();
                if bytes > cap {
                    return Err(Error::Gpu(format!("{bytes} bytes exceed the {cap}-byte limit")));
                }
            }
            if batches.iter().any(|b| b.sub == self.bad) {
                if self.ok_calls == 0 {
                    if self.empty {
                        let mut v = self.inner.covariances(frame, set, batches)?;
                        for (c, b) in v.iter_mut().zip(batches) {
                            if b.sub == self.bad {
                                *c = PackedCovs { d: b.sub.len(), data: Vec::new(), means: Vec::new() };
                            }
                        }
                        return Ok(v);
                    }
                    return Err(Error::Gpu("injected fault".into()));
                }
                self.ok_calls -= 1;
            }
            self.inner.covariances(frame, set, batches)
        }
    }

    #[test]
    fn coalesced_pass_equals_independent_runs_and_isolates_errors() {
        let seq = crossing(10);
        let cfg = TrackerConfig::default();
        let ss = sets();
        // alone on an engine without the CPU's fused scoring (as the GPU's)
        let mut plain = faulty(None, FeatureSet::EMPTY, 0, false);
        let alone: Vec<Track> = ss.iter().map(|&s| track_independent(&seq, &cfg, s, &mut plain).unwrap()).collect();
        let mut eng = faulty(None, FeatureSet::EMPTY, 0, false);
        let (pop, stats) = track_population_coalesced(&seq, &cfg, &ss, &mut eng, 1).unwrap();
        for (a, b) in pop.iter().zip(&alone) {
            assert_eq!(a.boxes, b.boxes, "features {}", a.set);
            assert_eq!(a.work.to_bits(), b.work.to_bits(), "features {}", a.set);
            assert!(a.error.is_none() && a.boxes.len() == 10);
        }
        // every round is one call: far fewer calls than requests (5 trackers, most of
        // them waiting in most rounds)
        assert_eq!(stats.calls as usize, eng.calls);
        assert_eq!(stats.calls, stats.rounds);
        assert!(stats.requests >= 4 * stats.calls, "{stats:?}");
        // a buffer limit below a round's needs (but above any one tracker's) splits its
        // calls, with the same tracks
        let mut small = faulty(Some(eng.largest * 3 / 2), FeatureSet::EMPTY, 0, false);
        let (split, st2) = track_population_coalesced(&seq, &cfg, &ss, &mut small, 1).unwrap();
        assert!(st2.calls > stats.calls, "{st2:?} vs {stats:?}");
        assert_eq!(st2.requests, stats.requests);
        for (a, b) in split.iter().zip(&alone) {
            assert_eq!(a.boxes, b.boxes, "features {}", a.set);
        }
        // groups of trackers called separately: the same tracks, each group's rounds
        // their own calls
        for groups in [2, 3, 9] {
            let mut eng_g = faulty(None, FeatureSet::EMPTY, 0, false);
            let (grouped, stg) = track_population_coalesced(&seq, &cfg, &ss, &mut eng_g, groups).unwrap();
            for (a, b) in grouped.iter().zip(&alone) {
                assert_eq!(a.boxes, b.boxes, "features {}, {groups} groups", a.set);
                assert_eq!(a.work.to_bits(), b.work.to_bits(), "features {}", a.set);
            }
            assert_eq!((stg.calls, stg.requests), (stg.rounds, stats.requests), "{groups} groups: {stg:?}");
            assert!(stg.calls > stats.calls, "{groups} groups: {stg:?} vs {stats:?}");
        }
        // a call failing for one chromosome's batches fails that tracker only (with one
        // group or two)
        let bad = ss[1];
        for groups in [1, 2] {
            let mut failing = faulty(None, bad, 12, false);
            let (pop, _) = track_population_coalesced(&seq, &cfg, &ss, &mut failing, groups).unwrap();
            for (a, b) in pop.iter().zip(&alone) {
                if a.set == bad {
                    let e = a.error.as_deref().unwrap_or_default();
                    assert!(e.starts_with("frame ") && e.contains("injected fault"), "{e}");
                    assert!(a.boxes.last().unwrap().is_none() && a.boxes.len() == 10);
                } else {
                    assert!(a.error.is_none());
                    assert_eq!(a.boxes, b.boxes, "features {}", a.set);
                }
            }
        }
        // a tracker that cannot start fails the pass with the sequence and features named
        let mut no_start = faulty(None, bad, 0, false);
        let e = track_population_coalesced(&seq, &cfg, &ss, &mut no_start, 1).unwrap_err().to_string();
        assert!(e.contains("Crossing") && e.contains("frame 1") && e.contains(&bad.to_string()), "{e}");
        // a tracker thread that panics while the others work ends the pass with its panic
        // (no hang): the original tracker unwraps the model covariance it asks for
        let orig = TrackerConfig { mode: crate::tracker::Mode::Original, ..cfg.clone() };
        for groups in [1, 2] {
            let mut panicky = faulty(None, bad, 0, true);
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                track_population_coalesced(&seq, &orig, &ss, &mut panicky, groups)
            }));
            assert!(r.is_err(), "the panic was lost ({groups} groups)");
        }
    }
}
