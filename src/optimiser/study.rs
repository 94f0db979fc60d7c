//! Scoring chromosomes by tracking ([`Study`], the optimiser's [`Scorer`]): each
//! chromosome's tracker runs over the study's sequences (a population pass, or one by
//! one with `--independent`), its tracks become a [`Record`] (accuracy, counted work)
//! and, in the MCT cost modes, its standalone per-frame time is measured
//! ([`crate::optimiser::scoring::mct`]); under `--cost calibrated` only for the
//! genotypes the cost model picks, the rest predicted ([`super::cost_model`]).

use super::cost_model::{Calibration, CalibrationParams};
use super::objectives::{MctSource, Record};
use super::problem::{PassShape, Scorer, StudyTiming};
use super::scoring::load::LoadedSeq;
use super::scoring::mct::measure_mct;
use super::scoring::pass::{track_independent, track_population, Track};
use crate::backend::{make_engine, Backend};
use crate::engine::CovEngine;
use crate::error::Result;
use crate::features::FeatureSet;
use crate::metrics::evaluate;
use crate::tracker::TrackerConfig;

/// Scoring by running the tracker over sequences.
pub struct Study {
    pub seqs: Vec<LoadedSeq>,
    pub base: TrackerConfig,
    pub backend: Backend,
    pub measure_mct: bool,
    pub mct_samples: usize,
    pub mct_repeats: usize,
    /// score chromosomes one by one on the backend's engine instead of in a population
    /// pass (the CPU's [`track_population`], or the GPU's
    /// [`super::gpu_pass::track_population_coalesced`] when the engine is a GPU)
    pub independent: bool,
    /// population passes' size and GPU groups
    pub pass: PassShape,
    /// the calibrated cost model (`--cost calibrated`): only the genotypes it picks are
    /// measured (`measure_mct` must be on), the others get its prediction
    pub calibration: Option<Calibration>,
    /// where this study's time went (tracking passes, MCT measurements)
    pub timing: StudyTiming,
    engine: Option<Box<dyn CovEngine>>,
}

impl Study {
    pub fn new(seqs: Vec<LoadedSeq>, base: TrackerConfig, backend: Backend, measure_mct: bool) -> Study {
        Study {
            seqs,
            base,
            backend,
            measure_mct,
            mct_samples: 8,
            mct_repeats: 3,
            independent: false,
            pass: PassShape::default(),
            calibration: None,
            timing: StudyTiming::default(),
            engine: None,
        }
    }

    /// Predicts the MCT of most genotypes from those measured (see [`super::cost_model`]).
    pub fn with_calibration(mut self, p: CalibrationParams) -> Study {
        self.calibration = Some(Calibration::new(p));
        self
    }

    fn engine(&mut self) -> Result<&mut dyn CovEngine> {
        if self.engine.is_none() {
            self.engine = Some(make_engine(self.backend)?);
        }
        Ok(self.engine.as_mut().unwrap().as_mut())
    }

    /// Tracks of `sets` on sequence `i` (population pass or independent runs).
    pub fn tracks(&mut self, i: usize, sets: &[FeatureSet]) -> Result<Vec<Track>> {
        if !self.independent && self.backend != Backend::Cpu {
            self.engine()?;
            let engine = self.engine.as_mut().unwrap().as_mut();
            // `auto` without a real GPU is the CPU engine: the CPU pass then
            if engine.backend() == "gpu" {
                let (tracks, stats) = super::gpu_pass::track_population_coalesced(
                    &self.seqs[i],
                    &self.base,
                    sets,
                    engine,
                    self.pass.groups,
                )?;
                self.timing.gpu_calls += stats.calls;
                self.timing.gpu_requests += stats.requests;
                self.timing.gpu_s += stats.engine_s;
                return Ok(tracks);
            }
        }
        if self.independent {
            self.engine()?;
            let engine = self.engine.as_mut().unwrap().as_mut();
            sets.iter().map(|&s| track_independent(&self.seqs[i], &self.base, s, engine)).collect()
        } else {
            track_population(&self.seqs[i], &self.base, sets)
        }
    }
}

impl Scorer for Study {
    fn units(&self, n: usize) -> u64 {
        (n * self.seqs.len()) as u64
    }

    fn score(&mut self, sets: &[FeatureSet], progress: &mut dyn FnMut(u64)) -> Result<Vec<Record>> {
        // which of them are measured (all, unless a cost model picks)
        let measure: Vec<bool> = match &mut self.calibration {
            Some(c) => (0..sets.len()).map(|j| self.measure_mct && c.measures(c.scored + j)).collect(),
            None => vec![self.measure_mct; sets.len()],
        };
        let mut recs = self.score_with(sets, &measure, progress)?;
        if let Some(c) = &mut self.calibration {
            c.scored += sets.len();
            for r in recs.iter().filter(|r| r.mct_src == MctSource::Measured) {
                c.add(r);
            }
            c.refit();
            for r in &mut recs {
                if self.measure_mct && r.mct_src == MctSource::None {
                    // picked, but no step could be timed: the model's value instead
                    r.mct_src = MctSource::Model;
                }
                c.refresh(r);
            }
        }
        Ok(recs)
    }

    fn restore(&mut self, recs: &[Record]) {
        if let Some(c) = &mut self.calibration {
            c.restore(recs);
        }
    }

    fn refresh(&self, r: &mut Record) {
        if let Some(c) = &self.calibration {
            c.refresh(r);
        }
    }

    fn confirm(&mut self, sets: &[FeatureSet]) -> Result<Vec<Record>> {
        if self.calibration.is_none() || !self.measure_mct || sets.is_empty() {
            return Ok(Vec::new());
        }
        self.score_with(sets, &vec![true; sets.len()], &mut |_| {})
    }

    fn cost_model(&self) -> Option<&Calibration> {
        self.calibration.as_ref()
    }

    fn timing(&self) -> Option<StudyTiming> {
        Some(self.timing)
    }

    fn set_pass(&mut self, p: PassShape) {
        self.pass = p;
    }

    fn resume_timing(&mut self, t: StudyTiming) {
        self.timing = t;
    }
}

impl Study {
    /// Tracks `sets` over every sequence and measures the MCT of those `measure` says
    /// (the others' `mct_src` is `Model` when a cost model will predict it, else `None`).
    fn score_with(
        &mut self,
        sets: &[FeatureSet],
        measure: &[bool],
        progress: &mut dyn FnMut(u64),
    ) -> Result<Vec<Record>> {
        let ns = self.seqs.len() as f64;
        let modelled = self.calibration.is_some() && self.measure_mct;
        let mut recs: Vec<Record> = sets
            .iter()
            .zip(measure)
            .map(|(&s, &m)| Record {
                set: s,
                mct_ms: if m { 0.0 } else { f64::NAN },
                mct_src: if m {
                    MctSource::Measured
                } else if modelled {
                    MctSource::Model
                } else {
                    MctSource::None
                },
                work: 0.0,
                cle: 0.0,
                p20: 0.0,
                auc: 0.0,
                collapsed: false,
                final_area_ratio: f64::INFINITY,
            })
            .collect();
        for i in 0..self.seqs.len() {
            for (ci, chunk) in sets.chunks(self.pass.size.max(1)).enumerate() {
                let t0 = std::time::Instant::now();
                let tracks = self.tracks(i, chunk)?;
                self.timing.track_s += t0.elapsed().as_secs_f64();
                self.timing.chromosome_frames += (chunk.len() * (self.seqs[i].frames.len() - 1)) as u64;
                for (j, t) in tracks.iter().enumerate() {
                    let r = &mut recs[ci * self.pass.size.max(1) + j];
                    let s = score_track(&self.seqs[i], t);
                    // a missing (infinite) CLE stays infinite in the mean
                    r.cle += s.cle / ns;
                    r.p20 += s.p20 / ns;
                    r.auc += s.auc / ns;
                    r.work += t.work / ns;
                    r.final_area_ratio = r.final_area_ratio.min(s.final_area_ratio);
                    r.collapsed |= s.final_area_ratio < 0.25;
                    if r.mct_src == MctSource::Measured {
                        self.engine()?;
                        let t0 = std::time::Instant::now();
                        let engine = self.engine.as_mut().unwrap().as_mut();
                        let m = measure_mct(&self.seqs[i], &self.base, t, engine, self.mct_samples, self.mct_repeats)?;
                        self.timing.mct_s += t0.elapsed().as_secs_f64();
                        self.timing.mct_measurements += 1;
                        r.mct_ms += m / ns;
                    }
                }
                progress(chunk.len() as u64);
            }
        }
        for r in &mut recs {
            if r.mct_src == MctSource::Measured && r.mct_ms.is_nan() {
                // no step could be timed
                r.mct_src = MctSource::None;
            }
        }
        Ok(recs)
    }
}

/// Accuracy measurements of one track.
pub struct TrackScore {
    pub cle: f64,
    pub p20: f64,
    pub auc: f64,
    pub final_area_ratio: f64,
}

pub fn score_track(seq: &LoadedSeq, t: &Track) -> TrackScore {
    let m = evaluate(&t.boxes, &seq.gt);
    let last = t.boxes.iter().rev().flatten().next().copied().unwrap_or(seq.init);
    TrackScore {
        cle: m.mean_centre_error,
        p20: m.precision_at_20,
        auc: m.success_auc,
        final_area_ratio: last.area() / seq.init.area().max(1e-9),
    }
}
