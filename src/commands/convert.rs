//! `oswm convert --from-reference`: a checkpoint of the reference implementation
//! (automl/oswm) in the engine's format.

use crate::error::{CliError, Result};
use std::path::{Path, PathBuf};

/// `oswm convert`'s arguments.
#[derive(Debug, clap::Args)]
pub struct ConvertArgs {
    /// The reference's state dict as safetensors.
    #[arg(long)]
    from_reference: PathBuf,
    /// The model file to write.
    #[arg(long)]
    out: PathBuf,
    /// Attention heads (the state dict does not record them; the reference trained
    /// with 4).
    #[arg(long, default_value_t = 4)]
    nhead: usize,
}

impl ConvertArgs {
    /// Writes the converted model.
    pub fn run(self) -> Result<()> {
        super::refuse_overwriting_inputs(&self.out, &[&self.from_reference])?;
        from_reference(&self.from_reference, &self.out, self.nhead)
    }
}

fn from_reference(input: &Path, out: &Path, nhead: usize) -> Result<()> {
    let bytes = oswm_lab::files::read(input)?;
    let model = oswm_train::reference::from_reference(&bytes, nhead)
        .map_err(|e| CliError::input(input.display(), e))?;
    oswm_lab::files::write_atomic(out, &model)?;
    let config = oswm_infer::format::read_config(&model)?;
    crate::outln!(
        "{}: E={} {} heads, {} layers, FFN {}, encoder width {} depth {}, decoder width {} depth {}; {} parameters",
        out.display(),
        config.emsize,
        config.nhead,
        config.nlayers,
        config.nhid,
        config.encoder.width,
        config.encoder.depth,
        config.decoder.width,
        config.decoder.depth,
        config.parameter_count()
    )
}
