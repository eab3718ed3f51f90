//! One error type for the library: every message names the file (when there is one) and
//! the problem in one line, so the CLI can print it as is.

use std::path::{Path, PathBuf};

/// What went wrong, in words a user can act on.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written, or its contents are not what they claim.
    #[error("{}: {problem}", path.display())]
    File {
        /// The file concerned.
        path: PathBuf,
        /// What is wrong with it, in one line.
        problem: String,
    },
    /// An argument or a combination of inputs is invalid (sizes that disagree, …).
    #[error("{0}")]
    Invalid(String),
    /// A solve produced NaN or diverged.
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// The run was interrupted (Ctrl-C).
    #[error("interrupted")]
    Interrupted,
    /// The backend (GPU) failed or is unavailable.
    #[error("{0}")]
    Backend(String),
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// A problem with the file at `path`.
    pub fn file(path: impl AsRef<Path>, problem: impl Into<String>) -> Self {
        Error::File {
            path: path.as_ref().to_path_buf(),
            problem: problem.into(),
        }
    }

    /// An I/O error on `path`, phrased for a user.
    pub fn io(path: impl AsRef<Path>, e: std::io::Error) -> Self {
        let problem = match e.kind() {
            std::io::ErrorKind::NotFound => "no such file or folder".to_string(),
            std::io::ErrorKind::PermissionDenied => "permission denied".to_string(),
            std::io::ErrorKind::UnexpectedEof => "file is truncated".to_string(),
            _ => e.to_string(),
        };
        Error::file(path, problem)
    }

    /// An invalid input.
    pub fn invalid(msg: impl Into<String>) -> Self {
        Error::Invalid(msg.into())
    }
}
