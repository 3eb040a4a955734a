//! Writes a copy of a model file whose metadata names the closed-form baseline its
//! contexts are encoded with (`oswm.baseline`): the weights are re-exported unchanged, in
//! f32, the configuration's other keys as the file had them.
//!
//! `cargo run --release --example set_baseline -- MODEL BASELINE OUT` (BASELINE: none,
//! linear, quadratic or auto). OUT must not be MODEL; it is written atomically.

use oswm_infer::BaselineMode;
use oswm_lab::model_file::ModelFile;
use oswm_train::export::{to_safetensors, ExportDtype};
use std::path::PathBuf;

fn main() {
    if let Err(e) = run() {
        eprintln!("set_baseline: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [model, baseline, out] = args.as_slice() else {
        return Err("usage: set_baseline MODEL BASELINE OUT".into());
    };
    let mode = BaselineMode::from_name(baseline).ok_or(format!(
        "unknown baseline `{baseline}` (none, linear, quadratic or auto)"
    ))?;
    let (model, out) = (PathBuf::from(model), PathBuf::from(out));
    if oswm_files::output_among_inputs(&out, &[&model]).is_some() {
        return Err(format!("{} is the input: write elsewhere", out.display()));
    }
    let file = ModelFile::load(&model)
        .map_err(|e| e.to_string())?
        .with_baseline(mode);
    let bytes = to_safetensors(&file.net, &file.params, ExportDtype::F32);
    oswm_files::write_atomic(&out, &bytes).map_err(|e| format!("{}: {e}", out.display()))
}
