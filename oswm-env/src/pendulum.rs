//! Pendulum-v1 as gymnasium 1.x with numpy 2: the angle and its velocity in f64, the
//! torque terms in f32 (numpy 2 keeps `python float * float32` in float32), 200 steps.

use crate::{check_state, continuous, uniform, Env, EnvError, Space, Step};
use alloc::vec;
use alloc::vec::Vec;
use core::f64::consts::PI;
use rand_core::RngCore;

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f32 = 2.0;
const DT: f64 = 0.05;
const G: f64 = 10.0;
const M: f64 = 1.0;
const L: f64 = 1.0;

/// `((x + pi) mod 2 pi) - pi` with numpy's floor-mod.
pub fn angle_normalize(x: f64) -> f64 {
    let y = 2.0 * PI;
    let mut r = (x + PI) % y;
    if r != 0.0 && r < 0.0 {
        r += y;
    }
    r - PI
}

/// The inverted pendulum swing-up.
#[derive(Debug, Clone, Default)]
pub struct Pendulum {
    state: Option<[f64; 2]>,
    steps: usize,
}

impl Env for Pendulum {
    fn name(&self) -> &'static str {
        "Pendulum-v1"
    }
    fn observation_space(&self) -> Space {
        Space::Box {
            low: vec![-1.0, -1.0, -MAX_SPEED as f32],
            high: vec![1.0, 1.0, MAX_SPEED as f32],
        }
    }
    fn action_space(&self) -> Space {
        Space::Box {
            low: vec![-MAX_TORQUE],
            high: vec![MAX_TORQUE],
        }
    }
    fn max_episode_steps(&self) -> usize {
        200
    }
    fn reset(&mut self, rng: &mut dyn RngCore) -> Vec<f32> {
        self.state = Some([uniform(rng, -PI, PI), uniform(rng, -1.0, 1.0)]);
        self.steps = 0;
        self.observation()
    }
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        let a = continuous(action, 1)?;
        let [th, thdot] = self.state.ok_or(EnvError::NotReset)?;
        let u: f32 = a[0].clamp(-MAX_TORQUE, MAX_TORQUE);
        let n = angle_normalize(th);
        let costs = n * n + 0.1 * (thdot * thdot) + (0.001f32 * (u * u)) as f64;
        let torque = ((3.0 / (M * L * L)) as f32 * u) as f64;
        let newthdot = (thdot + (3.0 * G / (2.0 * L) * libm::sin(th) + torque) * DT)
            .clamp(-MAX_SPEED, MAX_SPEED);
        let newth = th + newthdot * DT;
        self.state = Some([newth, newthdot]);
        self.steps = self.steps.saturating_add(1);
        Ok(Step {
            observation: crate::inline(&self.observation()),
            reward: -costs,
            terminated: false,
            truncated: self.steps >= 200,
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
        self.state.map_or(Vec::new(), |[th, thdot]| {
            vec![libm::cos(th) as f32, libm::sin(th) as f32, thdot as f32]
        })
    }
    fn terminates(&self, _: &[f32]) -> bool {
        false
    }
}
