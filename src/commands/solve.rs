//! `oswm solve ENV`: the paper's loop for one environment and seed ([`oswm_lab::solve`]),
//! printing the best checkpoint's real return.

use super::args::{EnvName, FinetuneChoice, PpoArgs, UncertaintyArgs, WorldModelArg};
use super::load::load_model_file;
use crate::error::{CliError, Result};
use oswm_lab::solve::{solve, solve_in_mlp_ensemble, SolveOptions, WorldModel};
use std::path::PathBuf;

/// `oswm solve`'s arguments.
#[derive(Debug, clap::Args)]
pub struct SolveArgs {
    /// The environment.
    #[arg(value_enum)]
    env: EnvName,
    /// Model file.
    #[arg(long, default_value = super::args::DEFAULT_MODEL)]
    model: PathBuf,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    ppo: PpoArgs,
    #[command(flatten)]
    finetune: FinetuneChoice,
    #[command(flatten)]
    uncertainty: UncertaintyArgs,
    /// Start OSWM episodes from the context's episode starts, not real resets.
    #[arg(long)]
    context_starts: bool,
    /// The world model PPO trains in.
    #[arg(long, value_enum, default_value_t = WorldModelArg::Oswm)]
    world_model: WorldModelArg,
}

/// Runs `oswm solve` and prints its one line.
pub fn run(args: SolveArgs) -> Result<()> {
    let opts = SolveOptions {
        env: args.env.name().to_string(),
        seed: args.seed,
        protocol: args.ppo.checked()?,
        strategy: oswm_lab::world_model::Strategy::Random,
        context_starts: args.context_starts,
        finetune: args.finetune.checked(args.seed)?,
        uncertainty: args.uncertainty.checked()?,
    };
    let r = match args.world_model.into() {
        WorldModel::Oswm => solve(&load_model_file(&args.model)?, &opts, None)?,
        WorldModel::MlpEnsemble => {
            if opts.finetune.is_some() || opts.uncertainty.is_some() || opts.context_starts {
                return Err(CliError::usage(
                    "--world-model mlp-ensemble takes no --finetune, uncertainty or --context-starts flags",
                ));
            }
            solve_in_mlp_ensemble(&opts)?.0
        }
        WorldModel::TrueDynamics => {
            return Err(CliError::usage(
                "--world-model true is for `oswm plan` (PPO in the true dynamics is PPO on the real environment: table1's PPO column)",
            ))
        }
    };
    crate::outln!(
        "{} seed {}: best checkpoint at step {} (evaluation {:.1}); real return over 100 test episodes: {:.1} (the last checkpoint: {:.1})",
        opts.env, opts.seed, r.best_step, r.best_eval, r.test_return, r.last_test_return
    )?;
    Ok(())
}
