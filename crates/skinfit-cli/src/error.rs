//! The one error type of the command line: every failure names the file and the problem.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The input is malformed or unusable (exit code 2).
    #[error("{}: {problem}", file.display())]
    Input { file: PathBuf, problem: String },
    /// A bad option or argument (exit code 2).
    #[error("{0}")]
    Usage(String),
    /// The solver rejected the job (exit code 2 for bad options, 1 otherwise).
    #[error(transparent)]
    Fit(#[from] skinfit_core::Error),
    /// Reading or writing a file failed (exit code 2).
    #[error("{}: {source}", file.display())]
    Io {
        file: PathBuf,
        source: std::io::Error,
    },
    /// A read or a fit estimated to need `needed` bytes, more than its `limit`
    /// (`ReadOptions::max_bytes`, the option `read.max_bytes` of `CompressOptions`; exit code
    /// 2). The command line names its flag instead (`cli::describe`).
    #[error("{}", over_memory(what, *needed, *limit, "read.max_bytes"))]
    OverMemory {
        what: String,
        needed: u64,
        limit: u64,
    },
    /// A bug in skinfit (exit code 1).
    #[error("internal error: {0}")]
    Internal(String),
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// An `Input` error for `file`.
    pub fn input(file: impl AsRef<Path>, problem: impl Into<String>) -> Self {
        Error::Input {
            file: file.as_ref().to_path_buf(),
            problem: problem.into(),
        }
    }

    /// An `Io` error for `file`.
    pub fn io(file: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io {
            file: file.as_ref().to_path_buf(),
            source,
        }
    }

    /// The documented exit code: 2 for bad input or usage, 1 for internal failures.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Input { .. } | Error::Usage(_) | Error::Io { .. } | Error::OverMemory { .. } => {
                2
            }
            Error::Fit(skinfit_core::Error::Solver(_)) | Error::Internal(_) => 1,
            Error::Fit(_) => 2,
        }
    }
}

/// The message of an [`Error::OverMemory`] about `what`, calling the limit `limit_name`
/// (the need rounded up, the limit down, so that the one is always more than the other).
pub fn over_memory(what: &str, needed: u64, limit: u64, limit_name: &str) -> String {
    format!(
        "{what} needs about {} MiB, more than the {limit_name} limit of {} MiB",
        needed.div_ceil(1 << 20),
        limit >> 20
    )
}
