//! `oswm encode`: a context CSV in, its snapshot out.

use super::args::ContextCsv;
use super::load::{encode_csv, load_model};
use crate::error::Result;
use std::path::PathBuf;

/// `oswm encode`'s arguments.
#[derive(Debug, clap::Args)]
pub struct EncodeArgs {
    /// Model file.
    #[arg(long)]
    model: PathBuf,
    #[command(flatten)]
    context: ContextCsv,
    /// Snapshot file to write.
    #[arg(long)]
    out: PathBuf,
}

impl EncodeArgs {
    /// Writes the snapshot of the context CSV encoded by the model.
    pub fn run(self) -> Result<()> {
        super::refuse_overwriting_inputs(&self.out, &[&self.model, &self.context.context])?;
        let model = load_model(&self.model)?;
        let ctx = encode_csv(&model, &self.context.context, self.context.discrete)?;
        Ok(oswm_lab::files::write_atomic(
            &self.out,
            &ctx.to_snapshot(),
        )?)
    }
}
