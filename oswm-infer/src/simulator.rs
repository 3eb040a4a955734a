//! OSWM as a simulator: reset to a start state, then step with actions; termination is
//! known, not learned (docs/design.md §6), so the caller supplies it.

use crate::context::{check_state, Context};
use crate::error::Error;
use crate::model::Model;
use crate::query::Workspace;
use crate::{Predictions, Queries};
use alloc::vec::Vec;
use rand_core::RngCore;

/// Decides whether an episode has terminated, from the new state and the number of steps
/// taken so far (1 after the first step).
pub trait Termination {
    /// True when `state`, reached after `steps` steps, ends the episode.
    fn terminated(&mut self, state: &[f32], steps: usize) -> bool;
}

impl<F: FnMut(&[f32], usize) -> bool> Termination for F {
    fn terminated(&mut self, state: &[f32], steps: usize) -> bool {
        self(state, steps)
    }
}

/// A termination function for environments that never terminate (Pendulum, SimpleEnv...).
#[derive(Debug, Clone, Copy, Default)]
pub struct NeverTerminates;

impl Termination for NeverTerminates {
    fn terminated(&mut self, _: &[f32], _: usize) -> bool {
        false
    }
}

/// How the simulator ends episodes and post-processes states.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimulatorOptions {
    /// Steps after which an episode is truncated.
    pub max_steps: usize,
    /// Round predicted states to integers (integer-state environments such as GridWorld).
    pub round_states: bool,
}

/// What one step returns besides the new state ([`Simulator::state`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// Predicted reward.
    pub reward: f32,
    /// The termination function fired on the new state.
    pub terminated: bool,
    /// The step limit was reached.
    pub truncated: bool,
}

/// A learned environment: a model, an encoded context, a termination function.
/// Stepping allocates nothing.
pub struct Simulator<'a, T: Termination> {
    model: &'a Model,
    context: &'a Context,
    workspace: Workspace,
    termination: T,
    options: SimulatorOptions,
    state: Vec<f32>,
    next: Vec<f32>,
    steps: usize,
    live: bool,
}

impl<'a, T: Termination> Simulator<'a, T> {
    /// A simulator over `context`; it must be [`reset`](Self::reset) before stepping.
    pub fn new(
        model: &'a Model,
        context: &'a Context,
        termination: T,
        options: SimulatorOptions,
    ) -> Result<Self, Error> {
        context.check_model(model)?;
        let d = context.state_dims();
        Ok(Simulator {
            model,
            context,
            workspace: Workspace::with_capacity(model, context, 1),
            termination,
            options,
            state: alloc::vec![0.0; d],
            next: alloc::vec![0.0; d],
            steps: 0,
            live: false,
        })
    }

    /// Starts an episode at `initial` (for instance a reset of the real environment).
    pub fn reset(&mut self, initial: &[f32]) -> Result<&[f32], Error> {
        check_state("initial state", 0, self.context.state_dims(), initial)?;
        self.state.copy_from_slice(initial);
        self.steps = 0;
        self.live = true;
        Ok(&self.state)
    }

    /// Starts an episode at a uniformly drawn episode start of the context, so that the
    /// simulator runs without the real environment.
    pub fn reset_from_context(&mut self, rng: &mut impl RngCore) -> Result<&[f32], Error> {
        let n = self.context.episode_start_count();
        if n == 0 {
            return Err(Error::NoEpisodeStarts);
        }
        // Lemire's multiply-shift: an unbiased enough index for n << 2^64.
        let i = ((rng.next_u64() as u128 * n as u128) >> 64) as usize;
        self.state.copy_from_slice(self.context.episode_start(i));
        self.steps = 0;
        self.live = true;
        Ok(&self.state)
    }

    /// The current state.
    pub fn state(&self) -> &[f32] {
        &self.state
    }

    /// The encoded context the simulator steps against.
    pub fn context(&self) -> &'a Context {
        self.context
    }

    /// Steps taken in this episode.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Advances one step with `action` (raw units; a discrete action is its index).
    pub fn step(&mut self, action: &[f32]) -> Result<Step, Error> {
        if !self.live {
            return Err(Error::NotReset);
        }
        let mut reward = [0.0f32];
        self.workspace.predict(
            self.model,
            self.context,
            Queries::new(&self.state, action),
            Predictions::new(&mut self.next, &mut reward),
        )?;
        if self.options.round_states {
            self.next.iter_mut().for_each(|v| *v = libm::roundf(*v));
        }
        core::mem::swap(&mut self.state, &mut self.next);
        self.steps += 1;
        let terminated = self.termination.terminated(&self.state, self.steps);
        let truncated = !terminated && self.steps >= self.options.max_steps;
        self.live = !(terminated || truncated);
        Ok(Step {
            reward: reward[0],
            terminated,
            truncated,
        })
    }
}
