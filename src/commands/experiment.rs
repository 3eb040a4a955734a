//! `oswm experiment ...`: the paper's experiments and this project's, each writing its
//! tables and plots under `results/EXPERIMENT` (or `--out`).

use super::args::{
    check_members, env_names, EnvName, FinetuneChoice, FinetuneSettings, PpoArgs, UncertaintyArgs,
};
use super::load::load_model_file;
use crate::error::{CliError, Result};
use oswm_lab::experiments::{finetune, proxy_loss, reward_map, table1, uncertainty};
use oswm_lab::model_file::ModelFile;
use std::path::PathBuf;

/// What every experiment takes: the model and where its results go.
#[derive(Debug, clap::Args)]
pub struct Common {
    /// Model file.
    #[arg(long, default_value = super::args::DEFAULT_MODEL)]
    model: PathBuf,
    /// Output directory [default: results/EXPERIMENT].
    #[arg(long)]
    out: Option<PathBuf>,
}

impl Common {
    /// The model and the output directory of `experiment`.
    fn open(&self, experiment: &str) -> Result<(ModelFile, PathBuf)> {
        let out = self
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from("results").join(experiment));
        Ok((load_model_file(&self.model)?, out))
    }
}

/// `--envs`: a comma-separated list of environments [default: all six].
#[derive(Debug, clap::Args)]
pub struct Envs {
    /// Comma-separated environments [default: all six].
    #[arg(long, value_enum, value_delimiter = ',')]
    envs: Vec<EnvName>,
}

/// `--sizes`: context sizes of 10 to 100,000 transitions.
fn context_size(s: &str) -> std::result::Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if (10..=100_000).contains(&n) => Ok(n),
        _ => Err(format!("`{s}` is not a context size in 10..=100000")),
    }
}

/// Most MLP-ensemble members an experiment fits (each member is a network trained on the
/// context; more is no longer an ensemble a practitioner would fit).
const MAX_ENSEMBLE: usize = 64;

fn check_ensemble(members: usize) -> Result<usize> {
    if members <= MAX_ENSEMBLE {
        Ok(members)
    } else {
        Err(CliError::usage(format!(
            "--ensemble must lie in 0..={MAX_ENSEMBLE}, not {members}"
        )))
    }
}

/// The experiments.
#[derive(Debug, clap::Subcommand)]
pub enum ExperimentCommand {
    /// Whether a context ensemble's spread ranks the model's one-step errors on held-out
    /// real transitions (Spearman's rank correlation per environment).
    Uncertainty {
        #[command(flatten)]
        common: Common,
        #[command(flatten)]
        envs: Envs,
        /// Ensemble members.
        #[arg(long, default_value_t = 5)]
        members: usize,
        /// Directory of expert policies (trained and saved there if absent).
        #[arg(long, default_value = "models/experts")]
        experts: PathBuf,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// One-step error against context size: OSWM, OSWM fine-tuned on the context, least
    /// squares and the MLP ensembles, on the same random-action transitions.
    Finetune {
        #[command(flatten)]
        common: Common,
        #[command(flatten)]
        envs: Envs,
        /// Comma-separated context sizes.
        #[arg(long, value_delimiter = ',', value_parser = context_size, default_value = "50,200,1000")]
        sizes: Vec<usize>,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// MLP ensemble members (0: no ensembles).
        #[arg(long, default_value_t = 5)]
        ensemble: usize,
        #[command(flatten)]
        settings: FinetuneSettings,
    },
    /// One-step error against context size (the small-context regime): OSWM, least
    /// squares and the MLP ensembles on the same random-action transitions, with plots.
    ContextSize {
        #[command(flatten)]
        common: Common,
        #[command(flatten)]
        envs: Envs,
        /// Comma-separated context sizes.
        #[arg(long, value_delimiter = ',', value_parser = context_size, default_value = "50,100,200,500,1000")]
        sizes: Vec<usize>,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// MLP ensemble members (0: no ensembles).
        #[arg(long, default_value_t = 5)]
        ensemble: usize,
    },
    /// Reward maps of the real environment beside the model's (the paper's Fig. 4 and 8).
    RewardMap {
        #[command(flatten)]
        common: Common,
        /// Comma-separated environments (GridWorld, CartPole-v0, Pendulum-v1).
        #[arg(
            long,
            value_enum,
            value_delimiter = ',',
            default_value = "GridWorld,CartPole-v0,Pendulum-v1"
        )]
        envs: Vec<EnvName>,
        /// Seed of the context.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[command(flatten)]
        finetune: FinetuneChoice,
    },
    /// Table 3: the proxy loss of each context strategy, beside a least-squares fit.
    ProxyLoss {
        #[command(flatten)]
        common: Common,
        #[command(flatten)]
        envs: Envs,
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
        /// Also measure an int8 copy of the model (`oswm quantize`) on the same contexts
        /// and test sets, beside the model as loaded.
        #[arg(long, conflicts_with = "finetune")]
        int8: bool,
        #[command(flatten)]
        finetune: FinetuneChoice,
    },
    /// Table 1: OSWM-PPO, PPO on the real environment and random, mean ± std over seeds.
    Table1 {
        #[command(flatten)]
        common: Common,
        #[command(flatten)]
        envs: Envs,
        /// Comma-separated seeds.
        #[arg(long, value_delimiter = ',', default_value = "0,1,2")]
        seeds: Vec<u64>,
        #[command(flatten)]
        ppo: PpoArgs,
        #[command(flatten)]
        finetune: FinetuneChoice,
        #[command(flatten)]
        uncertainty: UncertaintyArgs,
        /// Also train PPO inside the MLP ensemble fitted on each run's context (the
        /// MLP-ensemble-PPO column, with the fitting time; about 15 s more a run).
        #[arg(long)]
        mlp_ensemble: bool,
        /// Also plan on the real environment (`oswm plan` with each environment's
        /// defaults): the OSWM-MPC columns (the model's reward, and the known cost where
        /// one is written), and MLP-ensemble-MPC with `--mlp-ensemble`; this many test
        /// episodes per seed (0: no MPC columns).
        #[arg(long, default_value_t = 0)]
        mpc_episodes: usize,
    },
}

/// Runs an experiment and prints its summary.
pub fn run(command: ExperimentCommand) -> Result<()> {
    let text = match command {
        ExperimentCommand::Uncertainty {
            common,
            envs,
            members,
            experts,
            seed,
        } => {
            check_members(members)?;
            let (m, out) = common.open("uncertainty")?;
            let envs = env_names(&envs.envs);
            uncertainty::run(&m.model, &envs, members, &experts, seed, &out)?
        }
        ExperimentCommand::Finetune {
            common,
            envs,
            sizes,
            seed,
            ensemble,
            settings,
        } => {
            let opts = finetune::FinetuneExperiment {
                envs: env_names(&envs.envs),
                sizes,
                seed,
                finetune: Some(settings.checked(seed)?),
                ensemble: check_ensemble(ensemble)?,
            };
            let (m, out) = common.open("finetune")?;
            finetune::run(&m, &opts, &out)?
        }
        ExperimentCommand::ContextSize {
            common,
            envs,
            sizes,
            seed,
            ensemble,
        } => {
            let opts = finetune::FinetuneExperiment {
                envs: env_names(&envs.envs),
                sizes,
                seed,
                finetune: None,
                ensemble: check_ensemble(ensemble)?,
            };
            let (m, out) = common.open("context-size")?;
            finetune::run(&m, &opts, &out)?
        }
        ExperimentCommand::RewardMap {
            common,
            envs,
            seed,
            finetune,
        } => {
            let finetune = finetune.checked(seed)?;
            let envs = env_names(&envs);
            let (m, out) = common.open("reward-map")?;
            reward_map::run(&m, &envs, seed, finetune.as_ref(), &out)?
        }
        ExperimentCommand::ProxyLoss {
            common,
            envs,
            experts,
            expert_steps,
            ensemble,
            seed,
            int8,
            finetune,
        } => {
            let finetune = finetune.checked(seed)?;
            let ensemble_size = check_ensemble(ensemble)?;
            let (m, out) = common.open("proxy-loss")?;
            let opts = proxy_loss::ProxyLossOptions {
                envs: env_names(&envs.envs),
                experts: &experts,
                expert_steps,
                ensemble_size,
                seed,
                int8,
                finetune: finetune.as_ref(),
            };
            proxy_loss::run(&m, &opts, &out)?
        }
        ExperimentCommand::Table1 {
            common,
            envs,
            seeds,
            ppo,
            finetune,
            uncertainty,
            mlp_ensemble,
            mpc_episodes,
        } => {
            let mpc = (mpc_episodes > 0).then_some(table1::MpcOptions {
                episodes: mpc_episodes,
                plan_baselines: super::load::BASELINE.get().is_none(),
            });
            let opts = table1::Table1Options {
                envs: env_names(&envs.envs),
                seeds,
                protocol: ppo.checked()?,
                finetune: finetune.checked(0)?,
                uncertainty: uncertainty.checked()?,
                mlp_ensemble,
                mpc,
            };
            let (m, out) = common.open("table1")?;
            table1::run(&m, &opts, &out)?
        }
    };
    crate::out!("{text}")?;
    Ok(())
}
