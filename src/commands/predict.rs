//! `oswm predict`: a context (CSV, or a snapshot) and a queries CSV in, predictions out;
//! `oswm encode`: a context CSV in, its snapshot out.

use crate::error::{CliError, Result};
use oswm_infer::{ActionSpace, Context, Model, Transitions, Workspace};
use oswm_lab::csv;
use std::path::{Path, PathBuf};

/// Where `oswm predict` gets its context.
#[derive(Debug, Clone)]
pub enum ContextSource {
    /// A context CSV, with the number of discrete actions if its action is an index.
    Csv(PathBuf, Option<usize>),
    /// A snapshot written by `oswm encode`.
    Snapshot(PathBuf),
}

/// Encodes a context CSV, its errors named by file, line and column.
fn encode_csv(model: &Model, context: &Path, discrete: Option<usize>) -> Result<Context> {
    let tr = read_context(context, discrete)?;
    let cname = context.display().to_string();
    Context::encode(model, &tr).map_err(|e| match e {
        // The header says how many dims; too few rows end where a row is missing.
        oswm_infer::Error::DimsOutOfRange { .. } => CliError::input(format_args!("{cname}:1:1"), e),
        oswm_infer::Error::ContextTooSmall(n) => {
            CliError::input(format_args!("{cname}:{}:1", n + 2), e)
        }
        _ => CliError::input(&cname, e),
    })
}

/// `oswm encode`: writes the snapshot of a context CSV encoded by `model`.
pub fn encode(model: &Path, context: &Path, discrete: Option<usize>, out: &Path) -> Result<()> {
    let model = super::load_model(model)?;
    let ctx = encode_csv(&model, context, discrete)?;
    Ok(oswm_lab::error::write_atomic(out, &ctx.to_snapshot())?)
}

pub fn run(model: &Path, source: &ContextSource, queries: &Path, out: Option<&Path>) -> Result<()> {
    let model = super::load_model(model)?;
    let ctx = match source {
        ContextSource::Csv(path, discrete) => encode_csv(&model, path, *discrete)?,
        ContextSource::Snapshot(path) => {
            let bytes = oswm_lab::error::read(path)?;
            Context::from_snapshot(&model, &bytes)
                .map_err(|e| oswm_lab::Error::engine_file(path, e))?
        }
    };
    let n = ctx.state_dims();
    let m = ctx.action_space().dims();

    let qname = queries.display().to_string();
    let q = csv::read(queries)?;
    let mut qwant = csv::names("s", n);
    qwant.extend(csv::names("a", m));
    csv::expect_header(&qname, &q.header, &qwant)?;
    let states: Vec<f32> = q.rows.iter().flat_map(|r| r[..n].to_vec()).collect();
    let actions: Vec<f32> = q.rows.iter().flat_map(|r| r[n..].to_vec()).collect();
    let mut next = vec![0.0; q.rows.len() * n];
    let mut rewards = vec![0.0; q.rows.len()];
    // Row by row, so that an invalid query row is reported with its line.
    let mut ws = Workspace::new();
    for i in 0..q.rows.len() {
        ws.predict(
            &model,
            &ctx,
            &states[i * n..(i + 1) * n],
            &actions[i * m..(i + 1) * m],
            &mut next[i * n..(i + 1) * n],
            &mut rewards[i..i + 1],
        )
        .map_err(|e| CliError::input(format_args!("{qname}:{}", q.lines[i]), e))?;
    }
    let mut text = csv::names("ns", n).join(",") + ",r\n";
    for i in 0..q.rows.len() {
        let row: Vec<String> = next[i * n..(i + 1) * n]
            .iter()
            .map(|v| v.to_string())
            .collect();
        text.push_str(&format!("{},{}\n", row.join(","), rewards[i]));
    }
    match out {
        Some(p) => Ok(oswm_lab::error::write_atomic(p, text.as_bytes())?),
        None => {
            crate::out!("{text}")?;
            Ok(())
        }
    }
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
