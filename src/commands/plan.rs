//! `oswm plan ENV`: model-predictive control on the real environment ([`oswm_lab::plan`]),
//! printing the mean real return and the time of a control step.

use super::args::{EnvName, FinetuneChoice, WorldModelArg};
use super::load::load_model_file;
use crate::error::{CliError, Result};
use oswm_infer::plan::{Method, PlanConfig};
use oswm_lab::plan::{self as lab_plan, PlanObjective};
use oswm_lab::solve::WorldModel;
use oswm_train::finetune::FinetuneOptions;
use std::path::PathBuf;

/// `--planner`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PlannerArg {
    /// The cross-entropy method: refit a Gaussian to the elite sequences.
    Cem,
    /// Model-predictive path integral: a softmax-weighted mean of every sequence.
    Mppi,
}

impl From<PlannerArg> for Method {
    fn from(p: PlannerArg) -> Self {
        match p {
            PlannerArg::Cem => Method::Cem,
            PlannerArg::Mppi => Method::Mppi,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::ValueEnum;

    /// `oswm plan` prints `Method::name`, and the CLI tests read the settings back through
    /// it: it must be the spelling `--planner` takes, which clap derives on its own.
    #[test]
    fn method_names_are_the_flags_spellings() {
        for p in PlannerArg::value_variants() {
            let flag = p.to_possible_value().unwrap();
            assert_eq!(Method::from(*p).name(), flag.get_name());
        }
    }
}

/// `--objective`: what the plan maximises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ObjectiveArg {
    /// The model's predicted reward (the paper's setting).
    Model,
    /// A cost written from the environment's definition (all six of the paper's); the
    /// model supplies only the dynamics.
    Known,
}

impl From<ObjectiveArg> for PlanObjective {
    fn from(o: ObjectiveArg) -> Self {
        match o {
            ObjectiveArg::Model => PlanObjective::Model,
            ObjectiveArg::Known => PlanObjective::Known,
        }
    }
}

/// Most real episodes one `oswm plan` runs (each is up to 200 control steps of a full
/// plan; more is a long-running experiment, not a command).
const MAX_EPISODES: usize = 10_000;

/// `oswm plan`'s arguments.
#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// The environment.
    #[arg(value_enum)]
    env: EnvName,
    /// Model file (read only with `--world-model oswm`).
    #[arg(long, default_value = super::args::DEFAULT_MODEL)]
    model: PathBuf,
    /// The planner [default: the environment's, docs/planning.md]
    #[arg(long, value_enum)]
    planner: Option<PlannerArg>,
    /// Steps of each imagined rollout [default: the environment's, docs/planning.md]
    #[arg(long)]
    horizon: Option<usize>,
    /// Action sequences per iteration [default: the environment's]
    #[arg(long)]
    population: Option<usize>,
    /// Refits per control step [default: the environment's]
    #[arg(long)]
    iterations: Option<usize>,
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
    /// model as it is [default: the environment's, 0 but SimpleEnv's 1]
    #[arg(long)]
    correction: Option<f32>,
    /// Grow the context with the controller's own real transitions, re-encoding it every
    /// K of them (`--world-model oswm` only); without it the context stays the one-shot
    /// 1,000 random transitions.
    #[arg(long, value_name = "K")]
    grow_context: Option<usize>,
    /// Real episodes.
    #[arg(long, default_value_t = 5)]
    episodes: usize,
    /// What the plan maximises [default: the known cost where one is written for the
    /// environment, else the model's reward]
    #[arg(long, value_enum)]
    objective: Option<ObjectiveArg>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The world model planned in.
    #[arg(long, value_enum, default_value_t = WorldModelArg::Oswm)]
    world_model: WorldModelArg,
    #[command(flatten)]
    finetune: FinetuneChoice,
}

/// Runs `oswm plan` and prints its one line.
pub fn run(args: PlanArgs) -> Result<()> {
    if !(1..=MAX_EPISODES).contains(&args.episodes) {
        return Err(CliError::usage(format!(
            "--episodes must lie in 1..={MAX_EPISODES}, not {}",
            args.episodes
        )));
    }
    let world_model: WorldModel = args.world_model.into();
    if let Some(k) = args.grow_context {
        if k == 0 || world_model != WorldModel::Oswm {
            return Err(CliError::usage(
                "--grow-context K needs K >= 1 and --world-model oswm (the context it grows is OSWM's)",
            ));
        }
    }
    let env = args.env.name();
    let defaults = oswm_lab::protocol::plan_defaults(env);
    let objective = args
        .objective
        .map_or(defaults.objective, PlanObjective::from);
    let setup = defaults.setup_for(objective);
    let config = PlanConfig {
        method: args.planner.map_or(defaults.method, Method::from),
        horizon: args.horizon.unwrap_or(defaults.horizon),
        population: args.population.unwrap_or(defaults.population),
        iterations: args.iterations.unwrap_or(defaults.iterations),
        elite_fraction: args.elite_fraction,
        keep_elites: args.keep_elites,
        momentum: args.momentum,
        noise_correlation: args.noise_correlation,
        ..Default::default()
    };
    // Checked before the model is read and before any workspace is sized.
    config
        .validate()
        .map_err(|e| CliError::usage(e.to_string()))?;
    let run = lab_plan::PlanRun {
        env: env.to_string(),
        config,
        episodes: args.episodes,
        seed: args.seed,
        // A row fine-tunes OSWM only: the MLP ensemble and the true dynamics have nothing
        // to tune.
        finetune: args.finetune.checked_for_row(
            args.seed,
            setup.finetune.filter(|_| world_model == WorldModel::Oswm),
        )?,
        objective,
        world_model,
        correction: args.correction.unwrap_or(defaults.correction),
        grow_context: args.grow_context,
        // The environment's plan-default baseline for the objective, unless `--baseline`
        // names one (then already the model's).
        baseline: setup
            .baseline
            .filter(|_| super::load::BASELINE.get().is_none()),
    };
    // Only OSWM reads the model file: the MLP ensemble and the true dynamics plan
    // without one.
    let file = match world_model {
        WorldModel::Oswm => Some(load_model_file(&args.model)?),
        _ => None,
    };
    if let Some(f) = &file {
        oswm_lab::allocation::check(&oswm_lab::allocation::Job::Plan {
            model: &f.model.config,
            dtype: f.model.weight_dtype,
            rows: 1000,
            plan: &run.config,
        })?;
    }
    let r = lab_plan::plan(file.as_ref(), &run)?;
    let (m, sd) = oswm_lab::experiments::mean_std(&r.returns);
    let tuned = if run.finetune.is_some() {
        "fine-tuned "
    } else {
        ""
    };
    // The settings that differ from the defaults, so a line names what it measured.
    let base = PlanConfig::default();
    let mut extra = String::new();
    for (name, value, default) in [
        ("elites", args.elite_fraction, base.elite_fraction),
        ("keep", args.keep_elites, base.keep_elites),
        ("momentum", args.momentum, base.momentum),
        ("rho", args.noise_correlation, base.noise_correlation),
        ("correction", run.correction, 0.0),
    ] {
        if value != default {
            extra += &format!(" {name}={value}");
        }
    }
    if let Some(k) = args.grow_context {
        extra += &format!(" grow-context={k}");
    }
    // Fine-tuning other than the engine's step count is a setting of its own.
    if let Some(f) = run
        .finetune
        .as_ref()
        .filter(|f| f.steps != FinetuneOptions::default().steps)
    {
        extra += &format!(" finetune-steps={}", f.steps);
    }
    // The baseline OSWM's contexts were encoded with (the row's, `--baseline`'s or the
    // file's), so that a result file says what it measured without the protocol beside it.
    if let Some(f) = &file {
        let mode = run.baseline.unwrap_or(f.model.config.baseline);
        extra += &format!(" baseline={}", mode.name());
    }
    let planner = run.config.method.name();
    crate::outln!(
        "{env} seed {}: {planner} H={} P={} I={}{extra} in {tuned}{}, {:?} objective: real return {m:.1} ± {sd:.1} over {} episodes, {:.1} ms per control step",
        args.seed,
        run.config.horizon,
        run.config.population,
        run.config.iterations,
        world_model.name(),
        run.objective,
        args.episodes,
        r.ms_per_step
    )?;
    Ok(())
}
