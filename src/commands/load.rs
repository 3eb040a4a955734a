//! What the subcommands load, in one place: model files with `--baseline` applied, and
//! context CSVs, with errors that name the file (and the line and column where there is
//! one).

use crate::error::{CliError, Result};
use oswm_infer::{ActionSpace, Context, Model, Transitions};
use oswm_lab::csv;
use oswm_lab::model_file::ModelFile;
use std::path::Path;

/// The `--baseline` of this run, set once before the command runs.
pub(super) static BASELINE: std::sync::OnceLock<oswm_infer::BaselineMode> =
    std::sync::OnceLock::new();

/// Loads a model file for the engine and for fine-tuning, with `--baseline` applied.
pub fn load_model_file(path: &Path) -> Result<ModelFile> {
    let file = ModelFile::load(path)?;
    Ok(match BASELINE.get() {
        Some(&mode) => file.with_baseline(mode),
        None => file,
    })
}

/// Loads a model file for the engine, naming it in the error, with `--baseline` applied.
pub fn load_model(path: &Path) -> Result<Model> {
    let mut model = Model::from_safetensors(&oswm_lab::files::read(path)?)
        .map_err(|e| CliError::model_file(path, e))?;
    if let Some(&mode) = BASELINE.get() {
        model.config.baseline = mode;
    }
    Ok(model)
}

/// Encodes a context CSV, its errors named by file, line and column.
pub fn encode_csv(model: &Model, context: &Path, discrete: Option<usize>) -> Result<Context> {
    let tr = read_context(context, discrete)?;
    let cname = context.display().to_string();
    // Encoding grows with the rows (its attention with their square, in tiles): a file
    // too long for this machine is refused before the encoding starts.
    oswm_lab::allocation::check(&oswm_lab::allocation::Job::Encode {
        model: &model.config,
        dtype: model.weight_dtype,
        rows: tr.len(),
        batch: 1,
    })
    .map_err(|e| CliError::input(&cname, e))?;
    Context::encode(model, &tr).map_err(|e| match e {
        // The header says how many dims; too few rows end where a row is missing.
        oswm_infer::Error::DimsOutOfRange { .. } => CliError::input(format_args!("{cname}:1:1"), e),
        oswm_infer::Error::ContextTooSmall(n) => {
            CliError::input(format_args!("{cname}:{}:1", n + 2), e)
        }
        _ => CliError::input(&cname, e),
    })
}

/// Reads a context CSV (`s0..`, `a0..`, `ns0..`, `r`) into transitions; `discrete` gives
/// the number of actions when the single action column holds an index.
pub fn read_context(context: &Path, discrete: Option<usize>) -> Result<Transitions> {
    let cname = context.display().to_string();
    let ctx_table = csv::read(context)?;
    let n = csv::count_prefixed(&ctx_table.header, 0, "s");
    let m = csv::count_prefixed(&ctx_table.header, n, "a");
    if n == 0 {
        return Err(CliError::usage(format!(
            "{cname}:1:1: the header must start with state columns s0, s1, ..."
        )));
    }
    if m == 0 {
        return Err(CliError::usage(format!(
            "{cname}:1:{}: expected action columns a0, a1, ... after the states",
            n + 1
        )));
    }
    let mut want = csv::names("s", n);
    want.extend(csv::names("a", m));
    want.extend(csv::names("ns", n));
    want.push("r".into());
    csv::expect_header(&cname, &ctx_table.header, &want)?;
    if discrete == Some(0) {
        return Err(CliError::usage(
            "--discrete: the number of actions must be at least 1",
        ));
    }
    let space = match discrete {
        Some(k) if m == 1 => ActionSpace::Discrete { n: k },
        Some(_) => {
            return Err(CliError::usage(format!(
                "{cname}: --discrete needs exactly one action column, found {m}"
            )))
        }
        None => ActionSpace::Continuous { dims: m },
    };
    let mut tr = Transitions::new(n, space).map_err(|e| CliError::input(&cname, e))?;
    for (i, row) in ctx_table.rows.iter().enumerate() {
        tr.push(
            &row[..n],
            &row[n..n + m],
            &row[n + m..2 * n + m],
            row[2 * n + m],
            i == 0,
        )
        .map_err(|e| CliError::input(format_args!("{cname}:{}", ctx_table.lines[i]), e))?;
    }
    Ok(tr)
}
