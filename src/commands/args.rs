//! What several subcommands take: the closed sets of values as `clap::ValueEnum`s, and the
//! groups of flags that `solve`, `plan`, `table1` and the experiments share, each checked
//! into the library's options before anything is allocated.

use crate::error::{CliError, Result};
use clap::{Args, ValueEnum};
use oswm_lab::solve as lab_solve;
use oswm_train::finetune::{FinetuneOptions, Trainable};
use std::path::PathBuf;

/// The path of the shipped default model, the default of every `--model` that has one.
pub const DEFAULT_MODEL: &str = "models/default/model.safetensors";

/// An environment of the paper (`oswm_env::make`'s names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EnvName {
    /// The paper's 8x8 grid (appendix).
    #[value(name = "GridWorld")]
    GridWorld,
    /// The paper's 1-D `s' = clip(s + a)`.
    #[value(name = "SimpleEnv")]
    SimpleEnv,
    /// gymnasium's CartPole-v0.
    #[value(name = "CartPole-v0")]
    CartPole,
    /// gymnasium's MountainCar-v0.
    #[value(name = "MountainCar-v0")]
    MountainCar,
    /// gymnasium's Pendulum-v1.
    #[value(name = "Pendulum-v1")]
    Pendulum,
    /// gymnasium's Reacher-v4 (MuJoCo).
    #[value(name = "Reacher-v4")]
    Reacher,
}

impl EnvName {
    /// Every environment, in the paper's order.
    pub const ALL: [EnvName; 6] = [
        EnvName::GridWorld,
        EnvName::SimpleEnv,
        EnvName::CartPole,
        EnvName::MountainCar,
        EnvName::Pendulum,
        EnvName::Reacher,
    ];

    /// The registered name.
    pub fn name(self) -> &'static str {
        match self {
            EnvName::GridWorld => "GridWorld",
            EnvName::SimpleEnv => "SimpleEnv",
            EnvName::CartPole => "CartPole-v0",
            EnvName::MountainCar => "MountainCar-v0",
            EnvName::Pendulum => "Pendulum-v1",
            EnvName::Reacher => "Reacher-v4",
        }
    }
}

/// `--envs`: the environments named, or all six when the flag is absent.
pub fn env_names(list: &[EnvName]) -> Vec<String> {
    let list = if list.is_empty() {
        &EnvName::ALL[..]
    } else {
        list
    };
    list.iter().map(|e| e.name().to_string()).collect()
}

/// `--baseline`: the engine's [`oswm_infer::BaselineMode`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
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

/// `--world-model`: what PPO trains in or the planner plans in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum WorldModelArg {
    /// OSWM given the context (the paper).
    Oswm,
    /// Five MLPs fitted on the same context, delta targets: what a practitioner would fit.
    MlpEnsemble,
    /// The environment itself: the planner's ceiling on the same episodes (`plan` only).
    True,
}

impl From<WorldModelArg> for lab_solve::WorldModel {
    fn from(w: WorldModelArg) -> Self {
        match w {
            WorldModelArg::Oswm => lab_solve::WorldModel::Oswm,
            WorldModelArg::MlpEnsemble => lab_solve::WorldModel::MlpEnsemble,
            WorldModelArg::True => lab_solve::WorldModel::TrueDynamics,
        }
    }
}

/// `--trainable`: which tensors fine-tuning trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TrainableArg {
    /// Every tensor.
    All,
    /// The last transformer layer and both decoders.
    LastLayer,
    /// The decoders only.
    Decoders,
}

impl From<TrainableArg> for Trainable {
    fn from(t: TrainableArg) -> Self {
        match t {
            TrainableArg::All => Trainable::All,
            TrainableArg::LastLayer => Trainable::LastLayer,
            TrainableArg::Decoders => Trainable::Decoders,
        }
    }
}

/// `--target`: what the state slots of a prior batch's `y` hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TargetArg {
    /// The next state (the paper).
    #[value(name = "next_state")]
    NextState,
    /// The state change `s' - s`.
    Delta,
}

impl From<TargetArg> for oswm_infer::Target {
    fn from(t: TargetArg) -> Self {
        match t {
            TargetArg::NextState => oswm_infer::Target::NextState,
            TargetArg::Delta => oswm_infer::Target::Delta,
        }
    }
}

/// A context of real transitions in a CSV file (`oswm encode`, `oswm finetune`).
#[derive(Debug, Args)]
pub struct ContextCsv {
    /// Context CSV: s0..s{n-1}, a0..a{m-1}, ns0..ns{n-1}, r.
    #[arg(long)]
    pub context: PathBuf,
    /// Number of discrete actions, if the single action column holds an index.
    #[arg(long)]
    pub discrete: Option<usize>,
}

/// The PPO protocol of `solve` and `table1`.
#[derive(Debug, Args)]
pub struct PpoArgs {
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
    pub fn checked(&self) -> Result<lab_solve::Protocol> {
        if self.n_steps == 0 || self.eval_every == 0 {
            return Err(CliError::usage(
                "--n-steps and --eval-every must be positive",
            ));
        }
        if self.context < 2 {
            return Err(CliError::usage("--context must be at least 2 transitions"));
        }
        if let Some(steps) = self.steps {
            if steps < self.eval_every {
                return Err(CliError::usage(format!(
                    "--steps {steps} is less than --eval-every {}: no checkpoint would be evaluated",
                    self.eval_every
                )));
            }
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

/// How to fine-tune, as flags (`solve`, `plan`, `table1`, `experiment finetune`).
#[derive(Debug, Args)]
pub struct FinetuneSettings {
    /// Fine-tuning: at most this many AdamW steps [default: 300, or as many as an
    /// environment's plan row names where it fine-tunes unasked]
    #[arg(long)]
    finetune_steps: Option<u64>,
    /// Fine-tuning: wall-clock budget in seconds [default: 15; none where an environment's
    /// plan row fine-tunes unasked, so that its plan is the same on any machine]
    #[arg(long)]
    finetune_seconds: Option<f64>,
    /// Fine-tuning: learning rate.
    #[arg(long, default_value_t = 1e-4)]
    finetune_lr: f64,
    /// Fine-tuning: strength of the pull towards the pretrained weights (0: none; inf).
    #[arg(long, default_value_t = 0.0)]
    finetune_l2: f64,
    /// Fine-tuning: which tensors train.
    #[arg(long, value_enum, default_value_t = TrainableArg::All)]
    finetune_trainable: TrainableArg,
}

/// `--finetune-seconds` where it is not given.
const FINETUNE_SECONDS: f64 = 15.0;

impl FinetuneSettings {
    /// The options, checked; `seed` seeds the splits.
    pub fn checked(&self, seed: u64) -> Result<FinetuneOptions> {
        self.checked_within(seed, FINETUNE_SECONDS, FinetuneOptions::default().steps)
    }

    /// [`Self::checked`] with `seconds` the wall-clock budget and `steps` the step count
    /// unless one is given.
    fn checked_within(&self, seed: u64, seconds: f64, steps: u64) -> Result<FinetuneOptions> {
        finetune_options(
            FinetuneFlags {
                steps: self.finetune_steps.unwrap_or(steps),
                seconds: self.finetune_seconds.unwrap_or(seconds),
                lr: self.finetune_lr,
                l2: self.finetune_l2,
                trainable: self.finetune_trainable,
            },
            seed,
        )
    }

    /// The settings as given, whether or not `--finetune` asks for them: a value out of
    /// range is an error even where it would not be used.
    fn check_unused(&self) -> Result<()> {
        self.checked(0).map(|_| ())
    }
}

/// Fine-tuning of the model on each run's own context (`solve`, `table1`, `plan`).
#[derive(Debug, Args)]
pub struct FinetuneChoice {
    /// Fine-tune the model on the context before it is used (PPO trains or the planner
    /// plans inside it).
    #[arg(long)]
    finetune: bool,
    /// `oswm plan`: plan in the model as it is where the environment's row fine-tunes it
    /// (docs/planning.md).
    #[arg(long, conflicts_with = "finetune")]
    no_finetune: bool,
    #[command(flatten)]
    settings: FinetuneSettings,
}

impl FinetuneChoice {
    /// The options, checked, or None without `--finetune` (the settings are checked
    /// either way).
    pub fn checked(&self, seed: u64) -> Result<Option<FinetuneOptions>> {
        if self.no_finetune {
            return Err(CliError::usage(
                "--no-finetune is `oswm plan`'s: nothing else fine-tunes unasked",
            ));
        }
        self.checked_for_row(seed, None)
    }

    /// `oswm plan`'s: as [`Self::checked`], but where the environment's row fine-tunes
    /// (`row_steps`, its step count) and neither `--finetune` nor `--no-finetune` is
    /// given, the row's fine-tuning ([`oswm_lab::protocol::row_finetune`]) with any
    /// `--finetune-*` flag given in place of its value.
    pub fn checked_for_row(
        &self,
        seed: u64,
        row_steps: Option<u64>,
    ) -> Result<Option<FinetuneOptions>> {
        let row = row_steps.filter(|_| !self.no_finetune && !self.finetune);
        if !self.finetune && row.is_none() {
            self.settings.check_unused()?;
            return Ok(None);
        }
        let options = match row {
            Some(steps) => oswm_lab::protocol::row_finetune(seed, steps),
            None => FinetuneOptions {
                seconds: FINETUNE_SECONDS,
                ..FinetuneOptions::default()
            },
        };
        self.settings
            .checked_within(seed, options.seconds, options.steps)
            .map(Some)
    }
}

/// The fine-tuning values of `oswm finetune`'s flags or of a [`FinetuneSettings`].
#[derive(Debug, Clone, Copy)]
pub struct FinetuneFlags {
    /// At most this many AdamW steps.
    pub steps: u64,
    /// Wall-clock budget, s.
    pub seconds: f64,
    /// Learning rate.
    pub lr: f64,
    /// Pull towards the pretrained weights.
    pub l2: f64,
    /// Which tensors train.
    pub trainable: TrainableArg,
}

/// Fine-tuning options from their flags, checked.
pub fn finetune_options(f: FinetuneFlags, seed: u64) -> Result<FinetuneOptions> {
    let o = FinetuneOptions {
        steps: f.steps,
        seconds: f.seconds,
        lr: f.lr,
        l2_to_start: f.l2,
        trainable: f.trainable.into(),
        seed,
        ..FinetuneOptions::default()
    };
    o.validate()?;
    Ok(o)
}

/// Uncertainty-aware imagined steps (`solve`, `table1`).
#[derive(Debug, Args)]
pub struct UncertaintyArgs {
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
    pub fn checked(&self) -> Result<Option<oswm_lab::world_model::UncertaintyOptions>> {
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
        check_members(self.members)?;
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

/// `--members` of a context ensemble: 2 to 64.
pub fn check_members(members: usize) -> Result<()> {
    if (2..=64).contains(&members) {
        Ok(())
    } else {
        Err(CliError::usage(format!(
            "--members must lie in 2..=64, not {members}"
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Flags {
        #[command(flatten)]
        finetune: FinetuneChoice,
    }

    fn choice(flags: &[&str]) -> FinetuneChoice {
        let argv = std::iter::once("oswm").chain(flags.iter().copied());
        Flags::try_parse_from(argv).unwrap().finetune
    }

    /// A row that fine-tunes gets `row_finetune`'s options from no flags at all: the
    /// flags' defaults must be the engine's, the time limit lifted.
    #[test]
    fn a_rows_fine_tuning_is_row_finetune_and_flags_replace_its_values() {
        let row = oswm_lab::protocol::row_finetune(7, 1000);
        assert_eq!(row.steps, 1000);
        assert_eq!(
            choice(&[]).checked_for_row(7, Some(1000)).unwrap(),
            Some(row)
        );
        assert_eq!(choice(&[]).checked_for_row(7, None).unwrap(), None);
        assert_eq!(
            choice(&["--no-finetune"])
                .checked_for_row(7, Some(1000))
                .unwrap(),
            None
        );
        let steps = choice(&["--finetune-steps", "9"]).checked_for_row(7, Some(1000));
        assert_eq!(
            steps.unwrap().map(|o| (o.steps, o.seconds)),
            Some((9, f64::INFINITY))
        );
        // Asked for on the command line, fine-tuning keeps the engine's steps and its
        // 15 s budget, whatever the row's.
        let asked = choice(&["--finetune"])
            .checked_for_row(7, Some(1000))
            .unwrap()
            .unwrap();
        assert_eq!(
            (asked.steps, asked.seconds),
            (FinetuneOptions::default().steps, FINETUNE_SECONDS)
        );
        assert!(Flags::try_parse_from(["oswm", "--finetune", "--no-finetune"]).is_err());
    }
}
