//! `oswm solve ENV`: the paper's loop for one environment and seed ([`oswm_lab::solve`]),
//! printing the best checkpoint's real return.

use crate::error::{CliError, Result};
use oswm_lab::solve::{solve, solve_in_mlp_ensemble, SolveOptions, WorldModel};
use std::path::Path;

/// Runs `oswm solve` and prints its one line.
pub fn run(model: &Path, opts: SolveOptions, world_model: WorldModel) -> Result<()> {
    oswm_lab::protocol::make(&opts.env)?;
    let r = match world_model {
        WorldModel::Oswm => solve(&super::load_model_file(model)?, &opts, None)?,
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
