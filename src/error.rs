//! The crate's error type. Every failure a user can cause (bad weights, bad images, bad
//! arguments, no GPU) is a variant with a message that names the file or tensor involved;
//! the CLI prints it and exits non-zero. Nothing a user can feed in panics.

pub use crate::gpu::failure::{FailureKind, GpuFailure};
use std::path::PathBuf;

/// Errors of the rsnet engine, planner and tools.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A weights file could not be used.
    #[error("weights {path}: {msg}")]
    Weights {
        /// The file that was read.
        path: PathBuf,
        /// What is wrong with it (naming the tensor where there is one).
        msg: String,
    },
    /// An image could not be read or is unsuitable.
    #[error("image {path}: {msg}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// What is wrong with it.
        msg: String,
    },
    /// Input of the wrong size or with non-finite values.
    #[error("invalid input: {0}")]
    Input(String),
    /// No usable GPU adapter or a GPU failure, classified ([`FailureKind`]: unavailable,
    /// device lost, out of memory, timed out, other) so callers can react to each.
    #[error("GPU: {0}")]
    Gpu(GpuFailure),
    /// A cost map, planner configuration or planner input is invalid.
    #[error("planner: {0}")]
    Planner(String),
    /// A file-system failure, with the path involved.
    #[error("{path}: {source}")]
    Io {
        /// The path that failed.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Anything else a tool reports (CLI argument checks and the like).
    #[error("{0}")]
    Other(String),
}

/// Result with the crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// Shorthand for a weights error on `path`.
    pub fn weights(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        Error::Weights {
            path: path.into(),
            msg: msg.into(),
        }
    }
    /// The kind of a GPU failure (`None` for every other error).
    pub fn gpu_kind(&self) -> Option<FailureKind> {
        match self {
            Error::Gpu(f) => Some(f.kind),
            _ => None,
        }
    }
    /// Shorthand for an I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}
