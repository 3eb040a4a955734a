//! `oswm inspect`.

use crate::error::{CliError, Result};
use std::path::{Path, PathBuf};

/// `oswm inspect`'s arguments.
#[derive(Debug, clap::Args)]
pub struct InspectArgs {
    /// A model file (safetensors).
    model: PathBuf,
    /// Context transitions to print the memory budget for.
    #[arg(long, default_value_t = 1000)]
    context: usize,
    /// Query batch size to print the memory budget for.
    #[arg(long, default_value_t = 1)]
    batch: usize,
}

impl InspectArgs {
    /// Prints the model's configuration and its memory budget.
    pub fn run(self) -> Result<()> {
        run(&self.model, self.context, self.batch)
    }
}

/// Largest `--context` and `--batch` the budget is printed for (the engine's own limits
/// are the machine's memory; these keep the arithmetic far from overflow).
const MAX_BUDGET_SIZE: usize = 1 << 30;

fn run(path: &Path, context: usize, batch: usize) -> Result<()> {
    if !(2..=MAX_BUDGET_SIZE).contains(&context) {
        return Err(CliError::usage(format!(
            "--context: {context} is outside 2..={MAX_BUDGET_SIZE}"
        )));
    }
    if !(1..=MAX_BUDGET_SIZE).contains(&batch) {
        return Err(CliError::usage(format!(
            "--batch: {batch} is outside 1..={MAX_BUDGET_SIZE}"
        )));
    }
    let bytes = oswm_lab::files::read(path)?;
    let model =
        oswm_infer::Model::from_safetensors(&bytes).map_err(|e| CliError::model_file(path, e))?;
    // The file's own version (the loader has accepted it, so the header parses).
    let version = safetensors::SafeTensors::read_metadata(&bytes)
        .ok()
        .and_then(|(_, m)| m.metadata().as_ref()?.get("oswm.format_version").cloned())
        .unwrap_or_else(|| "?".into());
    let c = &model.config;
    crate::outln!("{}", path.display())?;
    crate::outln!(
        "  format version      {version} (this engine writes {}, and {} for int8 weights)",
        oswm_infer::FORMAT_VERSION,
        oswm_infer::config::INT8_FORMAT_VERSION
    )?;
    crate::outln!(
        "  state / action dims {} / {}",
        c.max_state_dims,
        c.max_action_dims
    )?;
    crate::outln!(
        "  transformer         E={} heads={} layers={} ffn={}",
        c.emsize,
        c.nhead,
        c.nlayers,
        c.nhid
    )?;
    for (name, b) in [("encoder", &c.encoder), ("decoder", &c.decoder)] {
        crate::outln!(
            "  {name:<19} width={} depth={} activation={} bias={} residual={}",
            b.width,
            b.depth,
            b.activation.name(),
            b.bias,
            b.residual
        )?;
    }
    crate::outln!(
        "  target / baseline   {} / {}",
        c.target.name(),
        c.baseline.name()
    )?;
    crate::outln!("  parameters          {}", c.parameter_count())?;
    let b = oswm_infer::budget(c, model.weight_dtype, context, batch);
    let mb = |v: usize| format!("{:>12} bytes  {:>9.3} MB", v, v as f64 / 1e6);
    crate::outln!("memory budget: context of {context} transitions, query batch {batch}")?;
    crate::outln!(
        "  weights             {}  ({} bytes of {} matrices, the rest f32)",
        mb(b.weights),
        b.weights_packed,
        b.weight_dtype.name()
    )?;
    crate::outln!(
        "  key/value cache     {}  ({})",
        mb(b.cache),
        if model.half_cache { "f16" } else { "f32" }
    )?;
    crate::outln!("  context rows, stats {}", mb(b.context_rest))?;
    crate::outln!("  query workspace     {}", mb(b.workspace))?;
    crate::outln!("  encode scratch      {}", mb(b.encode_scratch))?;
    crate::outln!("  stepping in all     {}", mb(b.stepping()))?;
    crate::outln!("  encoding peak       {}", mb(b.encoding_peak()))?;
    Ok(())
}
