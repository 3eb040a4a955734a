//! One module per subcommand; every error is a one-line message.

mod bench;
pub mod env;
mod inspect;
mod predict;
mod prior;
pub mod solve;
mod train;

use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

/// One-Shot World Models: a transformer trained on a synthetic prior that predicts an
/// unseen environment's next state and reward from ~1,000 of its transitions.
#[derive(Debug, Parser)]
#[command(name = "oswm", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print a model's configuration and parameter count.
    Inspect {
        /// A model file (safetensors).
        model: PathBuf,
    },
    /// Predict next states and rewards for queries, from a context of transitions.
    Predict {
        /// Model file.
        #[arg(long)]
        model: PathBuf,
        /// Context CSV: s0..s{n-1}, a0..a{m-1}, ns0..ns{n-1}, r.
        #[arg(long)]
        context: PathBuf,
        /// Queries CSV: s0..s{n-1}, a0..a{m-1}.
        #[arg(long)]
        queries: PathBuf,
        /// Output CSV (ns0.., r); standard output if absent.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Number of discrete actions, if the single action column holds an index.
        #[arg(long)]
        discrete: Option<usize>,
    },
    /// Train a model on the synthetic prior.
    Train {
        /// Training configuration (TOML).
        #[arg(long)]
        config: PathBuf,
        /// Run directory: checkpoint, loss curve, exported model.
        #[arg(long)]
        out: PathBuf,
        /// Continue the run in OUT from its checkpoint.
        #[arg(long)]
        resume: bool,
        /// Stop after this many steps in this invocation (the run stays resumable).
        #[arg(long)]
        max_steps: Option<u64>,
    },
    /// Benchmark world-model stepping on one thread: the paper's size with random
    /// weights (f32 and f16) and a model file, against this machine's limits.
    Bench {
        /// Model file (default: the shipped default model).
        #[arg(long, default_value = "models/default/model.safetensors")]
        model: PathBuf,
        /// Skip the paper-size model.
        #[arg(long)]
        no_paper: bool,
    },
    /// Train PPO inside OSWM from 1,000 real random transitions and report the real
    /// return of the best checkpoint (the paper's loop for one environment and seed).
    Solve {
        /// GridWorld, SimpleEnv, CartPole-v0, MountainCar-v0, Pendulum-v1 or Reacher-v4.
        env: String,
        /// Model file.
        #[arg(long, default_value = "models/default/model.safetensors")]
        model: PathBuf,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[command(flatten)]
        ppo: PpoArgs,
        /// Start OSWM episodes from the context's episode starts, not real resets.
        #[arg(long)]
        context_starts: bool,
    },
    /// The paper's experiments.
    Experiment {
        #[command(subcommand)]
        command: ExperimentCommand,
    },
    /// The real environments.
    Env {
        #[command(subcommand)]
        command: EnvCommand,
    },
    /// The synthetic prior.
    Prior {
        #[command(subcommand)]
        command: prior::PriorCommand,
    },
}

/// The PPO protocol of `solve` and `table1`.
#[derive(Debug, Args)]
struct PpoArgs {
    /// PPO steps inside OSWM (default 50,000; MountainCar 200,000 with action repeat 5).
    #[arg(long)]
    steps: Option<usize>,
    /// PPO rollout length (the reference code used 128; stable-baselines3's default is 2048).
    #[arg(long, default_value_t = 128)]
    n_steps: usize,
    /// Steps between evaluations on the real environment (10 episodes each).
    #[arg(long, default_value_t = 100)]
    eval_every: usize,
    /// Steps the real environment runs past each context episode's end before its reset
    /// [default: the reference's, 4 for CartPole-v0 and 0 for the others].
    #[arg(long)]
    past_end: Option<usize>,
}

impl PpoArgs {
    /// The protocol, checked.
    fn checked(&self) -> Result<solve::Protocol, String> {
        if self.n_steps == 0 || self.eval_every == 0 {
            return Err("--n-steps and --eval-every must be positive".into());
        }
        Ok(solve::Protocol {
            steps: self.steps,
            n_steps: self.n_steps,
            eval_every: self.eval_every,
            past_end: self.past_end,
        })
    }
}

/// What every experiment takes: the model and where its results go.
#[derive(Debug, Args)]
struct ExperimentArgs {
    /// Model file.
    #[arg(long, default_value = "models/default/model.safetensors")]
    model: PathBuf,
    /// Output directory [default: results/EXPERIMENT].
    #[arg(long)]
    out: Option<PathBuf>,
}

impl ExperimentArgs {
    /// The model and the output directory of `experiment`.
    fn open(&self, experiment: &str) -> Result<(oswm_infer::Model, PathBuf), String> {
        let out = self
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from("results").join(experiment));
        Ok((load_model(&self.model)?, out))
    }
}

#[derive(Debug, Subcommand)]
enum ExperimentCommand {
    /// Reward maps of the real environment beside the model's (the paper's Fig. 4 and 8).
    RewardMap {
        #[command(flatten)]
        common: ExperimentArgs,
        /// Comma-separated environments (GridWorld, CartPole-v0, Pendulum-v1).
        #[arg(long, default_value = "GridWorld,CartPole-v0,Pendulum-v1")]
        envs: String,
        /// Seed of the context.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Table 3: the proxy loss of each context strategy, beside a least-squares fit.
    ProxyLoss {
        #[command(flatten)]
        common: ExperimentArgs,
        /// Comma-separated environments [default: all six].
        #[arg(long)]
        envs: Option<String>,
        /// Directory of expert policies ({env}.safetensors); missing ones are trained and saved.
        #[arg(long, default_value = "models/experts")]
        experts: PathBuf,
        /// PPO steps to train a missing expert.
        #[arg(long, default_value_t = 100_000)]
        expert_steps: usize,
        /// Members of the MLP-ensemble baseline (0 skips it).
        #[arg(long, default_value_t = 5)]
        ensemble: usize,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Table 1: OSWM-PPO, PPO on the real environment and random, mean ± std over seeds.
    Table1 {
        #[command(flatten)]
        common: ExperimentArgs,
        /// Comma-separated environments [default: all six].
        #[arg(long)]
        envs: Option<String>,
        /// Comma-separated seeds.
        #[arg(long, default_value = "0,1,2")]
        seeds: String,
        #[command(flatten)]
        ppo: PpoArgs,
    },
}

#[derive(Debug, Subcommand)]
enum EnvCommand {
    /// Read JSON lines {"state": [...], "action": a, "t": k} on stdin; for each, set the
    /// internal state and step count, step once, and print {"observation", "state",
    /// "reward", "terminated", "truncated"}.
    Replay {
        /// GridWorld, SimpleEnv, CartPole-v0, MountainCar-v0, Pendulum-v1 or Reacher-v4.
        #[arg(long)]
        env: String,
    },
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> Result<(), String> {
    match cli.command {
        Command::Inspect { model } => inspect::run(&model),
        Command::Predict {
            model,
            context,
            queries,
            out,
            discrete,
        } => predict::run(&model, &context, &queries, out.as_deref(), discrete),
        Command::Train {
            config,
            out,
            resume,
            max_steps,
        } => train::run(&config, &out, resume, max_steps),
        Command::Prior { command } => prior::run(command),
        Command::Bench { model, no_paper } => bench::run(&model, no_paper),
        Command::Env {
            command: EnvCommand::Replay { env: name },
        } => env::replay(&name),
        Command::Experiment {
            command: ExperimentCommand::RewardMap { common, envs, seed },
        } => {
            let envs = names(&envs);
            let (m, out) = common.open("reward-map")?;
            print!(
                "{}",
                crate::experiments::reward_map::run(&m, &envs, seed, &out)?
            );
            Ok(())
        }
        Command::Experiment {
            command:
                ExperimentCommand::ProxyLoss {
                    common,
                    envs,
                    experts,
                    expert_steps,
                    ensemble,
                    seed,
                },
        } => {
            let envs = env_names(envs.as_deref());
            for e in &envs {
                oswm_env::make(e).map_err(|err| format!("{e}: {err}"))?;
            }
            let (m, out) = common.open("proxy-loss")?;
            print!(
                "{}",
                crate::experiments::proxy_loss::run(
                    &m,
                    &envs,
                    &experts,
                    expert_steps,
                    ensemble,
                    seed,
                    &out
                )?
            );
            Ok(())
        }
        Command::Experiment {
            command:
                ExperimentCommand::Table1 {
                    common,
                    envs,
                    seeds,
                    ppo,
                },
        } => {
            let protocol = ppo.checked()?;
            let seeds = seeds
                .split(',')
                .map(|s| {
                    s.trim()
                        .parse::<u64>()
                        .map_err(|_| format!("--seeds: `{s}` is not a number"))
                })
                .collect::<Result<Vec<_>, _>>()?;
            let envs = env_names(envs.as_deref());
            let (m, out) = common.open("table1")?;
            let opts = crate::experiments::table1::Table1Options {
                envs,
                seeds,
                protocol,
            };
            print!("{}", crate::experiments::table1::run(&m, &opts, &out)?);
            Ok(())
        }
        Command::Solve {
            env,
            model,
            seed,
            ppo,
            context_starts,
        } => {
            let protocol = ppo.checked()?;
            let strategy = crate::world_model::Strategy::Random;
            solve::run(
                &model,
                solve::SolveOptions {
                    env,
                    seed,
                    protocol,
                    strategy,
                    context_starts,
                },
            )
        }
    }
}

/// The environments of `--envs`, or every environment `oswm_env::make` knows.
fn env_names(list: Option<&str>) -> Vec<String> {
    list.map_or_else(
        || oswm_env::NAMES.iter().map(|n| n.to_string()).collect(),
        names,
    )
}

/// The items of a comma-separated list.
fn names(list: &str) -> Vec<String> {
    list.split(',')
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .collect()
}

/// Reads a file, naming it in the error.
pub(crate) fn read(path: &std::path::Path) -> Result<Vec<u8>, String> {
    std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))
}

/// Loads a model file, naming it in the error.
pub(crate) fn load_model(path: &std::path::Path) -> Result<oswm_infer::Model, String> {
    oswm_infer::Model::from_safetensors(&read(path)?)
        .map_err(|e| format!("{}: {e}", path.display()))
}
