//! Error type of the library: every failure names the file, line, frame or value at fault.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Bad input given by the user (a value, a box, a feature list, ...).
    #[error("{0}")]
    Input(String),
    /// A problem with a file: what was wrong, and where.
    #[error("{path}{}: {msg}", .line.map(|l| format!(":{l}")).unwrap_or_default())]
    File { path: PathBuf, line: Option<usize>, msg: String },
    #[error("I/O error on {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The GPU could not be used (no adapter, device lost, validation error, ...).
    #[error("GPU: {0}")]
    Gpu(String),
    /// Camera control failed (network, authentication, malformed reply, ...).
    #[error("camera: {0}")]
    Camera(String),
    #[error("{0}")]
    Other(String),
}

impl Error {
    pub fn input(msg: impl Into<String>) -> Error {
        Error::Input(msg.into())
    }
    pub fn file(path: impl Into<PathBuf>, line: Option<usize>, msg: impl Into<String>) -> Error {
        Error::File { path: path.into(), line, msg: msg.into() }
    }
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Error {
        Error::Io { path: path.into(), source }
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
