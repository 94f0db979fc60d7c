//! Backend selection (`--backend cpu|gpu|auto`): builds the [`CovEngine`] a run uses.
//! `auto` takes a real GPU (not a CPU-type adapter such as lavapipe) when one is
//! present, else the CPU path; under `auto` any GPU error (at start or mid-run) falls
//! back to the CPU with a note on stderr, under `gpu` it is an error.

use crate::distance::Model;
use crate::engine::{score_packed, CovEngine, CpuEngine, EngineWrapper, PackedCovs, RawCovs, WindowBatch};
use crate::error::Result;
use crate::features::FeatureSet;
use crate::gpu::GpuEngine;
use crate::image::Frame;
use std::str::FromStr;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    #[default]
    Cpu,
    Gpu,
    Auto,
}

impl FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "cpu" => Ok(Backend::Cpu),
            "gpu" => Ok(Backend::Gpu),
            "auto" => Ok(Backend::Auto),
            _ => Err(format!("unknown backend '{s}' (cpu, gpu, auto)")),
        }
    }
}

/// Creates the engine for `b`.
pub fn make_engine(b: Backend) -> Result<Box<dyn CovEngine>> {
    match b {
        Backend::Cpu => Ok(Box::new(CpuEngine::new())),
        Backend::Gpu => Ok(Box::new(GpuEngine::new()?)),
        Backend::Auto => Ok(match GpuEngine::new() {
            Ok(g) if crate::gpu::context::is_real_gpu(&g.context().info) => {
                Box::new(AutoEngine { gpu: Some(g), cpu: CpuEngine::new() })
            }
            Ok(g) => {
                eprintln!(
                    "note: --backend auto: only a CPU-type adapter ({}) was found; using the CPU engine",
                    g.context().describe()
                );
                Box::new(CpuEngine::new())
            }
            Err(e) => {
                eprintln!("note: --backend auto: {e}; using the CPU engine");
                Box::new(CpuEngine::new())
            }
        }),
    }
}

/// The GPU engine with the CPU as fallback: the first GPU error switches to the CPU
/// for the rest of the run (with a note on stderr) and the call is redone there. A
/// wrapper ([`EngineWrapper`]): every method goes to the engine in use (the GPU while
/// there is one), so the GPU's results stay packed for the caller to unpack
/// (`covariances_raw`) as they do without the wrapper. Generic over the GPU side for
/// its tests.
struct AutoEngine<G: CovEngine = GpuEngine> {
    gpu: Option<G>,
    cpu: CpuEngine,
}

impl<G: CovEngine> AutoEngine<G> {
    /// `call` on the GPU, falling back to `cpu_call` on the CPU from the first GPU
    /// error on.
    fn with_fallback<R>(
        &mut self,
        call: impl FnOnce(&mut G) -> Result<R>,
        cpu_call: impl FnOnce(&mut CpuEngine) -> Result<R>,
    ) -> Result<R> {
        if let Some(g) = &mut self.gpu {
            match call(g) {
                Ok(v) => return Ok(v),
                Err(crate::Error::Gpu(e)) => {
                    eprintln!("note: --backend auto: GPU error ({e}); continuing on the CPU");
                    self.gpu = None;
                }
                Err(e) => return Err(e),
            }
        }
        cpu_call(&mut self.cpu)
    }
}

impl<G: CovEngine> EngineWrapper for AutoEngine<G> {
    fn inner(&self) -> &dyn CovEngine {
        match &self.gpu {
            Some(g) => g,
            None => &self.cpu,
        }
    }

    fn inner_mut(&mut self) -> &mut dyn CovEngine {
        match &mut self.gpu {
            Some(g) => g,
            None => &mut self.cpu,
        }
    }

    fn device(&self) -> String {
        match &self.gpu {
            Some(g) => g.device(),
            None => format!("{} (fell back from the GPU)", self.cpu.device()),
        }
    }

    fn covariances(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<PackedCovs>> {
        self.with_fallback(|g| g.covariances(frame, set, batches), |c| c.covariances(frame, set, batches))
    }

    fn covariances_raw(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<RawCovs>> {
        self.with_fallback(|g| g.covariances_raw(frame, set, batches), |c| c.covariances_raw(frame, set, batches))
    }

    fn same_frame(&mut self, on: bool) {
        // the CPU too: a fallback within a run of calls on one frame keeps to it
        self.cpu.same_frame(on);
        if let Some(g) = &mut self.gpu {
            g.same_frame(on);
        }
    }

    fn score(&mut self, frame: &Frame, set: FeatureSet, batch: &WindowBatch, model: &Model) -> Result<Vec<f64>> {
        if self.gpu.is_some() {
            // GPU covariances (with fallback), CPU distances
            let covs = EngineWrapper::covariances(self, frame, set, std::slice::from_ref(batch))?.pop().unwrap();
            return Ok(score_packed(&covs, model));
        }
        self.cpu.score(frame, set, batch, model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::wrap::testing::{call_every_method, Recording, METHODS};

    #[test]
    fn auto_forwards_every_method_to_the_gpu_while_it_has_one() {
        let rec = Recording::default();
        let mut auto = AutoEngine { gpu: Some(rec.clone()), cpu: CpuEngine::new() };
        call_every_method(&mut auto);
        // `score` is the GPU's covariances and the CPU's distances (the fallback applies)
        let mut want = METHODS.to_vec();
        *want.last_mut().unwrap() = "covariances";
        assert_eq!(rec.calls(), want);
        assert_eq!(CovEngine::backend(&auto), "recording");
    }
}
