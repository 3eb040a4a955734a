//! The environment itself as a world model ([`Dynamics`]): each rollout step sets the
//! simulator to the state its observation gives and steps it once. Planning in it
//! measures the planner's own ceiling on the very episodes a world model is planned on,
//! so what a model loses below it is the model's (`oswm plan --world-model true`).

use crate::Result;
use oswm_infer::plan::Dynamics;
use oswm_infer::{ActionSpace, Error};
use oswm_infer::{Predictions, Queries};

/// The simulator's state from one of its observations: each environment's observation
/// is its state except Pendulum-v1's `(cos θ, sin θ, θ')` and Reacher-v4's
/// `(cos q, sin q, target, q', fingertip - target)`, whose angles come back by `atan2`.
type StateOf = fn(&[f32]) -> Vec<f64>;

/// One environment, stepped from any observed state.
pub struct TrueDynamics {
    /// The simulator rollouts run in.
    env: Box<dyn oswm_env::Env>,
    /// Observation features.
    dims: usize,
    space: ActionSpace,
    state_of: StateOf,
}

/// Observations that are the state itself.
fn as_state(obs: &[f32]) -> Vec<f64> {
    obs.iter().map(|v| *v as f64).collect()
}

/// Pendulum-v1: `(θ, θ')`.
fn pendulum_state(obs: &[f32]) -> Vec<f64> {
    vec![(obs[1] as f64).atan2(obs[0] as f64), obs[2] as f64]
}

/// Reacher-v4: MuJoCo's `qpos` (two joint angles, the target's x and y) then `qvel` (two
/// joint velocities; the target's slide joints never move).
fn reacher_state(obs: &[f32]) -> Vec<f64> {
    let f = |i: usize| obs[i] as f64;
    vec![
        f(2).atan2(f(0)),
        f(3).atan2(f(1)),
        f(4),
        f(5),
        f(6),
        f(7),
        0.0,
        0.0,
    ]
}

impl TrueDynamics {
    /// The dynamics of `env` under its protocol (as `oswm plan` steps it).
    pub fn new(env: &str) -> Result<Self> {
        let sim = crate::protocol::make(env)?;
        let state_of: StateOf = match env {
            "Pendulum-v1" => pendulum_state,
            "Reacher-v4" => reacher_state,
            _ => as_state,
        };
        let dims = sim.observation_space().dims();
        let space = crate::world_model::engine_action_space(&sim.action_space());
        Ok(TrueDynamics {
            env: sim,
            dims,
            space,
            state_of,
        })
    }
}

impl Dynamics for TrueDynamics {
    fn state_dims(&self) -> usize {
        self.dims
    }
    fn action_space(&self) -> ActionSpace {
        self.space
    }
    fn step_batch(
        &mut self,
        Queries { states, actions }: Queries<'_>,
        Predictions {
            next_states: next,
            rewards,
        }: Predictions<'_>,
    ) -> core::result::Result<(), Error> {
        let (d, da) = (self.dims, self.space.dims());
        let bad = || Error::BadPlan("the true dynamics cannot step this state or action");
        for i in 0..rewards.len() {
            let state = (self.state_of)(&states[d * i..d * (i + 1)]);
            // A rollout that left the simulator's states (GridWorld off its grid) earns
            // nothing: NaN ends it in the planner.
            if self.env.set_state(&state, 0).is_err() {
                next[d * i..d * (i + 1)].fill(f32::NAN);
                rewards[i] = f32::NAN;
                continue;
            }
            let step = self
                .env
                .step(&actions[da * i..da * (i + 1)])
                .map_err(|_| bad())?;
            next[d * i..d * (i + 1)].copy_from_slice(&step.observation);
            rewards[i] = step.reward as f32;
        }
        Ok(())
    }
}
