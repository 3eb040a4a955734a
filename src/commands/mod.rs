//! One module per subcommand; every error is a one-line message.

mod bench;
mod convert;
pub mod env;
mod inspect;
pub mod predict;
mod prior;
mod quantize;
pub mod solve;
mod train;

use crate::error::{CliError, Result};
use clap::{Args, Parser, Subcommand};
use oswm_lab::model_file::ModelFile;
use oswm_lab::{plan, solve as lab_solve};
use oswm_train::finetune::{FinetuneOptions, Trainable};
use std::path::PathBuf;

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

/// `--baseline`: the engine's [`oswm_infer::BaselineMode`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BaselineArg {
    /// No baseline: the transformer predicts the whole target (the paper).
    None,
    /// A linear fit `[z, 1]`.
    Linear,
    /// A quadratic fit `[z, z_i z_j, 1]`.
    Quadratic,
    /// Per context, the basis that predicts held-out context rows best.
    Auto,
}

impl From<BaselineArg> for oswm_infer::BaselineMode {
    fn from(b: BaselineArg) -> Self {
        use oswm_infer::BaselineMode as M;
        match b {
            BaselineArg::None => M::None,
            BaselineArg::Linear => M::Linear,
            BaselineArg::Quadratic => M::Quadratic,
            BaselineArg::Auto => M::Auto,
        }
    }
}

/// The `--baseline` of this run, set once before the command runs.
static BASELINE: std::sync::OnceLock<oswm_infer::BaselineMode> = std::sync::OnceLock::new();

/// Loads a model file for the engine and for fine-tuning, with `--baseline` applied.
pub(crate) fn load_model_file(path: &std::path::Path) -> Result<ModelFile> {
    let file = ModelFile::load(path)?;
    Ok(match BASELINE.get() {
        Some(&mode) => file.with_baseline(mode),
        None => file,
    })
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print a model's configuration and parameter count.
    Inspect {
        /// A model file (safetensors).
        model: PathBuf,
        /// Context transitions to print the memory budget for.
        #[arg(long, default_value_t = 1000)]
        context: usize,
        /// Query batch size to print the memory budget for.
        #[arg(long, default_value_t = 1)]
        batch: usize,
    },
    /// Predict next states and rewards for queries, from a context of transitions.
    Predict {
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
    },
    /// Encode a context CSV once and save it as a snapshot (the keys and values of every
    /// layer), for `oswm predict --snapshot` and for devices that cannot encode.
    Encode {
        /// Model file.
        #[arg(long)]
        model: PathBuf,
        #[command(flatten)]
        context: ContextCsv,
        /// Snapshot file to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Convert a checkpoint of the reference implementation (automl/oswm): its state
    /// dict saved as safetensors (`tools/reference_to_safetensors.py`), renamed onto this
    /// format, the configuration read off the shapes.
    Convert {
        /// The reference's state dict as safetensors.
        #[arg(long)]
        from_reference: PathBuf,
        /// The model file to write.
        #[arg(long)]
        out: PathBuf,
        /// Attention heads (the state dict does not record them; the reference trained
        /// with 4).
        #[arg(long, default_value_t = 4)]
        nhead: usize,
    },
    /// Write an int8 copy of a model: symmetric weights with one scale per output
    /// channel (a quarter of the f32 weight bytes), biases and LayerNorms in f32.
    Quantize {
        /// Model file to quantise (f32, f16, bf16 or int8).
        #[arg(long = "in")]
        input: PathBuf,
        /// The int8 model file to write.
        #[arg(long)]
        out: PathBuf,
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
        /// Matrix-product precision for this invocation, overriding the config's
        /// `matmul`: auto (bf16 on AMX where the CPU has it, else f32), f32, or bf16 (AMX,
        /// else AVX512-BF16).
        #[arg(long)]
        matmul: Option<String>,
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
        /// Context sizes (transitions) to time the encoding at, with its peak memory;
        /// the flag with no sizes skips it.
        #[arg(
            long,
            value_delimiter = ',',
            num_args = 0..,
            default_value = "1000,10000,100000"
        )]
        encode_sizes: Vec<usize>,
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
        #[command(flatten)]
        finetune: FinetuneArgs,
        #[command(flatten)]
        uncertainty: UncertaintyArgs,
        /// Start OSWM episodes from the context's episode starts, not real resets.
        #[arg(long)]
        context_starts: bool,
        /// The world model PPO trains in: `oswm` (the paper), or `mlp-ensemble` (five
        /// MLPs fitted on the same context, delta targets: what a practitioner would fit).
        #[arg(long, default_value = "oswm")]
        world_model: String,
    },
    /// Model-predictive control on the real environment: a context of 1,000 random
    /// transitions, then a CEM or MPPI plan inside OSWM at every real step.
    Plan {
        /// GridWorld, SimpleEnv, CartPole-v0, MountainCar-v0, Pendulum-v1 or Reacher-v4.
        env: String,
        /// Model file (read only with `--world-model oswm`).
        #[arg(long, default_value = "models/default/model.safetensors")]
        model: PathBuf,
        /// cem or mppi.
        #[arg(long, default_value = "cem")]
        planner: String,
        /// Steps of each imagined rollout.
        #[arg(long, default_value_t = 15)]
        horizon: usize,
        /// Action sequences per iteration.
        #[arg(long, default_value_t = 100)]
        population: usize,
        /// Refits per control step.
        #[arg(long, default_value_t = 3)]
        iterations: usize,
        /// CEM: share of the population that refits the distribution.
        #[arg(long, default_value_t = 0.1)]
        elite_fraction: f32,
        /// Share of the population's best sequences kept unchanged into the next
        /// iteration and, shifted, the next control step (iCEM), in [0, 1); 0 keeps none.
        #[arg(long, default_value_t = 0.0)]
        keep_elites: f32,
        /// Share of the old sampling distribution kept on each refit, in [0, 1); 0
        /// replaces it.
        #[arg(long, default_value_t = 0.0)]
        momentum: f32,
        /// Correlation of continuous action noise between consecutive plan steps, in
        /// [0, 1).
        #[arg(long, default_value_t = 0.0)]
        noise_correlation: f32,
        /// Shift every predicted step by this share of the model's error on the last real
        /// transition (offset-free MPC's disturbance estimate), in [0, 1]; 0 plans in the
        /// model as it is.
        #[arg(long, default_value_t = 0.0)]
        correction: f32,
        /// Real episodes.
        #[arg(long, default_value_t = 5)]
        episodes: usize,
        /// What the plan maximises: `model` (its predicted reward) or `known` (a cost
        /// written from the environment's definition; CartPole-v0, MountainCar-v0, Pendulum-v1,
        /// Reacher-v4).
        #[arg(long, default_value = "model")]
        objective: String,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The world model planned in: `oswm` (given the context), `mlp-ensemble` (five
        /// MLPs fitted on the same context, delta targets) or `true` (the environment
        /// itself: the planner's ceiling on the same episodes).
        #[arg(long, default_value = "oswm")]
        world_model: String,
        #[command(flatten)]
        finetune: FinetuneArgs,
    },
    /// Fine-tune a model on a context of real transitions: a few hundred AdamW steps of
    /// the PFN loss on random context/query splits of them, from the pretrained weights.
    Finetune {
        /// Model file to start from.
        #[arg(long)]
        model: PathBuf,
        #[command(flatten)]
        context: ContextCsv,
        /// The fine-tuned model file to write.
        #[arg(long)]
        out: PathBuf,
        /// At most this many AdamW steps.
        #[arg(long, default_value_t = 300)]
        steps: u64,
        /// Wall-clock budget in seconds.
        #[arg(long, default_value_t = 15.0)]
        seconds: f64,
        /// Learning rate.
        #[arg(long, default_value_t = 1e-4)]
        lr: f64,
        /// Strength of the pull towards the pretrained weights (0: none; inf keeps them).
        #[arg(long, default_value_t = 0.0)]
        l2: f64,
        /// Which tensors train: all, last-layer or decoders.
        #[arg(long, default_value = "all")]
        trainable: String,
        /// Seed of the splits.
        #[arg(long, default_value_t = 0)]
        seed: u64,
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
/// A context of real transitions in a CSV file (`oswm encode`, `oswm finetune`).
#[derive(Debug, Args)]
struct ContextCsv {
    /// Context CSV: s0..s{n-1}, a0..a{m-1}, ns0..ns{n-1}, r.
    #[arg(long)]
    context: PathBuf,
    /// Number of discrete actions, if the single action column holds an index.
    #[arg(long)]
    discrete: Option<usize>,
}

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
    /// Context transitions collected from the real environment (the paper: 1,000).
    #[arg(long, default_value_t = 1000)]
    context: usize,
    /// Decay PPO's learning rate linearly to 0 over the run (CleanRL's default), in the
    /// model and on the real environment alike; the paper's protocol keeps it constant.
    #[arg(long)]
    anneal_lr: bool,
}

impl PpoArgs {
    /// The protocol, checked.
    fn checked(&self) -> Result<lab_solve::Protocol> {
        if self.n_steps == 0 || self.eval_every == 0 {
            return Err(CliError::usage(
                "--n-steps and --eval-every must be positive",
            ));
        }
        if self.context < 2 {
            return Err(CliError::usage("--context must be at least 2 transitions"));
        }
        // Sizes bound what PPO allocates (rollout buffers of n_steps, curves of
        // steps / eval_every points): refused here, before any allocation.
        for (flag, v, max) in [
            ("--steps", self.steps.unwrap_or(0), 100_000_000),
            ("--n-steps", self.n_steps, 1_000_000),
            ("--past-end", self.past_end.unwrap_or(0), 10_000),
            ("--context", self.context, 100_000),
        ] {
            if v > max {
                return Err(CliError::usage(format!(
                    "{flag} {v} exceeds its limit {max}"
                )));
            }
        }
        Ok(lab_solve::Protocol {
            steps: self.steps,
            n_steps: self.n_steps,
            eval_every: self.eval_every,
            past_end: self.past_end,
            context: self.context,
            anneal_lr: self.anneal_lr,
        })
    }
}

/// How to fine-tune, as flags (`solve`, `table1`, `experiment finetune`).
#[derive(Debug, Args)]
struct FinetuneSettings {
    /// Fine-tuning: at most this many AdamW steps.
    #[arg(long, default_value_t = 300)]
    finetune_steps: u64,
    /// Fine-tuning: wall-clock budget in seconds.
    #[arg(long, default_value_t = 15.0)]
    finetune_seconds: f64,
    /// Fine-tuning: learning rate.
    #[arg(long, default_value_t = 1e-4)]
    finetune_lr: f64,
    /// Fine-tuning: strength of the pull towards the pretrained weights (0: none; inf).
    #[arg(long, default_value_t = 0.0)]
    finetune_l2: f64,
    /// Fine-tuning: which tensors train (all, last-layer, decoders).
    #[arg(long, default_value = "all")]
    finetune_trainable: String,
}

impl FinetuneSettings {
    /// The options, checked; `seed` seeds the splits.
    fn checked(&self, seed: u64) -> Result<FinetuneOptions> {
        finetune_options(
            self.finetune_steps,
            self.finetune_seconds,
            self.finetune_lr,
            self.finetune_l2,
            &self.finetune_trainable,
            seed,
        )
    }
}

/// Uncertainty-aware imagined steps (`solve`, `table1`).
#[derive(Debug, Args)]
struct UncertaintyArgs {
    /// λ: subtract λ times the context ensemble's spread from each imagined reward.
    #[arg(long, default_value_t = 0.0)]
    penalty: f64,
    /// End an imagined episode where the ensemble's spread exceeds this (truncated, or
    /// terminated with --halt-penalty).
    #[arg(long, default_value_t = f64::INFINITY)]
    max_spread: f64,
    /// End an imagined episode, as --max-spread does, where a state leaves the context's
    /// range by more than this many of the context's standard deviations.
    #[arg(long, default_value_t = f64::INFINITY)]
    range_margin: f64,
    /// κ: end such an episode as a termination with κ taken off that step's reward
    /// (MOReL's HALT state) instead of truncating it; needs --max-spread or
    /// --range-margin.
    #[arg(long)]
    halt_penalty: Option<f64>,
    /// Context-ensemble members (bootstrap resamples of the context).
    #[arg(long, default_value_t = 4)]
    members: usize,
}

impl UncertaintyArgs {
    /// The options, checked, or None when neither a penalty nor a threshold is set.
    fn checked(&self) -> Result<Option<oswm_lab::world_model::UncertaintyOptions>> {
        if !(self.penalty.is_finite() && self.penalty >= 0.0) {
            return Err(CliError::usage(format!(
                "--penalty must be 0 or more, not {}",
                self.penalty
            )));
        }
        if self.max_spread.is_nan() || self.max_spread <= 0.0 {
            return Err(CliError::usage(format!(
                "--max-spread must be positive, not {}",
                self.max_spread
            )));
        }
        if !(2..=64).contains(&self.members) {
            return Err(CliError::usage(format!(
                "--members must lie in 2..=64, not {}",
                self.members
            )));
        }
        if let Some(k) = self.halt_penalty {
            if !(k.is_finite() && k >= 0.0) {
                return Err(CliError::usage(format!(
                    "--halt-penalty must be 0 or more, not {k}"
                )));
            }
            if self.max_spread.is_infinite() && self.range_margin.is_infinite() {
                return Err(CliError::usage(
                    "--halt-penalty needs --max-spread or --range-margin: it says how an episode that crosses the threshold ends".to_string(),
                ));
            }
        }
        if self.range_margin.is_nan() || self.range_margin < 0.0 {
            return Err(CliError::usage(format!(
                "--range-margin must be 0 or more, not {}",
                self.range_margin
            )));
        }
        if self.penalty == 0.0 && self.max_spread.is_infinite() && self.range_margin.is_infinite() {
            return Ok(None);
        }
        Ok(Some(oswm_lab::world_model::UncertaintyOptions {
            members: self.members,
            penalty: self.penalty,
            max_spread: self.max_spread,
            range_margin: self.range_margin,
            halt_penalty: self.halt_penalty,
        }))
    }
}

/// Fine-tuning of the model on each run's own context (`solve`, `table1`, `plan`).
#[derive(Debug, Args)]
struct FinetuneArgs {
    /// Fine-tune the model on the context before it is used (PPO trains or the planner
    /// plans inside it).
    #[arg(long)]
    finetune: bool,
    #[command(flatten)]
    settings: FinetuneSettings,
}

impl FinetuneArgs {
    /// The options, checked, or None without `--finetune`.
    fn checked(&self, seed: u64) -> Result<Option<FinetuneOptions>> {
        if !self.finetune {
            return Ok(None);
        }
        self.settings.checked(seed).map(Some)
    }
}

/// Fine-tuning options from their flags, checked.
fn finetune_options(
    steps: u64,
    seconds: f64,
    lr: f64,
    l2: f64,
    trainable: &str,
    seed: u64,
) -> Result<FinetuneOptions> {
    let o = FinetuneOptions {
        steps,
        seconds,
        lr,
        l2_to_start: l2,
        trainable: Trainable::from_name(trainable).ok_or_else(|| {
            CliError::usage(format!(
                "unknown trainable set `{trainable}` (all, last-layer or decoders)"
            ))
        })?,
        seed,
        ..FinetuneOptions::default()
    };
    o.validate()?;
    Ok(o)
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
    fn open(&self, experiment: &str) -> Result<(ModelFile, PathBuf)> {
        let out = self
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from("results").join(experiment));
        Ok((load_model_file(&self.model)?, out))
    }
}

#[derive(Debug, Subcommand)]
enum ExperimentCommand {
    /// Whether a context ensemble's spread ranks the model's one-step errors on held-out
    /// real transitions (Spearman's rank correlation per environment).
    Uncertainty {
        #[command(flatten)]
        common: ExperimentArgs,
        /// Comma-separated environments [default: all six].
        #[arg(long)]
        envs: Option<String>,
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
        common: ExperimentArgs,
        /// Comma-separated environments [default: all six].
        #[arg(long)]
        envs: Option<String>,
        /// Comma-separated context sizes.
        #[arg(long, default_value = "50,200,1000")]
        sizes: String,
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
        common: ExperimentArgs,
        /// Comma-separated environments [default: all six].
        #[arg(long)]
        envs: Option<String>,
        /// Comma-separated context sizes.
        #[arg(long, default_value = "50,100,200,500,1000")]
        sizes: String,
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
        common: ExperimentArgs,
        /// Comma-separated environments (GridWorld, CartPole-v0, Pendulum-v1).
        #[arg(long, default_value = "GridWorld,CartPole-v0,Pendulum-v1")]
        envs: String,
        /// Seed of the context.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[command(flatten)]
        finetune: FinetuneArgs,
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
        /// Also measure an int8 copy of the model (`oswm quantize`) on the same contexts
        /// and test sets, beside the model as loaded.
        #[arg(long, conflicts_with = "finetune")]
        int8: bool,
        #[command(flatten)]
        finetune: FinetuneArgs,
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
        #[command(flatten)]
        finetune: FinetuneArgs,
        #[command(flatten)]
        uncertainty: UncertaintyArgs,
        /// Also train PPO inside the MLP ensemble fitted on each run's context (the
        /// MLP-ensemble-PPO column, with the fitting time; about 15 s more a run).
        #[arg(long)]
        mlp_ensemble: bool,
        /// Also plan on the real environment (`oswm plan` with its defaults, the
        /// model's reward): the OSWM-MPC column, and MLP-ensemble-MPC with
        /// `--mlp-ensemble`; this many test episodes per seed (0: no MPC columns).
        #[arg(long, default_value_t = 0)]
        mpc_episodes: usize,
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
/// `--sizes`: context sizes of 10 to 100,000 transitions.
fn context_sizes(sizes: &str) -> Result<Vec<usize>> {
    names(sizes)
        .iter()
        .map(|s| match s.parse::<usize>() {
            Ok(n) if (10..=100_000).contains(&n) => Ok(n),
            _ => Err(CliError::usage(format!(
                "--sizes: `{s}` is not a context size in 10..=100000"
            ))),
        })
        .collect()
}

pub fn run(cli: Cli) -> Result<()> {
    if let Some(b) = cli.baseline {
        // The only setter, before any model is loaded.
        let _ = BASELINE.set(b.into());
    }
    match cli.command {
        Command::Inspect {
            model,
            context,
            batch,
        } => inspect::run(&model, context, batch),
        Command::Predict {
            model,
            context,
            snapshot,
            queries,
            out,
            discrete,
        } => {
            let source = match (context, snapshot) {
                (_, Some(p)) => predict::ContextSource::Snapshot(p),
                (Some(p), None) => predict::ContextSource::Csv(p, discrete),
                (None, None) => return Err(CliError::usage("--context or --snapshot is required")),
            };
            predict::run(&model, &source, &queries, out.as_deref())
        }
        Command::Encode {
            model,
            context,
            out,
        } => predict::encode(&model, &context.context, context.discrete, &out),
        Command::Quantize { input, out } => quantize::run(&input, &out),
        Command::Convert {
            from_reference,
            out,
            nhead,
        } => convert::from_reference(&from_reference, &out, nhead),
        Command::Train {
            config,
            out,
            resume,
            max_steps,
            matmul,
        } => train::run(&config, &out, resume, max_steps, matmul.as_deref()),
        Command::Prior { command } => prior::run(command),
        Command::Bench {
            model,
            no_paper,
            encode_sizes,
        } => {
            if let Some(n) = encode_sizes
                .iter()
                .find(|&&n| !(2..=1_000_000).contains(&n))
            {
                return Err(CliError::usage(format!(
                    "--encode-sizes: {n} is outside 2..=1000000"
                )));
            }
            bench::run(&model, no_paper, &encode_sizes)
        }
        Command::Env {
            command: EnvCommand::Replay { env: name },
        } => env::replay(&name),
        Command::Experiment {
            command:
                ExperimentCommand::Uncertainty {
                    common,
                    envs,
                    members,
                    experts,
                    seed,
                },
        } => {
            if !(2..=64).contains(&members) {
                return Err(CliError::usage(format!(
                    "--members must lie in 2..=64, not {members}"
                )));
            }
            let envs = env_names(envs.as_deref())?;
            let (m, out) = common.open("uncertainty")?;
            crate::out!(
                "{}",
                oswm_lab::experiments::uncertainty::run(
                    &m.model, &envs, members, &experts, seed, &out
                )?
            )?;
            Ok(())
        }
        Command::Experiment {
            command:
                ExperimentCommand::Finetune {
                    common,
                    envs,
                    sizes,
                    seed,
                    ensemble,
                    settings,
                },
        } => {
            let finetune = settings.checked(seed)?;
            let sizes = context_sizes(&sizes)?;
            let envs = env_names(envs.as_deref())?;
            let (m, out) = common.open("finetune")?;
            let opts = oswm_lab::experiments::finetune::FinetuneExperiment {
                envs,
                sizes,
                seed,
                finetune: Some(finetune),
                ensemble,
            };
            crate::out!("{}", oswm_lab::experiments::finetune::run(&m, &opts, &out)?)?;
            Ok(())
        }
        Command::Experiment {
            command:
                ExperimentCommand::ContextSize {
                    common,
                    envs,
                    sizes,
                    seed,
                    ensemble,
                },
        } => {
            let sizes = context_sizes(&sizes)?;
            let envs = env_names(envs.as_deref())?;
            let (m, out) = common.open("context-size")?;
            let opts = oswm_lab::experiments::finetune::FinetuneExperiment {
                envs,
                sizes,
                seed,
                finetune: None,
                ensemble,
            };
            crate::out!("{}", oswm_lab::experiments::finetune::run(&m, &opts, &out)?)?;
            Ok(())
        }
        Command::Experiment {
            command:
                ExperimentCommand::RewardMap {
                    common,
                    envs,
                    seed,
                    finetune,
                },
        } => {
            let finetune = finetune.checked(seed)?;
            let envs = names(&envs);
            let (m, out) = common.open("reward-map")?;
            crate::out!(
                "{}",
                oswm_lab::experiments::reward_map::run(&m, &envs, seed, finetune.as_ref(), &out)?
            )?;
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
                    int8,
                    finetune,
                },
        } => {
            let finetune = finetune.checked(seed)?;
            let envs = env_names(envs.as_deref())?;
            let (m, out) = common.open("proxy-loss")?;
            crate::out!(
                "{}",
                oswm_lab::experiments::proxy_loss::run(
                    &m,
                    &oswm_lab::experiments::proxy_loss::ProxyLossOptions {
                        envs,
                        experts: &experts,
                        expert_steps,
                        ensemble_size: ensemble,
                        seed,
                        int8,
                        finetune: finetune.as_ref(),
                    },
                    &out
                )?
            )?;
            Ok(())
        }
        Command::Experiment {
            command:
                ExperimentCommand::Table1 {
                    common,
                    envs,
                    seeds,
                    ppo,
                    finetune,
                    uncertainty,
                    mlp_ensemble,
                    mpc_episodes,
                },
        } => {
            let protocol = ppo.checked()?;
            let finetune = finetune.checked(0)?;
            let uncertainty = uncertainty.checked()?;
            let seeds = seeds
                .split(',')
                .map(|s| {
                    s.trim()
                        .parse::<u64>()
                        .map_err(|_| CliError::usage(format!("--seeds: `{s}` is not a number")))
                })
                .collect::<Result<Vec<_>>>()?;
            let envs = env_names(envs.as_deref())?;
            let (m, out) = common.open("table1")?;
            let opts = oswm_lab::experiments::table1::Table1Options {
                envs,
                seeds,
                protocol,
                finetune,
                uncertainty,
                mlp_ensemble,
                mpc: (mpc_episodes > 0).then_some(oswm_lab::experiments::table1::MpcOptions {
                    config: oswm_infer::plan::PlanConfig::default(),
                    episodes: mpc_episodes,
                }),
            };
            crate::out!("{}", oswm_lab::experiments::table1::run(&m, &opts, &out)?)?;
            Ok(())
        }
        Command::Solve {
            env,
            model,
            seed,
            ppo,
            finetune,
            uncertainty,
            context_starts,
            world_model,
        } => {
            let protocol = ppo.checked()?;
            let finetune = finetune.checked(seed)?;
            let uncertainty = uncertainty.checked()?;
            let strategy = oswm_lab::world_model::Strategy::Random;
            let world_model = world_model_named(&world_model)?;
            solve::run(
                &model,
                lab_solve::SolveOptions {
                    env,
                    seed,
                    protocol,
                    strategy,
                    context_starts,
                    finetune,
                    uncertainty,
                },
                world_model,
            )
        }
        Command::Plan {
            env,
            model,
            planner,
            horizon,
            population,
            iterations,
            elite_fraction,
            keep_elites,
            momentum,
            noise_correlation,
            correction,
            episodes,
            objective,
            seed,
            world_model,
            finetune,
        } => {
            let world_model = world_model_named(&world_model)?;
            let objective = match objective.as_str() {
                "model" => plan::PlanObjective::Model,
                "known" => plan::PlanObjective::Known,
                other => {
                    return Err(CliError::usage(format!(
                        "--objective: `{other}` is not model or known"
                    )))
                }
            };
            let method = match planner.as_str() {
                "cem" => oswm_infer::plan::Method::Cem,
                "mppi" => oswm_infer::plan::Method::Mppi,
                other => {
                    return Err(CliError::usage(format!(
                        "--planner: unknown planner `{other}` (cem or mppi)"
                    )))
                }
            };
            if episodes == 0 {
                return Err(CliError::usage("--episodes must be positive"));
            }
            let run = plan::PlanRun {
                env: env.clone(),
                config: oswm_infer::plan::PlanConfig {
                    method,
                    horizon,
                    population,
                    iterations,
                    elite_fraction,
                    keep_elites,
                    momentum,
                    noise_correlation,
                    ..Default::default()
                },
                episodes,
                seed,
                finetune: finetune.checked(seed)?,
                objective,
                world_model,
                correction,
            };
            // Only OSWM reads the model file: the MLP ensemble and the true dynamics
            // plan without one.
            let file = match run.world_model {
                lab_solve::WorldModel::Oswm => Some(load_model_file(&model)?),
                _ => None,
            };
            let r = plan::plan(file.as_ref(), &run)?;
            let (m, sd) = oswm_lab::experiments::mean_std(&r.returns);
            let tuned = if run.finetune.is_some() {
                "fine-tuned "
            } else {
                ""
            };
            // The settings that differ from the defaults, so a line names what it measured.
            let base = oswm_infer::plan::PlanConfig::default();
            let mut extra = String::new();
            for (name, value, default) in [
                ("elites", elite_fraction, base.elite_fraction),
                ("keep", keep_elites, base.keep_elites),
                ("momentum", momentum, base.momentum),
                ("rho", noise_correlation, base.noise_correlation),
                ("correction", correction, 0.0),
            ] {
                if value != default {
                    extra += &format!(" {name}={value}");
                }
            }
            crate::outln!(
                "{env} seed {seed}: {planner} H={horizon} P={population} I={iterations}{extra} in {tuned}{}, {:?} objective: real return {m:.1} ± {sd:.1} over {episodes} episodes, {:.1} ms per control step",
                world_model.name(),
                run.objective,
                r.ms_per_step
            )?;
            Ok(())
        }
        Command::Finetune {
            model,
            context: ContextCsv { context, discrete },
            out,
            steps,
            seconds,
            lr,
            l2,
            trainable,
            seed,
        } => {
            let opts = finetune_options(steps, seconds, lr, l2, &trainable, seed)?;
            let file = load_model_file(&model)?;
            let tr = predict::read_context(&context, discrete)?;
            let (bytes, _) = file.finetuned_bytes(&tr, &opts, "")?;
            oswm_lab::error::write_atomic(&out, &bytes)?;
            crate::outln!("wrote {}", out.display())?;
            Ok(())
        }
    }
}

/// The environments of `--envs`, or every environment `oswm_env::make` knows; an unknown
/// name is an error.
fn env_names(list: Option<&str>) -> Result<Vec<String>> {
    let envs = list.map_or_else(
        || oswm_env::NAMES.iter().map(|n| n.to_string()).collect(),
        names,
    );
    // An unknown name fails here, before the experiment writes anything.
    for e in &envs {
        oswm_lab::protocol::make(e)?;
    }
    Ok(envs)
}

/// The items of a comma-separated list.
fn names(list: &str) -> Vec<String> {
    list.split(',')
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .collect()
}

/// `--world-model`: `oswm`, `mlp-ensemble` or `true`.
fn world_model_named(name: &str) -> Result<lab_solve::WorldModel> {
    match name {
        "oswm" => Ok(lab_solve::WorldModel::Oswm),
        "mlp-ensemble" => Ok(lab_solve::WorldModel::MlpEnsemble),
        "true" => Ok(lab_solve::WorldModel::TrueDynamics),
        other => Err(CliError::usage(format!(
            "--world-model: unknown `{other}` (oswm, mlp-ensemble or true)"
        ))),
    }
}

/// Loads a model file, naming it in the error.
pub(crate) fn load_model(path: &std::path::Path) -> Result<oswm_infer::Model> {
    let mut model = oswm_infer::Model::from_safetensors(&oswm_lab::error::read(path)?)
        .map_err(|e| CliError::model_file(path, e))?;
    if let Some(&mode) = BASELINE.get() {
        model.config.baseline = mode;
    }
    Ok(model)
}
