//! MountainCar-v0 as gymnasium 1.x: f64 physics, 200 steps.

use crate::{check_state, discrete, uniform, Env, EnvError, Space, Step};
use alloc::vec;
use alloc::vec::Vec;
use rand_core::RngCore;

const MIN_POSITION: f64 = -1.2;
const MAX_POSITION: f64 = 0.6;
const MAX_SPEED: f64 = 0.07;
const GOAL_POSITION: f64 = 0.5;
const GOAL_VELOCITY: f64 = 0.0;
const FORCE: f64 = 0.001;
const GRAVITY: f64 = 0.0025;

/// The under-powered car in a valley.
#[derive(Debug, Clone, Default)]
pub struct MountainCar {
    state: Option<[f64; 2]>,
    steps: usize,
}

impl MountainCar {
    /// The goal condition.
    pub fn at_goal(position: f64, velocity: f64) -> bool {
        position >= GOAL_POSITION && velocity >= GOAL_VELOCITY
    }
}

impl Env for MountainCar {
    fn name(&self) -> &'static str {
        "MountainCar-v0"
    }
    fn observation_space(&self) -> Space {
        Space::Box {
            low: vec![MIN_POSITION as f32, -MAX_SPEED as f32],
            high: vec![MAX_POSITION as f32, MAX_SPEED as f32],
        }
    }
    fn action_space(&self) -> Space {
        Space::Discrete(3)
    }
    fn max_episode_steps(&self) -> usize {
        200
    }
    fn reset(&mut self, rng: &mut dyn RngCore) -> Vec<f32> {
        self.state = Some([uniform(rng, -0.6, -0.4), 0.0]);
        self.steps = 0;
        self.observation()
    }
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        let a = discrete(action, 3)?;
        let [mut position, mut velocity] = self.state.ok_or(EnvError::NotReset)?;
        velocity += (a as f64 - 1.0) * FORCE + libm::cos(3.0 * position) * (-GRAVITY);
        velocity = velocity.clamp(-MAX_SPEED, MAX_SPEED);
        position += velocity;
        position = position.clamp(MIN_POSITION, MAX_POSITION);
        if position == MIN_POSITION && velocity < 0.0 {
            velocity = 0.0;
        }
        self.state = Some([position, velocity]);
        self.steps = self.steps.saturating_add(1);
        let terminated = Self::at_goal(position, velocity);
        Ok(Step {
            observation: crate::inline(&self.observation()),
            reward: -1.0,
            terminated,
            truncated: !terminated && self.steps >= 200,
        })
    }
    fn state(&self) -> Vec<f64> {
        self.state.map_or(Vec::new(), |s| s.to_vec())
    }
    fn set_state(&mut self, state: &[f64], steps: usize) -> Result<(), EnvError> {
        check_state(state, 2)?;
        self.state = Some([state[0], state[1]]);
        self.steps = steps;
        Ok(())
    }
    fn observation(&self) -> Vec<f32> {
        self.state
            .map_or(Vec::new(), |s| s.iter().map(|v| *v as f32).collect())
    }
    fn terminates(&self, obs: &[f32]) -> bool {
        obs.len() == 2 && Self::at_goal(obs[0] as f64, obs[1] as f64)
    }
}
