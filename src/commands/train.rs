//! `oswm train`.

use crate::error::{CliError, Result};
use oswm_train::train::{Precision, TrainConfig};
use std::path::Path;

pub fn run(
    config: &Path,
    out: &Path,
    resume: bool,
    max_steps: Option<u64>,
    matmul: Option<&str>,
) -> Result<()> {
    let text = String::from_utf8(oswm_lab::error::read(config)?)
        .map_err(|_| CliError::input(config.display(), "not UTF-8"))?;
    let mut cfg =
        TrainConfig::from_toml(&text).map_err(|e| CliError::input(config.display(), e))?;
    if let Some(name) = matmul {
        cfg.matmul = Precision::from_name(name).ok_or_else(|| {
            CliError::usage(format!(
                "--matmul: unknown precision `{name}` (auto, f32 or bf16)"
            ))
        })?;
    }
    let t = oswm_train::train::run(cfg, out, resume, max_steps)?;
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
