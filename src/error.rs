//! The crate's error type. Every failure a user can cause (bad weights, bad images, bad
//! arguments, no GPU) is a variant with a message that names the file or tensor involved;
//! the CLI prints it and exits non-zero. Nothing a user can feed in panics.
//!
//! Text that comes from a file or an argument (labels, tensor names, YAML values, pickle
//! globals) goes into a message only through [`quote`] / [`quote_list`]: escaped (no raw
//! newlines or terminal escape sequences can forge a log line) and truncated (a file with a
//! million labels cannot make a megabyte-long error).

pub use crate::failure::{FailureKind, GpuFailure};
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
    /// A file could not be read: missing, not a regular file, over the size limit for
    /// what it holds, or unreadable.
    #[error("{what} {path}: {msg}")]
    File {
        /// What the file was expected to hold ("weights file", "map YAML", ...).
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
        /// The file-system error behind it, when there is one (missing, no permission, a
        /// read failure); `None` when the file is there but unsuitable (too large, not a
        /// regular file, not the format it should be). Bindings map it to their own error
        /// kinds (Python's `FileNotFoundError`, `PermissionError`).
        source: Option<std::io::Error>,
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

/// Longest quoted text, in characters, before [`quote`] truncates it.
pub const QUOTE_MAX_CHARS: usize = 64;
/// Most items [`quote_list`] shows.
pub const QUOTE_MAX_ITEMS: usize = 8;

/// `s` in double quotes, escaped like a Rust string literal (control characters, escape
/// sequences and newlines become `\n`, `\u{1b}`, ...), cut after [`QUOTE_MAX_CHARS`]
/// characters with a note of how much was left out. For every untrusted string in a message.
pub fn quote(s: &str) -> String {
    let mut out = String::with_capacity(s.len().min(QUOTE_MAX_CHARS * 2) + 2);
    out.push('"');
    for (n, c) in s.chars().enumerate() {
        if n == QUOTE_MAX_CHARS {
            let rest = s.chars().count() - n;
            out.push_str(&format!("\"… ({rest} more characters)"));
            return out;
        }
        out.extend(c.escape_debug());
    }
    out.push('"');
    out
}

/// The first [`QUOTE_MAX_ITEMS`] items, each [`quote`]d, comma-separated, and how many more
/// there are: `"a", "b", … and 999998 more`.
pub fn quote_list<S: AsRef<str>>(items: &[S]) -> String {
    let mut out: Vec<String> = items
        .iter()
        .take(QUOTE_MAX_ITEMS)
        .map(|s| quote(s.as_ref()))
        .collect();
    if items.len() > QUOTE_MAX_ITEMS {
        out.push(format!("… and {} more", items.len() - QUOTE_MAX_ITEMS));
    }
    out.join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quote_escapes_and_truncates() {
        assert_eq!(quote("grass"), "\"grass\"");
        assert_eq!(
            quote("a\nrsnet: ok\u{1b}[2J"),
            "\"a\\nrsnet: ok\\u{1b}[2J\""
        );
        let long = "x".repeat(1000);
        let q = quote(&long);
        assert!(q.len() < 120, "{q}");
        assert!(q.ends_with("(936 more characters)"), "{q}");
        let many: Vec<String> = (0..1_000_000).map(|i| format!("c{i}")).collect();
        let l = quote_list(&many);
        assert!(l.len() < 200, "{l}");
        assert!(l.ends_with("… and 999992 more"), "{l}");
    }
}
