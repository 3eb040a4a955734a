//! `oswm plan ENV`: model-predictive control on the real environment. A context of 1,000
//! random transitions as in the paper, then at every real step a CEM or MPPI plan in the
//! world model, of which the first action is taken. The world model is OSWM given the
//! context (optionally fine-tuned on it) or the MLP ensemble fitted on the same context.

use crate::model_file::ModelFile;
use crate::solve::{WorldModel, ENSEMBLE_MEMBERS};
use crate::world_model::paper_context;
use crate::Result;
use oswm_env::{GridWorld, Space, GRID_SIZE};
use oswm_infer::plan::{
    ContextDynamics, Corrected, Dynamics, Objective, PlanActions, PlanConfig, Planner,
    PredictedReward,
};
use oswm_infer::{BaselineMode, Context, Model, Target, Transitions, Workspace};
use oswm_infer::{Predictions, Queries};
use oswm_rng::Rng;
use oswm_train::finetune::FinetuneOptions;
use std::borrow::Cow;
use std::time::Instant;

/// One `oswm plan` run.
#[derive(Debug, Clone)]
pub struct PlanRun {
    /// Environment name.
    pub env: String,
    /// The planner.
    pub config: PlanConfig,
    /// Real episodes.
    pub episodes: usize,
    /// Seed of the context, the planner and the episodes.
    pub seed: u64,
    /// Fine-tune the model on the context first.
    pub finetune: Option<FinetuneOptions>,
    /// Plan for the model's predicted reward, or for a cost a control engineer knows.
    pub objective: PlanObjective,
    /// The world model planned in.
    pub world_model: WorldModel,
    /// Gain of the correction by the model's error on the last real transition
    /// ([`Corrected`]); 0 plans in the model as it is.
    pub correction: f32,
    /// Grow the context with the controller's own real transitions, re-encoding it every
    /// this many of them ([`GrowingContext`]); None keeps the one-shot context.
    pub grow_context: Option<usize>,
    /// The closed-form baseline the context is encoded with in place of the model's
    /// `oswm.baseline` (an environment's plan default, [`crate::protocol::PlanDefaults`]);
    /// None keeps the model's. A model fine-tuned first is tuned under this baseline too.
    pub baseline: Option<BaselineMode>,
}

/// OSWM whose context grows with the controller's own real transitions: every `every`
/// observed transitions the context (the random-action one it started from, and all
/// that the controller has seen since) is encoded again, PETS's loop with an in-context
/// model in place of training. Stepping allocates nothing; a re-encoding allocates and
/// takes the time of an encoding of the grown context (its attention grows with the
/// square of the rows), counted in that control step.
pub struct GrowingContext<'m> {
    model: &'m Model,
    transitions: Transitions,
    ctx: Context,
    workspace: Workspace,
    batch: usize,
    every: usize,
    since: usize,
    /// The next state of the last transition observed: a transition that does not start
    /// there starts an episode.
    last_next: Vec<f32>,
}

impl<'m> GrowingContext<'m> {
    /// Starts from `transitions` (encoded here), for query batches of up to `batch` rows,
    /// re-encoding every `every` observed transitions.
    pub fn new(
        model: &'m Model,
        transitions: Transitions,
        batch: usize,
        every: usize,
    ) -> Result<Self> {
        if every == 0 {
            return Err(crate::Error::invalid("--grow-context must be at least 1"));
        }
        let ctx = Context::encode(model, &transitions)?;
        let workspace = Workspace::with_capacity(model, &ctx, batch);
        Ok(GrowingContext {
            model,
            transitions,
            ctx,
            workspace,
            batch,
            every,
            since: 0,
            last_next: Vec::new(),
        })
    }

    /// The context as last encoded.
    pub fn context(&self) -> &Context {
        &self.ctx
    }

    /// Transitions gathered so far (the encoded context holds those up to the last
    /// re-encoding).
    pub fn transitions(&self) -> &Transitions {
        &self.transitions
    }
}

impl Dynamics for GrowingContext<'_> {
    fn state_dims(&self) -> usize {
        self.ctx.state_dims()
    }

    fn action_space(&self) -> oswm_infer::ActionSpace {
        self.ctx.action_space()
    }

    fn step_batch(
        &mut self,
        queries: Queries<'_>,
        out: Predictions<'_>,
    ) -> std::result::Result<(), oswm_infer::Error> {
        self.workspace.predict(self.model, &self.ctx, queries, out)
    }

    fn observe(
        &mut self,
        state: &[f32],
        action: &[f32],
        next: &[f32],
        reward: f32,
    ) -> std::result::Result<(), oswm_infer::Error> {
        let start = self.last_next.as_slice() != state;
        self.transitions.push(state, action, next, reward, start)?;
        self.last_next.clear();
        self.last_next.extend_from_slice(next);
        self.since += 1;
        if self.since == self.every {
            self.since = 0;
            self.ctx = Context::encode(self.model, &self.transitions)?;
            self.workspace = Workspace::with_capacity(self.model, &self.ctx, self.batch);
        }
        Ok(())
    }
}

/// What the planner maximises.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanObjective {
    /// The model's predicted reward (the paper's setting).
    Model,
    /// A known cost of the state and action, written from the environment's definition
    /// ([`KnownCost`]); the model supplies only the dynamics.
    Known,
}

/// Per-environment costs an engineer would write down, as rewards (higher is better),
/// from the observation the model predicts:
/// - GridWorld: the environment's own reward of the predicted cell (rounded to the
///   grid): `-1 + 0.01 x`, 10 less on the outer ring, 10 more on a goal cell; the
///   model's reward head is what fails there (its dynamics are exact once rounded);
/// - SimpleEnv: the environment's own reward, `-|s'|` with `s'` clipped to its ±30;
/// - CartPole-v0: 1 - (theta / 0.2095 rad)^2 - (x / 2.4 m)^2, the pole upright and the
///   cart centred, scaled to the termination limits (gymnasium pays 1 a step alive, which
///   a short horizon cannot tell apart);
/// - MountainCar-v0: -1 a step (gymnasium's) plus the car's mechanical energy short of
///   what the goal needs, in units of that: min(0, E / E_goal - 1) with E = v^2 / 2 +
///   (0.0025 / 3) sin(3x), the potential of gymnasium's gravity term 0.0025 cos(3x), and
///   E_goal the potential at x = 0.5 (gymnasium's -1 alone is flat over any horizon that
///   does not reach the goal; energy is what a controller pumps);
/// - Pendulum-v1: gymnasium's own reward, -(theta^2 + 0.1 thetadot^2 + 0.001 u^2), with
///   theta = atan2(sin, cos) from the observation, minus 20 (E_top - E)^2 / (2 E_top)^2
///   with E = thetadot^2 / 2 + 15 cos(theta) (conserved without torque) and E_top = 15,
///   upright at rest's (the quadratic cost alone gives a 15-step plan from hanging down
///   nothing to climb: in the true dynamics it stays at -1,500; the energy term pumps);
/// - Reacher-v4: gymnasium's own reward, -|fingertip - target| - |u|^2, the distance from
///   the observation's last three entries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KnownCost {
    /// GridWorld's.
    GridWorld,
    /// SimpleEnv's.
    SimpleEnv,
    /// CartPole-v0's.
    CartPole,
    /// MountainCar-v0's.
    MountainCar,
    /// Pendulum-v1's.
    Pendulum,
    /// Reacher-v4's.
    Reacher,
}

/// SimpleEnv's state bound: `s'` is clipped to `[-SIMPLE_ENV_LIMIT, SIMPLE_ENV_LIMIT]`.
const SIMPLE_ENV_LIMIT: f32 = oswm_env::SIMPLE_ENV_STATE_LIMIT as f32;

/// MountainCar-v0's gravity term: `v += ... - GRAVITY cos(3x)` a step.
const MOUNTAIN_CAR_GRAVITY: f32 = 0.0025;
/// MountainCar-v0's goal position.
const MOUNTAIN_CAR_GOAL: f32 = 0.5;

impl KnownCost {
    /// The environments a cost is written for.
    pub const ENVS: &'static str =
        "GridWorld, SimpleEnv, CartPole-v0, MountainCar-v0, Pendulum-v1, Reacher-v4";

    /// The cost of `env`, if one is written here.
    pub fn new(env: &str) -> Option<Self> {
        match env {
            "GridWorld" => Some(KnownCost::GridWorld),
            "SimpleEnv" => Some(KnownCost::SimpleEnv),
            "CartPole-v0" => Some(KnownCost::CartPole),
            "MountainCar-v0" => Some(KnownCost::MountainCar),
            "Pendulum-v1" => Some(KnownCost::Pendulum),
            "Reacher-v4" => Some(KnownCost::Reacher),
            _ => None,
        }
    }
}

/// Pendulum-v1's `3 g / (2 l)` (1/s², g = 10, l = 1): `θ'' = PENDULUM_GRAVITY sin θ + 3 u`
/// with θ = 0 upright, so `θ'^2 / 2 + PENDULUM_GRAVITY cos θ` is conserved without torque.
const PENDULUM_GRAVITY: f32 = 15.0;
/// Weight of the squared energy gap in Pendulum-v1's cost, the gap measured in units of
/// the whole swing (hanging at rest to upright at rest, `2 PENDULUM_GRAVITY`). Below about
/// 10 the 15-step plan from hanging down still does not pump (`oswm-lab/tests/plan.rs`); 20 to 50
/// gave the same returns there.
const PENDULUM_ENERGY_WEIGHT: f32 = 20.0;

/// MountainCar-v0's mechanical energy per unit mass at position `x`, velocity `v`.
fn mountain_car_energy(x: f32, v: f32) -> f32 {
    0.5 * v * v + MOUNTAIN_CAR_GRAVITY / 3.0 * (3.0 * x).sin()
}

impl Objective for KnownCost {
    fn reward(&mut self, _: &[f32], a: &[f32], next: &[f32], _: f32) -> f32 {
        match self {
            KnownCost::GridWorld => {
                let (x, y) = (next[0].round() as i64, next[1].round() as i64);
                let step = -1.0 + 0.01 * x.clamp(0, GRID_SIZE - 1) as f32;
                if GridWorld::on_ring(x, y) {
                    step - 10.0
                } else if GridWorld::at_goal(x, y) {
                    step + 10.0
                } else {
                    step
                }
            }
            KnownCost::SimpleEnv => -next[0].clamp(-SIMPLE_ENV_LIMIT, SIMPLE_ENV_LIMIT).abs(),
            KnownCost::CartPole => 1.0 - (next[2] / 0.2095).powi(2) - (next[0] / 2.4).powi(2),
            KnownCost::MountainCar => {
                let goal = mountain_car_energy(MOUNTAIN_CAR_GOAL, 0.0);
                -1.0 + (mountain_car_energy(next[0], next[1]) / goal - 1.0).min(0.0)
            }
            KnownCost::Pendulum => {
                // gymnasium's cost, plus the energy short of (or past) upright at rest's:
                // the quadratic cost alone is flat over a 15-step horizon from hanging
                // down (no short plan reaches the top), the energy term is what pumps.
                let theta = next[1].atan2(next[0]);
                let energy = 0.5 * next[2] * next[2] + PENDULUM_GRAVITY * next[0];
                let gap = (PENDULUM_GRAVITY - energy) / (2.0 * PENDULUM_GRAVITY);
                -(theta * theta + 0.1 * next[2] * next[2] + 0.001 * a[0] * a[0])
                    - PENDULUM_ENERGY_WEIGHT * gap * gap
            }
            KnownCost::Reacher => {
                let d = &next[next.len() - 3..];
                -(d.iter().map(|v| v * v).sum::<f32>()).sqrt()
                    - a.iter().map(|u| u * u).sum::<f32>()
            }
        }
    }
}

/// What a run measured.
#[derive(Debug, Clone)]
pub struct PlanResult {
    /// Real return of every episode.
    pub returns: Vec<f64>,
    /// Mean wall time of one control step (one plan), in milliseconds.
    pub ms_per_step: f64,
    /// Seconds the MLP ensemble took to fit (0 for OSWM, which needs no fit).
    pub fit_s: f64,
}

/// Runs MPC on the real environment. `file` is the OSWM model, needed only for
/// [`WorldModel::Oswm`] (the others fit or are the environment itself).
pub fn plan(file: Option<&ModelFile>, run: &PlanRun) -> Result<PlanResult> {
    // Before the dynamics' workspaces are sized for the population.
    run.config.validate()?;
    let mut real = crate::protocol::make(&run.env)?;
    let tr = paper_context(&run.env, 1000, &mut Rng::new(run.seed, &[0xC0_47E7]))?;
    let label = format!("{} seed {}: ", run.env, run.seed);
    match run.world_model {
        WorldModel::Oswm => {
            let file =
                file.ok_or_else(|| crate::Error::invalid("planning in OSWM needs a model file"))?;
            let finetune = run.finetune.map(|f| FinetuneOptions {
                seed: run.seed,
                ..f
            });
            let mode = run.baseline.unwrap_or(file.net.config.baseline);
            let tuned = file.for_context_under(mode, &tr, finetune.as_ref(), &label)?;
            let mut model = tuned.map_or(Cow::Borrowed(&file.model), Cow::Owned);
            // A copy of the weights only where the baseline differs from the model's.
            if let Some(b) = run.baseline.filter(|b| *b != model.config.baseline) {
                model.to_mut().config.baseline = b;
            }
            let model = model.as_ref();
            if let Some(every) = run.grow_context {
                let growing = GrowingContext::new(model, tr, run.config.population, every)?;
                return control(growing, real.as_mut(), run, &label, 0.0);
            }
            let ctx = Context::encode(model, &tr)?;
            let dynamics = ContextDynamics::new(model, &ctx, run.config.population)?;
            let r = control(dynamics, real.as_mut(), run, &label, 0.0)?;
            crate::progress::context_baseline(&label, model, &ctx);
            Ok(r)
        }
        WorldModel::MlpEnsemble => {
            if run.finetune.is_some() {
                return Err(crate::Error::invalid(
                    "--world-model mlp-ensemble takes no --finetune flags",
                ));
            }
            let started = Instant::now();
            let ensemble =
                crate::baselines::Ensemble::fit(&tr, ENSEMBLE_MEMBERS, run.seed, Target::Delta);
            let fit_s = started.elapsed().as_secs_f64();
            crate::errln!(
                "{label}{ENSEMBLE_MEMBERS}-MLP ensemble (delta targets) fitted in {fit_s:.1} s"
            );
            control(ensemble, real.as_mut(), run, &label, fit_s)
        }
        WorldModel::TrueDynamics => {
            if run.finetune.is_some() {
                return Err(crate::Error::invalid(
                    "--world-model true takes no --finetune flags",
                ));
            }
            let dynamics = crate::true_dynamics::TrueDynamics::new(&run.env)?;
            control(dynamics, real.as_mut(), run, &label, 0.0)
        }
    }
}

/// The planner's action set for an environment's action space.
pub fn plan_actions(space: Space) -> PlanActions {
    match space {
        Space::Discrete(n) => PlanActions::Discrete(n),
        Space::Box { low, high } => PlanActions::Box { low, high },
    }
}

/// The control loop: every real step plans in `dynamics` (corrected by its error on the
/// last real transition when `run.correction` is set) and takes the first action.
fn control(
    dynamics: impl Dynamics,
    real: &mut dyn oswm_env::Env,
    run: &PlanRun,
    label: &str,
    fit_s: f64,
) -> Result<PlanResult> {
    let actions = plan_actions(real.action_space());
    let mut dynamics = Corrected::new(dynamics, run.correction)?;
    let dynamics = &mut dynamics;
    let mut planner = Planner::new(dynamics, actions, run.config)?;
    let judge = crate::protocol::make(&run.env)?;
    let mut term = |s: &[f32], _: usize| judge.terminates(s);
    let mut known = match run.objective {
        PlanObjective::Known => Some(KnownCost::new(&run.env).ok_or_else(|| {
            crate::Error::invalid(format!(
                "no known cost is written for {} ({})",
                run.env,
                KnownCost::ENVS
            ))
        })?),
        PlanObjective::Model => None,
    };
    let mut plan_rng = Rng::new(run.seed, &[0x91A4]);
    let mut episode_rng = Rng::new(run.seed, &[0x7E57]);
    let (mut returns, mut steps, mut seconds) = (Vec::new(), 0usize, 0.0f64);
    for ep in 0..run.episodes {
        let mut obs = real.reset(&mut episode_rng);
        planner.reset();
        dynamics.reset();
        let mut ret = 0.0;
        loop {
            let t = Instant::now();
            let planned = match known.as_mut() {
                Some(k) => planner.plan(dynamics, &obs, &mut term, k, &mut plan_rng),
                None => planner.plan(
                    dynamics,
                    &obs,
                    &mut term,
                    &mut PredictedReward,
                    &mut plan_rng,
                ),
            };
            let a = planned?.to_vec();
            seconds += t.elapsed().as_secs_f64();
            steps += 1;
            let s = real.step(&a)?;
            ret += s.reward;
            if s.terminated || s.truncated {
                break;
            }
            dynamics.observe(&obs, &a, &s.observation, s.reward as f32)?;
            obs = s.observation.to_vec();
        }
        crate::errln!("{label}episode {ep}: return {ret:.1}");
        returns.push(ret);
    }
    Ok(PlanResult {
        returns,
        ms_per_step: 1e3 * seconds / steps.max(1) as f64,
        fit_s,
    })
}
