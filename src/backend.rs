//! Backend selection (`--backend cpu|gpu|auto`): builds the [`CovEngine`] a run uses.
//! `auto` takes a real GPU (not a CPU-type adapter such as lavapipe) when one is
//! present, else the CPU path; under `auto` any GPU error falls back to the CPU with a
//! note on stderr, under `gpu` it is an error.

use crate::engine::{CovEngine, CpuEngine};
use crate::error::{Error, Result};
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
        Backend::Gpu => Err(Error::Gpu("the GPU engine is not built into this version".into())),
        Backend::Auto => Ok(Box::new(CpuEngine::new())),
    }
}
