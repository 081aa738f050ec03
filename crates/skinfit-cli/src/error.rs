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
            Error::Input { .. } | Error::Usage(_) | Error::Io { .. } => 2,
            Error::Fit(skinfit_core::Error::Solver(_)) | Error::Internal(_) => 1,
            Error::Fit(_) => 2,
        }
    }
}
