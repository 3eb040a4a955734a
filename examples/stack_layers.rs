//! Writes a deeper model warm-started from a trained one: its transformer layers repeated
//! until there are NLAYERS (`oswm_train::weights::stack_layers`), everything else copied,
//! metadata (baseline included) kept but the depth. A starting point for a training run's
//! `init_from`, not a model to use as it is.
//!
//! `cargo run --release --example stack_layers -- MODEL NLAYERS OUT`. OUT must not be
//! MODEL; it is written atomically.

use oswm_lab::model_file::ModelFile;
use oswm_train::export::{to_safetensors, ExportDtype};
use std::path::PathBuf;

fn main() {
    if let Err(e) = run() {
        eprintln!("stack_layers: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [model, nlayers, out] = args.as_slice() else {
        return Err("usage: stack_layers MODEL NLAYERS OUT".into());
    };
    let (model, out) = (PathBuf::from(model), PathBuf::from(out));
    let nlayers: usize = nlayers
        .parse()
        .map_err(|_| format!("NLAYERS {nlayers:?} is not a whole number"))?;
    if oswm_files::output_among_inputs(&out, &[&model]).is_some() {
        return Err(format!("{} is the input: write elsewhere", out.display()));
    }
    let file = ModelFile::load(&model).map_err(|e| format!("{}: {e}", model.display()))?;
    let (net, params) = oswm_train::weights::stack_layers(&file.net, &file.params, nlayers)
        .map_err(|e| e.to_string())?;
    let bytes = to_safetensors(&net, &params, ExportDtype::F32);
    oswm_files::write_atomic(&out, &bytes).map_err(|e| format!("{}: {e}", out.display()))
}
