//! CartPole-v0 as gymnasium 1.x: Euler integration in f64, 200 steps. Stepped past
//! termination it goes on integrating, and its reward drops to 0 after the first
//! terminal step, as gymnasium's does (the reference's context collection relies on it).

use crate::{check_state, discrete, uniform, Env, EnvError, Space, Step};
use alloc::vec;
use alloc::vec::Vec;
use rand_core::RngCore;

const GRAVITY: f64 = 9.8;
const MASSCART: f64 = 1.0;
const MASSPOLE: f64 = 0.1;
const LENGTH: f64 = 0.5;
const FORCE_MAG: f64 = 10.0;
const TAU: f64 = 0.02;
const X_THRESHOLD: f64 = 2.4;

fn total_mass() -> f64 {
    MASSPOLE + MASSCART
}

fn polemass_length() -> f64 {
    MASSPOLE * LENGTH
}

/// `12 * 2 * pi / 360`, evaluated in gymnasium's order.
pub fn theta_threshold() -> f64 {
    12.0 * 2.0 * core::f64::consts::PI / 360.0
}

/// The cart-pole balancing task.
#[derive(Debug, Clone, Default)]
pub struct CartPole {
    state: Option<[f64; 4]>,
    steps: usize,
    /// gymnasium's `steps_beyond_terminated`: `None` until a step ends out of bounds.
    steps_beyond_terminated: Option<usize>,
}

impl CartPole {
    /// Whether a state (or observation) is past the thresholds; written as gymnasium
    /// writes it, so that a NaN does not count as out of bounds there either.
    #[allow(clippy::manual_range_contains)]
    pub fn out_of_bounds(x: f64, theta: f64) -> bool {
        x < -X_THRESHOLD
            || x > X_THRESHOLD
            || theta < -theta_threshold()
            || theta > theta_threshold()
    }
}

impl Env for CartPole {
    fn name(&self) -> &'static str {
        "CartPole-v0"
    }
    fn observation_space(&self) -> Space {
        let t = theta_threshold() as f32 * 2.0;
        let x = X_THRESHOLD as f32 * 2.0;
        Space::Box {
            low: vec![-x, f32::MIN, -t, f32::MIN],
            high: vec![x, f32::MAX, t, f32::MAX],
        }
    }
    fn action_space(&self) -> Space {
        Space::Discrete(2)
    }
    fn max_episode_steps(&self) -> usize {
        200
    }
    fn reset(&mut self, rng: &mut dyn RngCore) -> Vec<f32> {
        let s = [(); 4].map(|_| uniform(rng, -0.05, 0.05));
        self.state = Some(s);
        self.steps = 0;
        self.steps_beyond_terminated = None;
        self.observation()
    }
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        let a = discrete(action, 2)?;
        let [x, x_dot, theta, theta_dot] = self.state.ok_or(EnvError::NotReset)?;
        let force = if a == 1 { FORCE_MAG } else { -FORCE_MAG };
        let costheta = libm::cos(theta);
        let sintheta = libm::sin(theta);
        let temp = (force + polemass_length() * (theta_dot * theta_dot) * sintheta) / total_mass();
        let thetaacc = (GRAVITY * sintheta - costheta * temp)
            / (LENGTH * (4.0 / 3.0 - MASSPOLE * (costheta * costheta) / total_mass()));
        let xacc = temp - polemass_length() * thetaacc * costheta / total_mass();
        let s = [
            x + TAU * x_dot,
            x_dot + TAU * xacc,
            theta + TAU * theta_dot,
            theta_dot + TAU * thetaacc,
        ];
        self.state = Some(s);
        self.steps = self.steps.saturating_add(1);
        let terminated = Self::out_of_bounds(s[0], s[2]);
        let reward = match (terminated, self.steps_beyond_terminated) {
            (false, _) => 1.0,
            (true, None) => {
                self.steps_beyond_terminated = Some(0);
                1.0
            }
            (true, Some(k)) => {
                self.steps_beyond_terminated = Some(k + 1);
                0.0
            }
        };
        Ok(Step {
            observation: crate::inline(&self.observation()),
            reward,
            terminated,
            truncated: !terminated && self.steps >= 200,
        })
    }
    fn state(&self) -> Vec<f64> {
        self.state.map_or(Vec::new(), |s| s.to_vec())
    }
    fn set_state(&mut self, state: &[f64], steps: usize) -> Result<(), EnvError> {
        check_state(state, 4)?;
        self.state = Some([state[0], state[1], state[2], state[3]]);
        self.steps = steps;
        self.steps_beyond_terminated = None;
        Ok(())
    }
    fn observation(&self) -> Vec<f32> {
        self.state
            .map_or(Vec::new(), |s| s.iter().map(|v| *v as f32).collect())
    }
    fn terminates(&self, obs: &[f32]) -> bool {
        obs.len() == 4 && Self::out_of_bounds(obs[0] as f64, obs[2] as f64)
    }
}
