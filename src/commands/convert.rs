//! `oswm convert --from-reference`: a checkpoint of the reference implementation
//! (automl/oswm) in the engine's format.

use std::path::Path;

pub fn from_reference(input: &Path, out: &Path, nhead: usize) -> Result<(), String> {
    let bytes = super::read(input)?;
    let model = oswm_train::reference::from_reference(&bytes, nhead)
        .map_err(|e| format!("{}: {e}", input.display()))?;
    oswm_files::write_atomic(out, &model).map_err(|e| format!("{}: {e}", out.display()))?;
    let config = oswm_infer::format::read_config(&model).map_err(|e| e.to_string())?;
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
