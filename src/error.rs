//! The library's error type. Every failure names the file, line, frame or value at fault,
//! and each kind of failure is its own variant, so library users can match on what went
//! wrong (a bad frame, malformed ground truth, no GPU, a camera refusing, a checkpoint from
//! another run) instead of parsing messages.

use std::path::PathBuf;

fn at(path: &std::path::Path, line: &Option<usize>) -> String {
    format!("{}{}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())
}

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Bad input given by the user: a value, a box, a feature list, a combination of options.
    #[error("{0}")]
    Usage(String),
    /// A sequence that cannot be read: a missing, corrupt or undecodable frame, an empty
    /// folder, a video the decoder cannot open.
    #[error("{}: {msg}", at(path, line))]
    Sequence { path: PathBuf, line: Option<usize>, msg: String },
    /// Malformed ground truth or results file (`x,y,w,h` per line).
    #[error("{}: {msg}", at(path, line))]
    GroundTruth { path: PathBuf, line: Option<usize>, msg: String },
    /// Any other file with the wrong content (calibration JSON, tables, ...).
    #[error("{}: {msg}", at(path, line))]
    File { path: PathBuf, line: Option<usize>, msg: String },
    /// A checkpoint or shard that cannot be resumed from (corrupt, other version, other run).
    #[error("{}: {msg}", path.display())]
    Checkpoint { path: PathBuf, msg: String },
    #[error("I/O error on {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The GPU could not be used (no adapter, device lost, validation error, ...).
    #[error("GPU: {0}")]
    Gpu(String),
    /// Camera control failed (network, authentication, refusal, malformed reply, ...).
    #[error("camera: {0}")]
    Camera(String),
    /// The tracker could not go on (no candidate window could be scored, a backend gave
    /// no result).
    #[error("{0}")]
    Tracking(String),
    /// A numerical step failed (a singular system, an SVD that did not converge).
    #[error("{0}")]
    Numeric(String),
    /// Writing an output (JSON, JPEG, PNG) failed.
    #[error("{0}")]
    Output(String),
}

impl Error {
    /// Bad user input ([`Error::Usage`]).
    pub fn input(msg: impl Into<String>) -> Error {
        Error::Usage(msg.into())
    }
    /// A file with the wrong content ([`Error::File`]).
    pub fn file(path: impl Into<PathBuf>, line: Option<usize>, msg: impl Into<String>) -> Error {
        Error::File { path: path.into(), line, msg: msg.into() }
    }
    /// A sequence or frame that cannot be read ([`Error::Sequence`]).
    pub fn sequence(path: impl Into<PathBuf>, msg: impl Into<String>) -> Error {
        Error::Sequence { path: path.into(), line: None, msg: msg.into() }
    }
    /// Malformed ground truth at `line` ([`Error::GroundTruth`]).
    pub fn ground_truth(path: impl Into<PathBuf>, line: Option<usize>, msg: impl Into<String>) -> Error {
        Error::GroundTruth { path: path.into(), line, msg: msg.into() }
    }
    /// A checkpoint that cannot be used ([`Error::Checkpoint`]).
    pub fn checkpoint(path: impl Into<PathBuf>, msg: impl Into<String>) -> Error {
        Error::Checkpoint { path: path.into(), msg: msg.into() }
    }
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Error {
        Error::Io { path: path.into(), source }
    }
}

impl From<serde_json::Error> for Error {
    fn from(e: serde_json::Error) -> Error {
        Error::Output(format!("JSON: {e}"))
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_place() {
        let e = Error::ground_truth("gt.txt", Some(3), "unparsable value 'x'");
        assert_eq!(e.to_string(), "gt.txt:3: unparsable value 'x'");
        assert!(matches!(e, Error::GroundTruth { line: Some(3), .. }));
        let e = Error::sequence("img/0001.jpg", "cannot decode frame: bad");
        assert_eq!(e.to_string(), "img/0001.jpg: cannot decode frame: bad");
        assert_eq!(
            Error::checkpoint("run/checkpoint.json", "version 1, expected 2").to_string(),
            "run/checkpoint.json: version 1, expected 2"
        );
        assert!(matches!(Error::input("x"), Error::Usage(_)));
    }
}
