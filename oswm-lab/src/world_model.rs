//! OSWM as an environment: a context of real transitions, collected by one of the paper's
//! strategies (docs/design.md §6, §8), encoded once; then steps of the engine's simulator behind the
//! `oswm_env::Env` trait, with the real environment's known termination function.

use crate::Result;
use oswm_env::{Env, EnvError, Observation, Space, Step};
use oswm_infer::Queries;
use oswm_infer::{
    ActionSpace, Context, ContextEnsemble, EnsemblePrediction, EnsembleWorkspace, Model, Simulator,
    SimulatorOptions, Transitions,
};
use oswm_rl::ppo::Policy;
use oswm_rng::Rng;

/// The error of a state too wide for an inline [`Observation`].
pub fn too_many_dims() -> EnvError {
    EnvError::Simulator(format!(
        "a state of more than {} dimensions",
        oswm_env::MAX_OBSERVATION
    ))
}

/// How the context's actions are chosen (the paper's Table 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Strategy {
    /// Uniformly random actions.
    Random,
    /// A random action held for 3 steps.
    Repeat,
    /// The expert's (sampled) actions.
    Expert,
    /// Each step the expert's action or a random one, 50/50.
    PExpert,
    /// Thirds: random, then p-expert, then expert.
    Mixture,
}

impl Strategy {
    /// Parses `random`, `repeat`, `expert`, `p-expert`, `mixture`.
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "random" => Strategy::Random,
            "repeat" => Strategy::Repeat,
            "expert" => Strategy::Expert,
            "p-expert" => Strategy::PExpert,
            "mixture" => Strategy::Mixture,
            _ => return None,
        })
    }

    /// Whether it needs an expert policy.
    pub fn needs_expert(self) -> bool {
        !matches!(self, Strategy::Random | Strategy::Repeat)
    }
}

/// A uniformly random action of a space.
pub fn random_action(space: &Space, rng: &mut Rng) -> Vec<f32> {
    match space {
        Space::Discrete(n) => vec![rng.below(*n) as f32],
        Space::Box { low, high } => low
            .iter()
            .zip(high)
            .map(|(l, h)| rng.range_f32(*l, *h))
            .collect(),
    }
}

/// The engine's action space for an environment's.
pub fn engine_action_space(space: &Space) -> ActionSpace {
    match space {
        Space::Discrete(n) => ActionSpace::Discrete { n: *n },
        Space::Box { low, .. } => ActionSpace::Continuous { dims: low.len() },
    }
}

/// Rolls `env` for `n` transitions, episodes cut at `cut` steps and run `past_end` steps
/// past their end before the reset, with actions from
/// `choose(transition index, observation, whether it starts an episode, rng)`.
fn rollout(
    env: &mut dyn Env,
    n: usize,
    (cut, past_end): (usize, usize),
    rng: &mut Rng,
    mut choose: impl FnMut(usize, &[f32], bool, &mut Rng) -> Vec<f32>,
) -> Result<Transitions> {
    let space = env.action_space();
    let mut tr = Transitions::new(env.observation_space().dims(), engine_action_space(&space))?;
    let mut obs = env.reset(rng);
    let (mut t, mut past) = (0, None);
    for i in 0..n {
        let action = choose(i, &obs, t == 0, rng);
        let step = env.step(&action)?;
        tr.push(&obs, &action, &step.observation, step.reward as f32, t == 0)?;
        t += 1;
        if past.is_none() && (step.terminated || step.truncated || t >= cut) {
            past = Some(0);
        } else if let Some(k) = past.as_mut() {
            *k += 1;
        }
        if past.is_some_and(|k| k >= past_end) {
            obs = env.reset(rng);
            (t, past) = (0, None);
        } else {
            obs = step.observation.to_vec();
        }
    }
    Ok(tr)
}

/// Collects `n` transitions from `env`, each action the expert's with probability
/// `1 - p_random` and uniformly random otherwise, episodes cut at `cut` steps (the
/// proxy-loss test sets use 0, 0.5 and 1).
pub fn collect_with_random_fraction(
    env: &mut dyn Env,
    expert: &Policy,
    p_random: f64,
    n: usize,
    cut: usize,
    rng: &mut Rng,
) -> Result<Transitions> {
    let space = env.action_space();
    rollout(env, n, (cut, 0), rng, |_, obs, _, rng| {
        if rng.chance(p_random) {
            random_action(&space, rng)
        } else {
            expert.sample(obs, rng).env_action
        }
    })
}

/// The paper's context of the real environment `name`: `n` random-action transitions,
/// episodes cut at 50 steps and run past their end as the protocol says
/// ([`crate::protocol::past_end`]).
pub fn paper_context(name: &str, n: usize, rng: &mut Rng) -> Result<Transitions> {
    let mut real = crate::protocol::make(name)?;
    let ends = (50, crate::protocol::past_end(name));
    collect_context(real.as_mut(), Strategy::Random, None, n, ends, rng)
}

/// `n` random-action transitions of `env`, episodes cut at 50 steps, none run past its end.
pub fn random_transitions(env: &mut dyn Env, n: usize, rng: &mut Rng) -> Result<Transitions> {
    collect_context(env, Strategy::Random, None, n, (50, 0), rng)
}

/// Collects `n` transitions from `env` with `strategy`; `ends = (cut, past_end)`: episodes
/// cut at `cut` steps and run `past_end` steps past their end (see [`crate::protocol::past_end`]).
pub fn collect_context(
    env: &mut dyn Env,
    strategy: Strategy,
    expert: Option<&Policy>,
    n: usize,
    ends: (usize, usize),
    rng: &mut Rng,
) -> Result<Transitions> {
    if strategy.needs_expert() && expert.is_none() {
        return Err(crate::Error::invalid(
            "this context strategy needs an expert policy",
        ));
    }
    let space = env.action_space();
    let (mut held, mut hold_left) = (Vec::new(), 0usize);
    rollout(env, n, ends, rng, |i, obs, episode_start, rng| {
        let phase = match strategy {
            Strategy::Mixture => {
                [Strategy::Random, Strategy::PExpert, Strategy::Expert][(3 * i / n).min(2)]
            }
            s => s,
        };
        let expert_action =
            |rng: &mut Rng| expert.expect("checked above").sample(obs, rng).env_action;
        if episode_start {
            hold_left = 0;
        }
        match phase {
            Strategy::Random => random_action(&space, rng),
            Strategy::Repeat => {
                if hold_left == 0 {
                    held = random_action(&space, rng);
                    hold_left = 3;
                }
                hold_left -= 1;
                held.clone()
            }
            Strategy::Expert => expert_action(rng),
            _ => {
                if rng.chance(0.5) {
                    expert_action(rng)
                } else {
                    random_action(&space, rng)
                }
            }
        }
    })
}

/// Where episodes of the learned environment start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Starts {
    /// Resets of the real environment (the paper).
    RealResets,
    /// Episode starts seen in the context (no real environment needed).
    Context,
}

type Term = Box<dyn FnMut(&[f32], usize) -> bool>;

/// How the learned environment answers its own uncertainty (MOPO, MOReL): the spread
/// of a context ensemble at each step's `(s, a)` ([`EnsemblePrediction::spread`]: the
/// largest member std over the outputs, in units of each output's std in the context).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UncertaintyOptions {
    /// Ensemble members (bootstrap resamples of the context).
    pub members: usize,
    /// λ: the reward of a step is the predicted reward minus λ times the spread.
    pub penalty: f64,
    /// An imagined episode ends at a step whose spread exceeds this: truncated (PPO
    /// bootstraps the value there), or, with `halt_penalty`, terminated.
    pub max_spread: f64,
    /// An imagined episode also ends where a next state leaves the context's range
    /// ([`Context::state_range`]) by more than this many of the context's standard
    /// deviations in any dimension. Outside that range the model extrapolates, and every
    /// bootstrap member alike (on CartPole-v0 the default model pulls the cart back to the
    /// centre beyond it, so a drifting policy is never punished), which no spread shows.
    pub range_margin: f64,
    /// κ: end such an episode as a termination with κ subtracted from that step's reward
    /// (MOReL's absorbing HALT state), so that PPO learns to stay where the ensemble
    /// agrees; a truncation costs it nothing, since the value is bootstrapped through it.
    pub halt_penalty: Option<f64>,
}

/// The ensemble, its buffers and the options, for [`OswmEnv::with_uncertainty`].
struct Uncertain<'a> {
    ensemble: &'a ContextEnsemble,
    workspace: EnsembleWorkspace,
    options: UncertaintyOptions,
    /// `[d_s]` the state before the step; `[d_s]`, `[d_s]`, `[1]`, `[1]` the ensemble's
    /// outputs.
    state: Vec<f32>,
    ns: Vec<f32>,
    ns_std: Vec<f32>,
    r: [f32; 1],
    r_std: [f32; 1],
    /// Per state dimension, the context's range widened by `range_margin` of its std
    /// (lowest, highest), raw units; empty when the margin is infinite.
    covered: Vec<(f32, f32)>,
}

/// OSWM behind the environment trait.
pub struct OswmEnv<'a> {
    sim: Simulator<'a, Term>,
    real: Box<dyn Env>,
    starts: Starts,
    uncertain: Option<Uncertain<'a>>,
    model: &'a Model,
}

impl<'a> OswmEnv<'a> {
    /// A learned copy of the environment called `name`, from an encoded context.
    pub fn new(model: &'a Model, context: &'a Context, name: &str, starts: Starts) -> Result<Self> {
        let real = crate::protocol::make(name)?;
        let judge = crate::protocol::make(name)?;
        let term: Term = Box::new(move |s: &[f32], _| judge.terminates(s));
        let options = SimulatorOptions {
            max_steps: real.max_episode_steps(),
            round_states: real.integer_states(),
        };
        let sim = Simulator::new(model, context, term, options)?;
        Ok(OswmEnv {
            sim,
            real,
            starts,
            uncertain: None,
            model,
        })
    }

    /// The same environment whose rewards are penalised by, and whose episodes end at,
    /// the spread of `ensemble` (encoded by `model` over resamples of the context), and
    /// whose episodes also end outside the context's range, as `options` say.
    pub fn with_uncertainty(
        mut self,
        ensemble: &'a ContextEnsemble,
        options: UncertaintyOptions,
    ) -> Self {
        let d = self.sim.state().len();
        let ctx = self.sim.context();
        let m = options.range_margin as f32;
        let covered = if m.is_finite() {
            (0..d)
                .filter_map(|j| {
                    let (lo, hi) = ctx.state_range(j)?;
                    let sd = ctx.x_stats().std[j];
                    Some((lo - m * sd, hi + m * sd))
                })
                .collect()
        } else {
            Vec::new()
        };
        self.uncertain = Some(Uncertain {
            ensemble,
            workspace: EnsembleWorkspace::with_capacity(self.model, ensemble, 1),
            options,
            state: vec![0.0; d],
            ns: vec![0.0; d],
            ns_std: vec![0.0; d],
            r: [0.0],
            r_std: [0.0],
            covered,
        });
        self
    }
}

/// The methods of [`Env`] that a learned copy of an environment answers as the real one
/// does (name, spaces, step limit, termination rule, integer states), written once for
/// [`OswmEnv`] and `EnsembleEnv`, which both hold the real environment in `self.real`.
macro_rules! facts_of_the_real_env {
    () => {
        fn name(&self) -> &'static str {
            self.real.name()
        }
        fn observation_space(&self) -> Space {
            self.real.observation_space()
        }
        fn action_space(&self) -> Space {
            self.real.action_space()
        }
        fn max_episode_steps(&self) -> usize {
            self.real.max_episode_steps()
        }
        fn terminates(&self, observation: &[f32]) -> bool {
            self.real.terminates(observation)
        }
        fn integer_states(&self) -> bool {
            self.real.integer_states()
        }
    };
}
pub(crate) use facts_of_the_real_env;

impl Env for OswmEnv<'_> {
    facts_of_the_real_env!();
    fn reset(&mut self, rng: &mut dyn rand_core::RngCore) -> Vec<f32> {
        match self.starts {
            Starts::RealResets => {
                let s = self.real.reset(rng);
                self.sim.reset(&s).map(<[f32]>::to_vec).unwrap_or(s)
            }
            Starts::Context => match self.sim.reset_from_context(&mut &mut *rng) {
                Ok(s) => s.to_vec(),
                Err(_) => {
                    let s = self.real.reset(rng);
                    self.sim.reset(&s).map(<[f32]>::to_vec).unwrap_or(s)
                }
            },
        }
    }
    /// Allocates nothing after the first call (`oswm-lab/tests/no_alloc.rs`).
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        let simulator = |e: oswm_infer::Error| EnvError::Simulator(e.to_string());
        if let Some(u) = self.uncertain.as_mut() {
            u.state.copy_from_slice(self.sim.state());
        }
        let s = self.sim.step(action).map_err(simulator)?;
        let mut step = Step {
            observation: Observation::new(self.sim.state()).ok_or_else(too_many_dims)?,
            reward: s.reward as f64,
            terminated: s.terminated,
            truncated: s.truncated,
        };
        if let Some(u) = self.uncertain.as_mut() {
            // The ensemble runs only where its spread is used (K queries a step).
            let spread = if u.options.penalty != 0.0 || u.options.max_spread.is_finite() {
                let mut p = EnsemblePrediction {
                    next_states: &mut u.ns,
                    next_state_std: &mut u.ns_std,
                    rewards: &mut u.r,
                    reward_std: &mut u.r_std,
                };
                u.workspace
                    .predict(
                        self.model,
                        u.ensemble,
                        Queries::new(&u.state, action),
                        &mut p,
                    )
                    .map_err(simulator)?;
                p.spread(u.ensemble, 0) as f64
            } else {
                0.0
            };
            step.reward -= u.options.penalty * spread;
            let outside = u
                .covered
                .iter()
                .zip(self.sim.state())
                .any(|(&(lo, hi), v)| *v < lo || *v > hi);
            if !step.terminated && (spread > u.options.max_spread || outside) {
                match u.options.halt_penalty {
                    Some(kappa) => {
                        step.terminated = true;
                        step.reward -= kappa;
                    }
                    None => step.truncated = true,
                }
            }
        }
        Ok(step)
    }
    fn state(&self) -> Vec<f64> {
        self.sim.state().iter().map(|v| *v as f64).collect()
    }
    fn set_state(&mut self, state: &[f64], _steps: usize) -> Result<(), EnvError> {
        let s: Vec<f32> = state.iter().map(|v| *v as f32).collect();
        self.sim
            .reset(&s)
            .map(|_| ())
            .map_err(|e| EnvError::Simulator(e.to_string()))
    }
    fn observation(&self) -> Vec<f32> {
        self.sim.state().to_vec()
    }
}
