//! Writes the element-wise mean of two model files' weights (a "model soup"): two
//! continuations of one training run lie in one basin, and their mean often keeps what
//! each gained. Both must have the same configuration, baseline metadata included; the
//! mean is exported in f32 with that configuration.
//!
//! `cargo run --release --example average_models -- MODEL_A MODEL_B OUT`. OUT must be
//! neither input; it is written atomically.

use oswm_lab::model_file::ModelFile;
use oswm_train::export::{to_safetensors, ExportDtype};
use std::path::PathBuf;

fn main() {
    if let Err(e) = run() {
        eprintln!("average_models: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), String> {
    let args: Vec<PathBuf> = std::env::args().skip(1).map(PathBuf::from).collect();
    let [a, b, out] = args.as_slice() else {
        return Err("usage: average_models MODEL_A MODEL_B OUT".into());
    };
    if oswm_files::output_among_inputs(out, &[a, b]).is_some() {
        return Err(format!("{} is an input: write elsewhere", out.display()));
    }
    let load = |p: &PathBuf| ModelFile::load(p).map_err(|e| format!("{}: {e}", p.display()));
    let (fa, fb) = (load(a)?, load(b)?);
    if fa.net.config != fb.net.config {
        return Err(format!(
            "{} and {} have different configurations",
            a.display(),
            b.display()
        ));
    }
    let mean =
        oswm_train::weights::mean_of(&fa.net, &fa.params, &fb.params).map_err(|e| e.to_string())?;
    let bytes = to_safetensors(&fa.net, &mean, ExportDtype::F32);
    oswm_files::write_atomic(out, &bytes).map_err(|e| format!("{}: {e}", out.display()))
}
