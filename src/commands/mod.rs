//! The command line: the clap schema of the top level here, one module per subcommand
//! with its own arguments (`predict.rs`, `plan.rs`, ...), the flag groups and value sets
//! they share in `args.rs`, and what they load in `load.rs`. Every error is a one-line
//! message.

mod args;
mod bench;
mod convert;
mod encode;
pub mod env;
mod experiment;
mod finetune;
mod inspect;
mod load;
mod plan;
mod predict;
mod prior;
mod quantize;
mod solve;
mod train;

use crate::error::{CliError, Result};
use args::BaselineArg;
use clap::{Parser, Subcommand};
use std::path::Path;

/// One-Shot World Models: a transformer trained on a synthetic prior that predicts an
/// unseen environment's next state and reward from ~1,000 of its transitions.
#[derive(Debug, Parser)]
#[command(name = "oswm", version, about)]
pub struct Cli {
    /// The closed-form baseline every context is encoded with (OSWM-R: a ridge fit of the
    /// targets, the transformer on what it leaves) [default: the model's `oswm.baseline`]
    #[arg(long, global = true, value_enum)]
    baseline: Option<BaselineArg>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print a model's configuration and parameter count.
    Inspect(inspect::InspectArgs),
    /// Predict next states and rewards for queries, from a context of transitions.
    Predict(predict::PredictArgs),
    /// Encode a context CSV once and save it as a snapshot (the keys and values of every
    /// layer), for `oswm predict --snapshot` and for devices that cannot encode.
    Encode(encode::EncodeArgs),
    /// Convert a checkpoint of the reference implementation (automl/oswm): its state
    /// dict saved as safetensors (`tools/reference_to_safetensors.py`), renamed onto this
    /// format, the configuration read off the shapes.
    Convert(convert::ConvertArgs),
    /// Write an int8 copy of a model: symmetric weights with one scale per output
    /// channel (a quarter of the f32 weight bytes), biases and LayerNorms in f32.
    Quantize(quantize::QuantizeArgs),
    /// Train a model on the synthetic prior.
    Train(train::TrainArgs),
    /// Benchmark world-model stepping on one thread: the paper's size with random
    /// weights (f32 and f16) and a model file, against this machine's limits.
    Bench(bench::BenchArgs),
    /// Train PPO inside OSWM from 1,000 real random transitions and report the real
    /// return of the best checkpoint (the paper's loop for one environment and seed).
    Solve(solve::SolveArgs),
    /// Model-predictive control on the real environment: a context of 1,000 random
    /// transitions, then a CEM or MPPI plan inside OSWM at every real step.
    Plan(plan::PlanArgs),
    /// Fine-tune a model on a context of real transitions: a few hundred AdamW steps of
    /// the PFN loss on random context/query splits of them, from the pretrained weights.
    Finetune(finetune::FinetuneArgs),
    /// The paper's experiments.
    Experiment {
        #[command(subcommand)]
        command: experiment::ExperimentCommand,
    },
    /// The real environments.
    Env {
        #[command(subcommand)]
        command: env::EnvCommand,
    },
    /// The synthetic prior.
    Prior {
        #[command(subcommand)]
        command: prior::PriorCommand,
    },
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    if let Some(b) = cli.baseline {
        // The only setter, before any model is loaded.
        let _ = load::BASELINE.set(b.into());
    }
    match cli.command {
        Command::Inspect(a) => a.run(),
        Command::Predict(a) => a.run(),
        Command::Encode(a) => a.run(),
        Command::Convert(a) => a.run(),
        Command::Quantize(a) => a.run(),
        Command::Train(a) => train::run(a),
        Command::Bench(a) => a.run(),
        Command::Solve(a) => solve::run(a),
        Command::Plan(a) => plan::run(a),
        Command::Finetune(a) => finetune::run(a),
        Command::Experiment { command } => experiment::run(command),
        Command::Env { command } => env::run(command),
        Command::Prior { command } => prior::run(command),
    }
}

/// Refuses an output path that names one of the command's inputs (the same file, through
/// any path or link), before anything is read: writing it would replace an input with
/// the output.
pub(crate) fn refuse_overwriting_inputs(out: &Path, inputs: &[&Path]) -> Result<()> {
    match oswm_files::output_among_inputs(out, inputs) {
        Some(input) => Err(CliError::usage(format!(
            "{}: the output is also an input ({}); write it elsewhere",
            out.display(),
            input.display()
        ))),
        None => Ok(()),
    }
}
