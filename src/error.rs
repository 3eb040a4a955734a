//! The command line's error: a usage mistake the parser could not catch, or a failure of
//! the library it called. `main` prints its `Display` as one line and exits with 1.

/// Why a command failed.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Flags that do not fit together or are out of range (the message says which).
    #[error("{0}")]
    Usage(String),
    /// Input the command read is malformed: a line on stdin, a CSV or TOML file, a model
    /// file the trainer's loader refused (the message names the input and where).
    #[error("{0}")]
    Input(String),
    /// A run, an experiment or a file of the paper's loop failed.
    #[error(transparent)]
    Lab(#[from] oswm_lab::Error),
    /// Training, fine-tuning or an export failed.
    #[error(transparent)]
    Train(#[from] oswm_train::error::TrainError),
    /// The machine refused a resource the command needs (a thread pool).
    #[error("{0}")]
    System(String),
    /// Standard output could not be written (other than a closed pipe, which ends quietly).
    #[error("standard output: {0}")]
    Output(std::io::Error),
}

/// The command line's result.
pub type Result<T, E = CliError> = std::result::Result<T, E>;

impl CliError {
    /// A usage mistake, said in `message`.
    pub fn usage(message: impl Into<String>) -> Self {
        CliError::Usage(message.into())
    }
}

impl CliError {
    /// Malformed input, said of `what` (a file, or `stdin:LINE`).
    pub fn input(what: impl std::fmt::Display, e: impl std::fmt::Display) -> Self {
        CliError::Input(format!("{what}: {e}"))
    }

    /// The engine refused the model file at `path`.
    pub fn model_file(path: &std::path::Path, e: oswm_infer::Error) -> Self {
        CliError::Lab(oswm_lab::Error::engine_file(path, e))
    }
}

impl From<oswm_infer::Error> for CliError {
    fn from(e: oswm_infer::Error) -> Self {
        CliError::Lab(e.into())
    }
}

impl From<oswm_env::EnvError> for CliError {
    fn from(e: oswm_env::EnvError) -> Self {
        CliError::Lab(e.into())
    }
}
