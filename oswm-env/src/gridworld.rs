//! The paper's GridWorld (its appendix): an 8x8 grid, position (x, y), four moves. The
//! outer ring is terminal with -10; the goal cells x = 6, y = 1..6 are terminal with +10;
//! every step also pays `-1 + 0.01 x` for the new position; start at x = 1, y ~ U{1..6};
//! truncated after 25 steps. The optimal return is 5.2 (five moves right).

use crate::{check_state, discrete, Env, EnvError, Space, Step};
use alloc::vec;
use alloc::vec::Vec;
use rand_core::RngCore;

/// Grid side.
pub const SIZE: i64 = 8;

/// The grid world.
#[derive(Debug, Clone, Default)]
pub struct GridWorld {
    state: Option<[i64; 2]>,
    steps: usize,
}

impl GridWorld {
    /// Whether a cell is on the outer ring.
    pub fn on_ring(x: i64, y: i64) -> bool {
        x <= 0 || y <= 0 || x >= SIZE - 1 || y >= SIZE - 1
    }

    /// Whether a cell is a goal.
    pub fn at_goal(x: i64, y: i64) -> bool {
        x == SIZE - 2 && (1..=SIZE - 2).contains(&y)
    }
}

impl Env for GridWorld {
    fn name(&self) -> &'static str {
        "GridWorld"
    }
    fn observation_space(&self) -> Space {
        Space::Box {
            low: vec![0.0, 0.0],
            high: vec![(SIZE - 1) as f32; 2],
        }
    }
    fn action_space(&self) -> Space {
        Space::Discrete(4)
    }
    fn max_episode_steps(&self) -> usize {
        25
    }
    fn reset(&mut self, rng: &mut dyn RngCore) -> Vec<f32> {
        let y = 1 + ((rng.next_u64() as u128 * 6) >> 64) as i64;
        self.state = Some([1, y]);
        self.steps = 0;
        self.observation()
    }
    /// Actions: 0 up (y + 1), 1 down (y - 1), 2 left (x - 1), 3 right (x + 1).
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        let a = discrete(action, 4)?;
        let [mut x, mut y] = self.state.ok_or(EnvError::NotReset)?;
        match a {
            0 => y += 1,
            1 => y -= 1,
            2 => x -= 1,
            _ => x += 1,
        }
        x = x.clamp(0, SIZE - 1);
        y = y.clamp(0, SIZE - 1);
        self.state = Some([x, y]);
        self.steps = self.steps.saturating_add(1);
        let mut reward = -1.0 + 0.01 * x as f64;
        let terminated = if Self::on_ring(x, y) {
            reward -= 10.0;
            true
        } else if Self::at_goal(x, y) {
            reward += 10.0;
            true
        } else {
            false
        };
        Ok(Step {
            observation: crate::inline(&self.observation()),
            reward,
            terminated,
            truncated: !terminated && self.steps >= 25,
        })
    }
    fn state(&self) -> Vec<f64> {
        self.state
            .map_or(Vec::new(), |s| s.iter().map(|v| *v as f64).collect())
    }
    fn set_state(&mut self, state: &[f64], steps: usize) -> Result<(), EnvError> {
        check_state(state, 2)?;
        if state
            .iter()
            .any(|v| libm::floor(*v) != *v || *v < 0.0 || *v > (SIZE - 1) as f64)
        {
            return Err(EnvError::BadState);
        }
        self.state = Some([state[0] as i64, state[1] as i64]);
        self.steps = steps;
        Ok(())
    }
    fn observation(&self) -> Vec<f32> {
        self.state
            .map_or(Vec::new(), |s| s.iter().map(|v| *v as f32).collect())
    }
    fn terminates(&self, obs: &[f32]) -> bool {
        if obs.len() != 2 {
            return false;
        }
        let (x, y) = (libm::roundf(obs[0]) as i64, libm::roundf(obs[1]) as i64);
        Self::on_ring(x, y) || Self::at_goal(x, y)
    }
    fn integer_states(&self) -> bool {
        true
    }
}
