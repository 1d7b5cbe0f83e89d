//! One error type for the whole crate. Every variant names the thing that is wrong (file, frame,
//! vertex, byte offset) so the CLI can print it as is and exit non-zero.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The operating system refused a read or a write.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file is not what its format says it must be (truncated, corrupt, absurd header).
    #[error("{path}: {message}{}", offset.map(|o| format!(" (at byte {o})")).unwrap_or_default())]
    Format {
        path: PathBuf,
        offset: Option<u64>,
        message: String,
    },
    /// The data read fine but cannot be used (NaN, changing vertex count, too few frames...).
    #[error("{context}: {message}")]
    Invalid { context: String, message: String },
    /// The request itself is wrong (unknown extension, missing --topology, output equals input...).
    #[error("{0}")]
    Usage(String),
    /// A fault of skelcache itself, not of the input (an unexpected exception in the Python side
    /// of the bridge): said as such, so that nobody looks for a fault in their file.
    #[error("internal error ({0}); please report it")]
    Internal(String),
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io { path: path.to_path_buf(), source }
    }

    pub fn format(path: &Path, offset: Option<u64>, message: impl Into<String>) -> Self {
        Error::Format { path: path.to_path_buf(), offset, message: message.into() }
    }

    pub fn invalid(context: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid { context: context.into(), message: message.into() }
    }

    pub fn usage(message: impl Into<String>) -> Self {
        Error::Usage(message.into())
    }
}
