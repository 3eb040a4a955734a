//! What the planner rolls out in: any [`Dynamics`], OSWM with an encoded context
//! ([`ContextDynamics`]), and any of them corrected by its error on the last real
//! transition ([`Corrected`]).

use crate::context::{ActionSpace, Context};
use crate::error::Error;
use crate::model::Model;
use crate::query::{Predictions, Queries, Workspace};
use alloc::vec::Vec;

pub trait Dynamics {
    /// State features.
    fn state_dims(&self) -> usize;
    /// The action space it was built for.
    fn action_space(&self) -> ActionSpace;
    /// The next states and rewards of a batch of states under its actions. Each row's
    /// answer must depend on that row alone, not on the batch around it: the planner asks
    /// only for the distinct rows of a step and shares each answer among the sequences
    /// that asked it.
    fn step_batch(&mut self, queries: Queries<'_>, out: Predictions<'_>) -> Result<(), Error>;

    /// A real transition the controller has just seen, `state --action--> next` earning
    /// `reward`: a model that learns from the controller's own experience (a growing
    /// context, PETS's loop with an in-context model) takes it in here. The default
    /// ignores it.
    fn observe(
        &mut self,
        state: &[f32],
        action: &[f32],
        next: &[f32],
        reward: f32,
    ) -> Result<(), Error> {
        let _ = (state, action, next, reward);
        Ok(())
    }
}

/// A world model corrected by its error on the last real transition (offset-free MPC's
/// disturbance estimate): every predicted step is shifted by `gain` times what the model
/// got wrong on the transition just observed, on the assumption that its error persists
/// from one step to the next. Along a real trajectory a model's error is mostly such a
/// bias (on Reacher-v4 fine-tuned OSWM overestimates the elbow's speed by 5 to 20 %
/// for 25 steps on end, `examples/reacher_mpc_trace.rs`); where it is not (a joint
/// limit hit), the offset is wrong for one control step and the next transition resets
/// it. Setup allocates; stepping and observing allocate nothing.
pub struct Corrected<D> {
    inner: D,
    gain: f32,
    /// `[d_s]` added to every predicted next state, then the reward's.
    offset: Vec<f32>,
    reward_offset: f32,
    /// `[d_s]` the model's prediction of the observed transition.
    predicted: Vec<f32>,
}

impl<D: Dynamics> Corrected<D> {
    /// `inner` corrected with `gain` in [0, 1] (0: never corrected, the inner model).
    pub fn new(inner: D, gain: f32) -> Result<Self, Error> {
        if !(0.0..=1.0).contains(&gain) {
            return Err(Error::BadPlan("the correction gain must lie in [0, 1]"));
        }
        let ds = inner.state_dims();
        Ok(Corrected {
            inner,
            gain,
            offset: alloc::vec![0.0; ds],
            reward_offset: 0.0,
            predicted: alloc::vec![0.0; ds],
        })
    }

    /// Forgets the offset (call at the start of an episode).
    pub fn reset(&mut self) {
        self.offset.iter_mut().for_each(|v| *v = 0.0);
        self.reward_offset = 0.0;
    }

    /// The current offset of the next state, `[d_s]`.
    pub fn offset(&self) -> &[f32] {
        &self.offset
    }
}

impl<D: Dynamics> Dynamics for Corrected<D> {
    fn state_dims(&self) -> usize {
        self.inner.state_dims()
    }

    fn action_space(&self) -> ActionSpace {
        self.inner.action_space()
    }

    fn step_batch(&mut self, queries: Queries<'_>, mut out: Predictions<'_>) -> Result<(), Error> {
        self.inner.step_batch(queries, out.reborrow())?;
        let Predictions {
            next_states: next,
            rewards,
        } = out;
        if self.gain != 0.0 {
            let ds = self.offset.len();
            for row in next.chunks_exact_mut(ds) {
                row.iter_mut().zip(&self.offset).for_each(|(v, o)| *v += o);
            }
            rewards.iter_mut().for_each(|r| *r += self.reward_offset);
        }
        Ok(())
    }

    /// Sets the offset from a real transition `state --action--> next` earning `reward`.
    fn observe(
        &mut self,
        state: &[f32],
        action: &[f32],
        next: &[f32],
        reward: f32,
    ) -> Result<(), Error> {
        let ds = self.offset.len();
        crate::context::check_state("state", 0, ds, state)?;
        crate::context::check_state("next state", 0, ds, next)?;
        self.inner.observe(state, action, next, reward)?;
        if self.gain == 0.0 {
            return Ok(());
        }
        let mut r = [0.0f32];
        let predicted = Predictions::new(&mut self.predicted, &mut r);
        self.inner
            .step_batch(Queries::new(state, action), predicted)?;
        let finite = self.predicted.iter().chain(next).all(|v| v.is_finite());
        for ((o, real), predicted) in self.offset.iter_mut().zip(next).zip(&self.predicted) {
            *o = if finite {
                self.gain * (real - predicted)
            } else {
                0.0
            };
        }
        self.reward_offset = if (reward - r[0]).is_finite() {
            self.gain * (reward - r[0])
        } else {
            0.0
        };
        Ok(())
    }
}

/// OSWM as [`Dynamics`]: the model, an encoded context and a query workspace.
pub struct ContextDynamics<'a> {
    model: &'a Model,
    ctx: &'a Context,
    workspace: Workspace,
}

impl<'a> ContextDynamics<'a> {
    /// `ctx` (encoded by `model`) with a workspace for batches of up to `batch` rows (the
    /// planner's population), so stepping allocates nothing.
    pub fn new(model: &'a Model, ctx: &'a Context, batch: usize) -> Result<Self, Error> {
        ctx.check_model(model)?;
        Ok(ContextDynamics {
            model,
            ctx,
            workspace: Workspace::with_capacity(model, ctx, batch),
        })
    }
}

impl Dynamics for ContextDynamics<'_> {
    fn state_dims(&self) -> usize {
        self.ctx.state_dims()
    }

    fn action_space(&self) -> ActionSpace {
        self.ctx.action_space()
    }

    fn step_batch(&mut self, queries: Queries<'_>, out: Predictions<'_>) -> Result<(), Error> {
        self.workspace.predict(self.model, self.ctx, queries, out)
    }
}
