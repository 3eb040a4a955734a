//! The lab's error type: what a run, an experiment or a file of the paper's loop can fail
//! with. Each variant keeps the library error it came from, so a caller can match on the
//! cause; `Display` is the one line the command line prints.

use std::path::{Path, PathBuf};

/// Why a run, an experiment or a file failed.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// An environment name is unknown, or an environment refused an input.
    #[error("{context}{source}")]
    Env {
        /// The environment or the run that failed, with its separator (empty when unnamed).
        context: String,
        /// What the environment said.
        source: oswm_env::EnvError,
    },
    /// The engine refused a model file, a context or a query.
    #[error("{context}{source}")]
    Engine {
        /// The file or the step that failed, with its separator (empty when unnamed).
        context: String,
        /// What the engine said.
        source: oswm_infer::Error,
    },
    /// Training or fine-tuning failed.
    #[error(transparent)]
    Train(#[from] oswm_train::error::TrainError),
    /// A file's content is malformed (the message names the file and where).
    #[error("{0}")]
    Malformed(String),
    /// Options that do not fit together or are out of range (the message says which).
    #[error("{0}")]
    Invalid(String),
}

/// The lab's result.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An I/O failure on `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// An environment failure, said of `context` (an environment's name, or a run).
    pub fn env(context: impl Into<String>, source: oswm_env::EnvError) -> Self {
        Error::Env {
            context: format!("{}: ", context.into()),
            source,
        }
    }

    /// An engine failure on the file at `path`.
    pub fn engine_file(path: &Path, source: oswm_infer::Error) -> Self {
        Error::Engine {
            context: format!("{}: ", path.display()),
            source,
        }
    }

    /// Invalid options, said in `message`.
    pub fn invalid(message: impl Into<String>) -> Self {
        Error::Invalid(message.into())
    }
}

impl From<oswm_env::EnvError> for Error {
    fn from(source: oswm_env::EnvError) -> Self {
        Error::Env {
            context: String::new(),
            source,
        }
    }
}

impl From<oswm_infer::Error> for Error {
    fn from(source: oswm_infer::Error) -> Self {
        Error::Engine {
            context: String::new(),
            source,
        }
    }
}
