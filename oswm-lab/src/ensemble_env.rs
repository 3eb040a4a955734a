//! The world model a practitioner would fit instead of using OSWM: the MLP ensemble of
//! [`crate::baselines`] (five MLPs predicting `s' - s` and the reward, as PETS and MBPO
//! do), fitted on the same context, behind the same environment trait as OSWM, so PPO
//! trains inside it under the same protocol (`oswm solve --world-model mlp-ensemble`).
//! Episodes start at real resets, end by the real environment's termination rule or its
//! step limit, and integer-state environments round the predicted state, as the
//! simulator does for OSWM.

use crate::baselines::Ensemble;
use crate::Result;
use oswm_env::{Env, EnvError, Observation, Space, Step};

/// An MLP ensemble as an environment.
pub struct EnsembleEnv {
    ensemble: Ensemble,
    real: Box<dyn Env>,
    /// `[d_s]` the current state; empty before the first reset.
    state: Vec<f32>,
    steps: usize,
}

impl EnsembleEnv {
    /// A learned copy of the environment called `name`.
    pub fn new(ensemble: Ensemble, name: &str) -> Result<Self> {
        let real = crate::protocol::make(name)?;
        Ok(EnsembleEnv {
            ensemble,
            real,
            state: Vec::new(),
            steps: 0,
        })
    }
}

impl Env for EnsembleEnv {
    crate::world_model::facts_of_the_real_env!();
    fn reset(&mut self, rng: &mut dyn rand_core::RngCore) -> Vec<f32> {
        self.state = self.real.reset(rng);
        self.steps = 0;
        self.state.clone()
    }
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        if self.state.is_empty() {
            return Err(EnvError::NotReset);
        }
        let dims = match self.real.action_space() {
            Space::Discrete(_) => 1,
            Space::Box { low, .. } => low.len(),
        };
        if action.len() != dims || action.iter().any(|v| !v.is_finite()) {
            return Err(EnvError::BadAction);
        }
        let out = self.ensemble.predict(&self.state, action);
        let d = self.state.len();
        let mut next = out[..d].to_vec();
        if self.real.integer_states() {
            next.iter_mut().for_each(|v| *v = v.round());
        }
        let reward = out[d];
        if !(reward.is_finite() && next.iter().all(|v| v.is_finite())) {
            return Err(EnvError::Simulator(
                "the MLP ensemble predicted a NaN or infinite value".into(),
            ));
        }
        self.state = next;
        self.steps = self.steps.saturating_add(1);
        Ok(Step {
            observation: Observation::new(&self.state)
                .ok_or_else(crate::world_model::too_many_dims)?,
            reward: reward as f64,
            terminated: self.real.terminates(&self.state),
            truncated: self.steps >= self.real.max_episode_steps(),
        })
    }
    fn state(&self) -> Vec<f64> {
        self.state.iter().map(|v| *v as f64).collect()
    }
    fn set_state(&mut self, state: &[f64], steps: usize) -> Result<(), EnvError> {
        if state.len() != self.real.observation_space().dims()
            || state.iter().any(|v| !v.is_finite())
        {
            return Err(EnvError::BadState);
        }
        self.state = state.iter().map(|v| *v as f32).collect();
        self.steps = steps;
        Ok(())
    }
    fn observation(&self) -> Vec<f32> {
        self.state.clone()
    }
}
