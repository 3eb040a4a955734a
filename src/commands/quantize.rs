//! `oswm quantize`: an int8 copy of a model file (format version 3), for devices where the
//! step is bound by the bytes it streams.

use crate::error::{CliError, Result};
use oswm_train::export::{from_safetensors, to_safetensors_with, ExportDtype};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// `oswm quantize`'s arguments.
#[derive(Debug, clap::Args)]
pub struct QuantizeArgs {
    /// Model file to quantise (f32, f16, bf16 or int8).
    #[arg(long = "in")]
    input: PathBuf,
    /// The int8 model file to write.
    #[arg(long)]
    out: PathBuf,
}

impl QuantizeArgs {
    /// Writes the int8 copy.
    pub fn run(self) -> Result<()> {
        super::refuse_overwriting_inputs(&self.out, &[&self.input])?;
        run(&self.input, &self.out)
    }
}

/// The metadata key naming the fingerprint of the file an int8 copy was made from.
const QUANTIZED_FROM: &str = "oswm.quantized_from";

fn run(input: &Path, out: &Path) -> Result<()> {
    let bytes = oswm_lab::files::read(input)?;
    let (net, params) =
        from_safetensors(&bytes).map_err(|e| CliError::input(input.display(), e))?;
    // Everything the file says beyond its configuration (fine-tuning records and the
    // like) carries over; the configuration's own keys are written anew.
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes)
        .map_err(|e| CliError::input(input.display(), e))?;
    let own: BTreeSet<String> = net.config.to_metadata().into_iter().map(|e| e.0).collect();
    let mut extra: Vec<(String, String)> = meta
        .metadata()
        .iter()
        .flatten()
        .filter(|(k, _)| !own.contains(*k) && k.as_str() != QUANTIZED_FROM)
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    extra.push((
        QUANTIZED_FROM.to_string(),
        format!("{:016x}", oswm_infer::model::fingerprint(&bytes)),
    ));
    let q = to_safetensors_with(&net, &params, ExportDtype::Int8, &extra);
    // The copy must load before it replaces anything.
    let model = oswm_infer::Model::from_safetensors(&q)
        .map_err(|e| CliError::input("the int8 copy does not load", e))?;
    oswm_lab::files::write_atomic(out, &q)?;
    crate::outln!(
        "{}: int8 weights, {} bytes ({} bytes in {}); a step reads {} bytes of weights",
        out.display(),
        q.len(),
        bytes.len(),
        input.display(),
        model.query_parameter_bytes()
    )
}
