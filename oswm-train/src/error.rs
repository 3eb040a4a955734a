//! The trainer's error type.

use std::fmt;
use std::path::PathBuf;

/// Why a configuration, a checkpoint or a run failed.
#[derive(Debug)]
pub enum TrainError {
    /// A configuration does not parse or is out of range (the message says which key).
    Config(String),
    /// A file could not be read or written.
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// A checkpoint is malformed.
    Checkpoint(String),
    /// A checkpoint was written with another configuration than the one resuming it (one
    /// that differs only by more steps and restarts that keep every step already taken is
    /// accepted).
    ConfigMismatch,
    /// The run directory holds a run already and `--resume` was not given.
    RunExists(PathBuf),
    /// Another trainer holds the run directory's lock (`train.lock`): one trainer writes a
    /// run at a time.
    RunLocked {
        /// The run directory.
        dir: PathBuf,
        /// The process that holds it, as its lock file says (absent if it wrote none yet).
        pid: Option<u32>,
    },
    /// A model file the engine refuses, or transitions it cannot encode.
    Model(oswm_infer::Error),
    /// Fine-tuning's loss became NaN or infinite: the fine-tuned model is not made.
    FinetuneDiverged {
        /// The fine-tuning step (0-based) whose loss was not finite.
        step: u64,
    },
    /// The loss became NaN or infinite: the step that produced it is not applied.
    NonFiniteLoss {
        /// The step (0-based) whose loss was not finite.
        step: u64,
    },
}

impl TrainError {
    /// A TOML error of `text` on one line: `line L, column C: message` (the toml crate's
    /// own text quotes the line with a caret beneath, five lines in all).
    pub fn toml(text: &str, e: &toml::de::Error) -> Self {
        let message = e.message().trim().replace('\n', "; ");
        TrainError::Config(match e.span() {
            Some(span) => {
                let before = &text[..span.start.min(text.len())];
                let line = before.matches('\n').count() + 1;
                let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
                format!("line {line}, column {column}: {message}")
            }
            None => message,
        })
    }
}

impl fmt::Display for TrainError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TrainError::Config(m) => write!(f, "{m}"),
            TrainError::Io { path, source } => write!(f, "{}: {source}", path.display()),
            TrainError::Checkpoint(m) => write!(f, "bad checkpoint: {m}"),
            TrainError::ConfigMismatch => {
                write!(
                    f,
                    "checkpoint was written with another configuration (a finished run \
                     continues only with more steps and a restart at its last step)"
                )
            }
            TrainError::RunExists(p) => write!(
                f,
                "{} already holds a run; pass --resume to continue it",
                p.display()
            ),
            TrainError::RunLocked { dir, pid } => {
                let holder = pid.map_or("another process".to_string(), |p| format!("process {p}"));
                write!(
                    f,
                    "{} is being written by another trainer ({holder}); wait for it or stop it",
                    dir.display()
                )
            }
            TrainError::Model(e) => write!(f, "{e}"),
            TrainError::FinetuneDiverged { step } => write!(
                f,
                "fine-tuning diverged: the loss is not finite at step {step}; lower the learning rate"
            ),
            TrainError::NonFiniteLoss { step } => write!(
                f,
                "the loss is not finite at step {step}; the last good parameters are kept"
            ),
        }
    }
}

impl std::error::Error for TrainError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            TrainError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

impl TrainError {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> TrainError {
        let path = path.into();
        move |source| TrainError::Io { path, source }
    }
}
