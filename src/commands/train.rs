//! `oswm train`.

use crate::error::{CliError, Result};
use oswm_train::train::{Precision, TrainConfig};
use std::path::PathBuf;

/// `--matmul`: the precision of the trainer's matrix products.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MatmulArg {
    /// bf16 on AMX where the CPU has it, else f32.
    Auto,
    /// f32 everywhere.
    F32,
    /// bf16: AMX, else AVX512-BF16, else an error.
    Bf16,
}

impl From<MatmulArg> for Precision {
    fn from(m: MatmulArg) -> Self {
        match m {
            MatmulArg::Auto => Precision::Auto,
            MatmulArg::F32 => Precision::F32,
            MatmulArg::Bf16 => Precision::Bf16,
        }
    }
}

/// `oswm train`'s arguments.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Training configuration (TOML).
    #[arg(long)]
    config: PathBuf,
    /// Run directory: checkpoint, loss curve, exported model.
    #[arg(long)]
    out: PathBuf,
    /// Continue the run in OUT from its checkpoint.
    #[arg(long)]
    resume: bool,
    /// Stop after this many steps in this invocation (the run stays resumable).
    #[arg(long)]
    max_steps: Option<u64>,
    /// Matrix-product precision for this invocation, overriding the config's `matmul`.
    #[arg(long, value_enum)]
    matmul: Option<MatmulArg>,
}

/// Trains (or resumes) the run and prints where its model is.
pub fn run(args: TrainArgs) -> Result<()> {
    let TrainArgs {
        config,
        out,
        resume,
        max_steps,
        matmul,
    } = args;
    let text = String::from_utf8(oswm_lab::files::read(&config)?)
        .map_err(|_| CliError::input(config.display(), "not UTF-8"))?;
    let mut cfg =
        TrainConfig::from_toml(&text).map_err(|e| CliError::input(config.display(), e))?;
    if let Some(m) = matmul {
        cfg.matmul = m.into();
    }
    let job = oswm_lab::allocation::Job::Train(&cfg);
    oswm_lab::allocation::check(&job).map_err(|e| CliError::input(config.display(), e))?;
    let t = oswm_train::train::run(cfg, &out, resume, max_steps)?;
    let val = t.history.iter().rev().find_map(|h| h.val_loss);
    crate::outln!(
        "step {} of {}; validation loss {}; model {}",
        t.step,
        t.config.steps,
        val.map_or("-".into(), |v| format!("{v:.5}")),
        out.join("model.safetensors").display()
    )?;
    Ok(())
}
