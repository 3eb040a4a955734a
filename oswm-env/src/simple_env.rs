//! The paper's SimpleEnv (its appendix): `s' = clip(s + clip(a, -10, 10), -30, 30)`,
//! `r = -|s'|`, 20 steps, `s0 ~ U(-5, 5)`.

use crate::{check_state, continuous, uniform, Env, EnvError, Space, Step};
use alloc::vec;
use alloc::vec::Vec;
use rand_core::RngCore;

/// The bound the state is clipped to: `s'` stays in `[-STATE_LIMIT, STATE_LIMIT]`.
pub const STATE_LIMIT: f64 = 30.0;
/// The bound the action is clipped to.
pub const ACTION_LIMIT: f64 = 10.0;

/// The 1-D point moved towards the origin.
#[derive(Debug, Clone, Default)]
pub struct SimpleEnv {
    state: Option<f64>,
    steps: usize,
}

impl Env for SimpleEnv {
    fn name(&self) -> &'static str {
        "SimpleEnv"
    }
    fn observation_space(&self) -> Space {
        Space::Box {
            low: vec![-STATE_LIMIT as f32],
            high: vec![STATE_LIMIT as f32],
        }
    }
    fn action_space(&self) -> Space {
        Space::Box {
            low: vec![-ACTION_LIMIT as f32],
            high: vec![ACTION_LIMIT as f32],
        }
    }
    fn max_episode_steps(&self) -> usize {
        20
    }
    fn reset(&mut self, rng: &mut dyn RngCore) -> Vec<f32> {
        self.state = Some(uniform(rng, -5.0, 5.0));
        self.steps = 0;
        self.observation()
    }
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        let a = (continuous(action, 1)?[0] as f64).clamp(-ACTION_LIMIT, ACTION_LIMIT);
        let s = self.state.ok_or(EnvError::NotReset)?;
        let next = (s + a).clamp(-STATE_LIMIT, STATE_LIMIT);
        self.state = Some(next);
        self.steps = self.steps.saturating_add(1);
        Ok(Step {
            observation: crate::inline(&self.observation()),
            reward: -next.abs(),
            terminated: false,
            truncated: self.steps >= 20,
        })
    }
    fn state(&self) -> Vec<f64> {
        self.state.map_or(Vec::new(), |s| vec![s])
    }
    fn set_state(&mut self, state: &[f64], steps: usize) -> Result<(), EnvError> {
        check_state(state, 1)?;
        self.state = Some(state[0]);
        self.steps = steps;
        Ok(())
    }
    fn observation(&self) -> Vec<f32> {
        self.state.map_or(Vec::new(), |s| vec![s as f32])
    }
    fn terminates(&self, _: &[f32]) -> bool {
        false
    }
}
