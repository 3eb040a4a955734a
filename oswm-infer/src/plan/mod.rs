//! Planning with the model: model-predictive control by the cross-entropy method (CEM;
//! a categorical CEM for discrete actions) or MPPI. Each control step samples a
//! population of action sequences over a horizon, rolls every one out in the model (one
//! batched cached query per horizon step, so a plan costs `iterations x horizon` batch
//! calls), scores them by the objective, and refits the sampling distribution to the
//! best (CEM) or to all, weighted by `exp(return / temperature)` (MPPI). The first action
//! of the final mean (or the most likely action) is returned; the rest of the plan, shifted
//! by one step, warm-starts the next call. Three of iCEM's pieces (Pinneri et al. 2020)
//! are options, off by default: the best sequences kept from one iteration (and control
//! step) to the next, a momentum on the refit, and noise correlated between plan steps;
//! on Reacher-v4 in its true dynamics they take a horizon-25 plan of population 100 from
//! -5.6 to -4.7 (`bash tools/experiments/mpc/run-reacher-planner.sh`).
//!
//! The objective is the model's predicted reward or a cost the caller supplies (a
//! control engineer usually knows the cost); the known termination function ends
//! rollouts (a terminated rollout earns nothing after it). Setup allocates; planning
//! allocates nothing.
//!
//! The planner rolls out in any [`Dynamics`]: OSWM with an encoded context
//! ([`ContextDynamics`]) or a model the caller fits on the same transitions, so OSWM and
//! its alternatives are compared in one loop.
//!
//! The module's files: the settings, the action sets and the objective here;
//! `dynamics.rs` what the planner rolls out in (OSWM with a context, a corrected model);
//! `planner.rs` the search itself.

mod dynamics;
mod planner;

pub use dynamics::{ContextDynamics, Corrected, Dynamics};
pub use planner::Planner;

use crate::error::Error;
use alloc::vec::Vec;

/// Which planner.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Cross-entropy method: refit to the elite fraction.
    Cem,
    /// Model-predictive path integral: refit to all samples, softmax-weighted.
    Mppi,
}

impl Method {
    /// The planner's name as the CLI spells it (`--planner cem|mppi`).
    pub fn name(self) -> &'static str {
        match self {
            Method::Cem => "cem",
            Method::Mppi => "mppi",
        }
    }
}

/// The planner's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanConfig {
    /// CEM or MPPI.
    pub method: Method,
    /// Steps of each imagined rollout.
    pub horizon: usize,
    /// Action sequences sampled per iteration.
    pub population: usize,
    /// Refits per control step.
    pub iterations: usize,
    /// CEM: share of the population that refits the distribution.
    pub elite_fraction: f32,
    /// MPPI: temperature of the return weights, in return units.
    pub temperature: f32,
    /// Initial standard deviation of continuous actions, as a share of the box's width.
    pub init_std: f32,
    /// Start each control step from the previous plan shifted by one step.
    pub warm_start: bool,
    /// Discount of rewards within the horizon.
    pub discount: f32,
    /// Share of the population kept from one iteration to the next: the best sequences
    /// so far join the next sample unchanged (and, shifted by one step, the next control
    /// step's first), so a good plan found once is not lost to resampling (iCEM's kept
    /// elites, Pinneri et al. 2020). 0 keeps none.
    pub keep_elites: f32,
    /// Share of the old mean and standard deviation kept on each refit (PETS's
    /// smoothing); 0 replaces them.
    pub momentum: f32,
    /// Correlation of a continuous sample's noise between consecutive horizon steps
    /// (AR(1), marginal standard deviation unchanged): smoother sequences that explore
    /// further in a long horizon (iCEM's coloured noise, in its simplest form). 0 draws
    /// each step independently.
    pub noise_correlation: f32,
}

impl PlanConfig {
    /// Every field against its range. Sizes are bounded (horizon 1,000, population
    /// 100,000, iterations 100) so that what a planner and its dynamics allocate, which
    /// grows with `horizon x population`, is checked before any of it is: call this
    /// before sizing a dynamics workspace for the population.
    pub fn validate(&self) -> Result<(), Error> {
        let c = self;
        if c.horizon == 0 || c.horizon > 1000 || c.population < 2 || c.population > 100_000 {
            return Err(Error::BadPlan(
                "horizon must lie in 1..=1000 and population in 2..=100000",
            ));
        }
        if c.iterations == 0 || c.iterations > 100 {
            return Err(Error::BadPlan("iterations must lie in 1..=100"));
        }
        let in_range = c.elite_fraction > 0.0
            && c.elite_fraction <= 1.0
            && c.temperature.is_finite()
            && c.temperature > 0.0
            && c.init_std.is_finite()
            && c.init_std > 0.0
            && (0.0..=1.0).contains(&c.discount);
        if !in_range {
            return Err(Error::BadPlan(
                "elite_fraction in (0, 1], temperature and init_std positive, discount in [0, 1]",
            ));
        }
        let shares = (0.0..1.0).contains(&c.keep_elites)
            && (0.0..1.0).contains(&c.momentum)
            && (0.0..1.0).contains(&c.noise_correlation);
        if !shares {
            return Err(Error::BadPlan(
                "keep_elites, momentum and noise_correlation must lie in [0, 1)",
            ));
        }
        Ok(())
    }
}

impl Default for PlanConfig {
    fn default() -> Self {
        PlanConfig {
            method: Method::Cem,
            horizon: 15,
            population: 100,
            iterations: 3,
            elite_fraction: 0.1,
            temperature: 1.0,
            init_std: 0.5,
            warm_start: true,
            discount: 0.99,
            keep_elites: 0.0,
            momentum: 0.0,
            noise_correlation: 0.0,
        }
    }
}

/// What a rollout step earns: the model's predicted reward, or a reward the caller
/// computes (minus the cost it knows).
pub trait Objective {
    /// Reward of the step `state --action--> next` whose predicted reward is `predicted`.
    fn reward(&mut self, state: &[f32], action: &[f32], next: &[f32], predicted: f32) -> f32;
}

/// The model's own reward (the paper's setting).
#[derive(Debug, Clone, Copy, Default)]
pub struct PredictedReward;

impl Objective for PredictedReward {
    fn reward(&mut self, _: &[f32], _: &[f32], _: &[f32], predicted: f32) -> f32 {
        predicted
    }
}

/// A world model to plan in: one batched step of `B` rows.
/// The action space a plan is made in.
#[derive(Debug, Clone, PartialEq)]
pub enum PlanActions {
    /// A box, per dimension `[low, high]`.
    Box {
        /// Lower bounds.
        low: Vec<f32>,
        /// Upper bounds.
        high: Vec<f32>,
    },
    /// `n` discrete actions.
    Discrete(usize),
}

impl PlanActions {
    /// Features of one action.
    fn dims(&self) -> usize {
        match self {
            PlanActions::Box { low, .. } => low.len(),
            PlanActions::Discrete(_) => 1,
        }
    }
}
