//! Backend selection (`--backend cpu|gpu|auto`): builds the [`CovEngine`] a run uses.
//! `auto` takes a real GPU (not a CPU-type adapter such as lavapipe) when one is
//! present, else the CPU path; under `auto` any GPU error (at start or mid-run) falls
//! back to the CPU with a note on stderr, under `gpu` it is an error.

use crate::engine::{CovEngine, CpuEngine, PackedCovs, WindowBatch};
use crate::error::Result;
use crate::features::{FeatureSet, Frame};
use crate::gpu::GpuEngine;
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
/// for the rest of the run (with a note on stderr) and the call is redone there.
struct AutoEngine {
    gpu: Option<GpuEngine>,
    cpu: CpuEngine,
}

impl CovEngine for AutoEngine {
    fn backend(&self) -> &'static str {
        if self.gpu.is_some() {
            "gpu"
        } else {
            "cpu"
        }
    }

    fn device(&self) -> String {
        match &self.gpu {
            Some(g) => g.device(),
            None => format!("{} (fell back from the GPU)", self.cpu.device()),
        }
    }

    fn covariances(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<PackedCovs>> {
        if let Some(g) = &mut self.gpu {
            match g.covariances(frame, set, batches) {
                Ok(v) => return Ok(v),
                Err(crate::Error::Gpu(e)) => {
                    eprintln!("note: --backend auto: GPU error ({e}); continuing on the CPU");
                    self.gpu = None;
                }
                Err(e) => return Err(e),
            }
        }
        self.cpu.covariances(frame, set, batches)
    }

    fn same_frame(&mut self, on: bool) {
        self.cpu.same_frame(on);
    }

    fn score(
        &mut self,
        frame: &Frame,
        set: FeatureSet,
        batch: &WindowBatch,
        model: &crate::distance::Model,
    ) -> Result<Vec<f64>> {
        if self.gpu.is_some() {
            // the default method: GPU covariances (with fallback), CPU distances
            let covs = self.covariances(frame, set, std::slice::from_ref(batch))?.pop().unwrap();
            return Ok(crate::engine::score_packed(&covs, model));
        }
        self.cpu.score(frame, set, batch, model)
    }
}
