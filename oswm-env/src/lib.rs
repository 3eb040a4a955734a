//! The environments of the paper (docs/design.md §7) behind one gymnasium-like trait, `no_std`.
//!
//! CartPole-v0, MountainCar-v0 and Pendulum-v1 follow gymnasium 1.x to the constant and to
//! the float precision of each operation (their physics runs in f64, observations are
//! f32; Pendulum's torque terms are f32 as numpy 2 computes them); the test data under
//! `fixtures/gym/` was recorded from gymnasium itself. Reacher-v4 is gymnasium's MuJoCo
//! model ported to plain Rust: the dynamics MuJoCo derives from `reacher.xml`, its soft
//! joint limits and its Runge-Kutta integrator. GridWorld and SimpleEnv are the
//! paper's custom environments (its appendix). Each environment also exports its
//! termination function, for use inside a world model (termination is known, not learned).
#![no_std]

extern crate alloc;

mod cartpole;
mod gridworld;
mod mountain_car;
mod pendulum;
mod reacher;
mod simple_env;

pub use cartpole::CartPole;
pub use gridworld::{GridWorld, SIZE as GRID_SIZE};
pub use mountain_car::MountainCar;
pub use pendulum::Pendulum;
pub use reacher::Reacher;
pub use simple_env::{SimpleEnv, STATE_LIMIT as SIMPLE_ENV_STATE_LIMIT};

use alloc::boxed::Box;
use alloc::vec::Vec;
use core::fmt;
use rand_core::RngCore;

/// An observation or action space.
#[derive(Debug, Clone, PartialEq)]
pub enum Space {
    /// `n` actions, given as the index.
    Discrete(usize),
    /// A box of real values.
    Box {
        /// Lower bounds.
        low: Vec<f32>,
        /// Upper bounds.
        high: Vec<f32>,
    },
}

impl Space {
    /// Number of features (1 for a discrete space).
    pub fn dims(&self) -> usize {
        match self {
            Space::Discrete(_) => 1,
            Space::Box { low, .. } => low.len(),
        }
    }
}

/// Most values an [`Observation`] holds (Reacher-v4 has 10; the engine's models at most
/// 11 state dimensions by default).
pub const MAX_OBSERVATION: usize = 32;

/// An observation held inline, so that stepping needs no heap: a world model stepped
/// inside a control loop or by PPO allocates nothing per step. Reads as a `[f32]`.
#[derive(Clone, Copy, PartialEq)]
pub struct Observation {
    values: [f32; MAX_OBSERVATION],
    len: usize,
}

impl Observation {
    /// The observation `values`, or `None` past [`MAX_OBSERVATION`] values.
    pub fn new(values: &[f32]) -> Option<Self> {
        let mut o = Observation {
            values: [0.0; MAX_OBSERVATION],
            len: values.len(),
        };
        o.values.get_mut(..values.len())?.copy_from_slice(values);
        Some(o)
    }
}

impl core::ops::Deref for Observation {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        &self.values[..self.len]
    }
}

impl fmt::Debug for Observation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

/// The observation of one of this crate's environments (at most 10 values, so it always
/// fits).
pub(crate) fn inline(values: &[f32]) -> Observation {
    Observation::new(values).expect("the environments here observe at most 10 values")
}

/// What a step returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The new observation.
    pub observation: Observation,
    /// The reward (f64, as gymnasium returns it).
    pub reward: f64,
    /// The episode ended in a terminal state.
    pub terminated: bool,
    /// The episode hit its step limit.
    pub truncated: bool,
}

/// Why an environment refused an input.
#[derive(Debug, Clone, PartialEq)]
pub enum EnvError {
    /// An action of the wrong length, a discrete index out of range, or a NaN.
    BadAction,
    /// A state of the wrong length or with a NaN.
    BadState,
    /// `step` before `reset`.
    NotReset,
    /// No environment has this name.
    UnknownEnv,
    /// A learned environment failed (the message says why).
    Simulator(alloc::string::String),
}

impl fmt::Display for EnvError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            EnvError::BadAction => "invalid action for this action space",
            EnvError::BadState => "invalid internal state for this environment",
            EnvError::NotReset => "reset the environment before stepping",
            EnvError::UnknownEnv => "unknown environment (GridWorld, SimpleEnv, CartPole-v0, MountainCar-v0, Pendulum-v1, Reacher-v4)",
            EnvError::Simulator(m) => m,
        })
    }
}

impl core::error::Error for EnvError {}

/// A gymnasium-like environment with its time limit built in.
pub trait Env {
    /// The registered name.
    fn name(&self) -> &'static str;
    /// The observation space.
    fn observation_space(&self) -> Space;
    /// The action space.
    fn action_space(&self) -> Space;
    /// Steps after which an episode is truncated.
    fn max_episode_steps(&self) -> usize;
    /// Starts an episode, drawing the start state from `rng`; returns the observation.
    fn reset(&mut self, rng: &mut dyn RngCore) -> Vec<f32>;
    /// Advances one step; a discrete action is its index as the single value.
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError>;
    /// The internal state (what gymnasium keeps in `env.unwrapped.state`).
    fn state(&self) -> Vec<f64>;
    /// Sets the internal state and the number of steps already taken. The episode counts
    /// as not yet terminated (CartPole's count of steps past termination is cleared, as
    /// `tools/gym_traces.py` clears gymnasium's).
    fn set_state(&mut self, state: &[f64], steps: usize) -> Result<(), EnvError>;
    /// The observation of the current state.
    fn observation(&self) -> Vec<f32>;
    /// The known termination function: whether an observation ends the episode.
    fn terminates(&self, observation: &[f32]) -> bool;
    /// Whether states are integers (GridWorld), so a world model should round them.
    fn integer_states(&self) -> bool {
        false
    }
}

/// The environment of a name.
pub fn make(name: &str) -> Result<Box<dyn Env>, EnvError> {
    Ok(match name {
        "GridWorld" => Box::new(GridWorld::default()),
        "SimpleEnv" => Box::new(SimpleEnv::default()),
        "CartPole-v0" => Box::new(CartPole::default()),
        "MountainCar-v0" => Box::new(MountainCar::default()),
        "Pendulum-v1" => Box::new(Pendulum::default()),
        "Reacher-v4" => Box::new(Reacher::default()),
        _ => return Err(EnvError::UnknownEnv),
    })
}

/// Names [`make`] knows.
pub const NAMES: [&str; 6] = [
    "GridWorld",
    "SimpleEnv",
    "CartPole-v0",
    "MountainCar-v0",
    "Pendulum-v1",
    "Reacher-v4",
];

/// Uniform f64 in [lo, hi) from 53 random bits.
pub(crate) fn uniform(rng: &mut dyn RngCore, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * ((rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64))
}

/// Checks a state's length and finiteness.
pub(crate) fn check_state(state: &[f64], dims: usize) -> Result<(), EnvError> {
    if state.len() != dims || state.iter().any(|v| !v.is_finite()) {
        return Err(EnvError::BadState);
    }
    Ok(())
}

/// Reads a discrete action index in `0..n`.
pub(crate) fn discrete(action: &[f32], n: usize) -> Result<usize, EnvError> {
    match action {
        [a] if *a >= 0.0 && (*a as usize) < n && libm::floorf(*a) == *a => Ok(*a as usize),
        _ => Err(EnvError::BadAction),
    }
}

/// Reads a continuous action of `dims` finite values.
pub(crate) fn continuous(action: &[f32], dims: usize) -> Result<&[f32], EnvError> {
    if action.len() != dims || action.iter().any(|v| !v.is_finite()) {
        return Err(EnvError::BadAction);
    }
    Ok(action)
}

/// Repeats every action `k` times (summing the rewards, stopping at the episode's end):
/// the paper trains MountainCar with an action repeat of 5.
pub struct ActionRepeat<E: Env> {
    /// The wrapped environment.
    pub inner: E,
    /// Repeats per action.
    pub k: usize,
}

impl<E: Env> Env for ActionRepeat<E> {
    fn name(&self) -> &'static str {
        self.inner.name()
    }
    fn observation_space(&self) -> Space {
        self.inner.observation_space()
    }
    fn action_space(&self) -> Space {
        self.inner.action_space()
    }
    fn max_episode_steps(&self) -> usize {
        self.inner.max_episode_steps().div_ceil(self.k.max(1))
    }
    fn reset(&mut self, rng: &mut dyn RngCore) -> Vec<f32> {
        self.inner.reset(rng)
    }
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        let mut total = 0.0;
        let mut last = None;
        for _ in 0..self.k.max(1) {
            let s = self.inner.step(action)?;
            total += s.reward;
            let done = s.terminated || s.truncated;
            last = Some(s);
            if done {
                break;
            }
        }
        let mut s = last.ok_or(EnvError::NotReset)?;
        s.reward = total;
        Ok(s)
    }
    fn state(&self) -> Vec<f64> {
        self.inner.state()
    }
    fn set_state(&mut self, state: &[f64], steps: usize) -> Result<(), EnvError> {
        self.inner.set_state(state, steps)
    }
    fn observation(&self) -> Vec<f32> {
        self.inner.observation()
    }
    fn terminates(&self, observation: &[f32]) -> bool {
        self.inner.terminates(observation)
    }
    fn integer_states(&self) -> bool {
        self.inner.integer_states()
    }
}

impl<E: Env + ?Sized> Env for Box<E> {
    fn name(&self) -> &'static str {
        (**self).name()
    }
    fn observation_space(&self) -> Space {
        (**self).observation_space()
    }
    fn action_space(&self) -> Space {
        (**self).action_space()
    }
    fn max_episode_steps(&self) -> usize {
        (**self).max_episode_steps()
    }
    fn reset(&mut self, rng: &mut dyn RngCore) -> Vec<f32> {
        (**self).reset(rng)
    }
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        (**self).step(action)
    }
    fn state(&self) -> Vec<f64> {
        (**self).state()
    }
    fn set_state(&mut self, state: &[f64], steps: usize) -> Result<(), EnvError> {
        (**self).set_state(state, steps)
    }
    fn observation(&self) -> Vec<f32> {
        (**self).observation()
    }
    fn terminates(&self, observation: &[f32]) -> bool {
        (**self).terminates(observation)
    }
    fn integer_states(&self) -> bool {
        (**self).integer_states()
    }
}
