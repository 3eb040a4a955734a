//! `oswm predict`: a context (CSV, or a snapshot) and a queries CSV in, predictions out.

use super::load::{encode_csv, load_model};
use crate::error::{CliError, Result};
use oswm_infer::{Context, Error, Workspace};
use oswm_infer::{Predictions, Queries};
use oswm_lab::csv;
use std::path::{Path, PathBuf};

/// `oswm predict`'s arguments.
#[derive(Debug, clap::Args)]
pub struct PredictArgs {
    /// Model file.
    #[arg(long)]
    model: PathBuf,
    /// Context CSV: s0..s{n-1}, a0..a{m-1}, ns0..ns{n-1}, r.
    #[arg(
        long,
        required_unless_present = "snapshot",
        conflicts_with = "snapshot"
    )]
    context: Option<PathBuf>,
    /// An encoded context (`oswm encode`) instead of a context CSV.
    #[arg(long)]
    snapshot: Option<PathBuf>,
    /// Queries CSV: s0..s{n-1}, a0..a{m-1}.
    #[arg(long)]
    queries: PathBuf,
    /// Output CSV (ns0.., r); standard output if absent.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Number of discrete actions, if the single action column holds an index.
    #[arg(long, conflicts_with = "snapshot")]
    discrete: Option<usize>,
}

/// Where `oswm predict` gets its context.
#[derive(Debug, Clone)]
enum ContextSource {
    /// A context CSV, with the number of discrete actions if its action is an index.
    Csv(PathBuf, Option<usize>),
    /// A snapshot written by `oswm encode`.
    Snapshot(PathBuf),
}

impl PredictArgs {
    /// Writes the predictions of every query row.
    pub fn run(self) -> Result<()> {
        let source = match (self.context, self.snapshot) {
            (_, Some(p)) => ContextSource::Snapshot(p),
            (Some(p), None) => ContextSource::Csv(p, self.discrete),
            (None, None) => return Err(CliError::usage("--context or --snapshot is required")),
        };
        if let Some(out) = &self.out {
            let input = match &source {
                ContextSource::Csv(p, _) | ContextSource::Snapshot(p) => p,
            };
            super::refuse_overwriting_inputs(out, &[&self.model, input, &self.queries])?;
        }
        run(&self.model, &source, &self.queries, self.out.as_deref())
    }
}

/// The engine's error about the one row it was given, renamed to the query's own row.
fn at_row(e: Error, i: usize) -> Error {
    match e {
        Error::RowLength {
            what,
            found,
            expected,
            ..
        } => Error::RowLength {
            what,
            row: i,
            found,
            expected,
        },
        Error::NonFinite { what, .. } => Error::NonFinite { what, row: i },
        Error::BadDiscreteAction { value, n, .. } => Error::BadDiscreteAction { row: i, value, n },
        other => other,
    }
}

fn run(model: &Path, source: &ContextSource, queries: &Path, out: Option<&Path>) -> Result<()> {
    let model = load_model(model)?;
    let ctx = match source {
        ContextSource::Csv(path, discrete) => encode_csv(&model, path, *discrete)?,
        ContextSource::Snapshot(path) => {
            let bytes = oswm_lab::files::read(path)?;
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
            Queries::new(&states[i * n..(i + 1) * n], &actions[i * m..(i + 1) * m]),
            Predictions::new(&mut next[i * n..(i + 1) * n], &mut rewards[i..i + 1]),
        )
        .map_err(|e| CliError::input(format_args!("{qname}:{}", q.lines[i]), at_row(e, i)))?;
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
        Some(p) => Ok(oswm_lab::files::write_atomic(p, text.as_bytes())?),
        None => {
            crate::out!("{text}")?;
            Ok(())
        }
    }
}
