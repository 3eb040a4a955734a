//! Uncertainty without retraining: a context ensemble. One model encodes K resamples of
//! the same transitions (bootstrap draws or a disjoint split); every query runs against
//! each member and returns, per output, the members' mean and standard deviation. Where
//! the transitions say little about a query, the members disagree.
//!
//! Setup allocates (K encodings); [`EnsembleWorkspace::predict`] allocates nothing once
//! its workspace has seen the batch size.

use crate::baseline::BaselineMode;
use crate::context::{Context, Transitions};
use crate::error::Error;
use crate::model::Model;
use crate::query::{Predictions, Queries, Workspace};
use crate::FeatureStats;
use alloc::vec::Vec;
use rand_core::RngCore;

/// How the members' transitions are drawn from the whole set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resample {
    /// Each member draws n transitions with replacement (the bootstrap).
    Bootstrap,
    /// The transitions, shuffled, are dealt into K disjoint parts of about n / K.
    DisjointSplit,
}

/// K encoded contexts over resamples of one set of transitions.
#[derive(Debug, Clone)]
pub struct ContextEnsemble {
    members: Vec<Context>,
    state_dims: usize,
    /// Per next-state dim, then the reward: the whole set's std of that output (1 where
    /// it is constant), the unit [`EnsemblePrediction::spread`] is measured in.
    scale: Vec<f32>,
}

/// An index in `0..n` from `rng` (Lemire's multiply-shift).
fn below(rng: &mut impl RngCore, n: usize) -> usize {
    ((rng.next_u64() as u128 * n as u128) >> 64) as usize
}

impl ContextEnsemble {
    /// Encodes `k` members (at least 1) over resamples of `transitions`, drawn from `rng`.
    pub fn encode(
        model: &Model,
        transitions: &Transitions,
        k: usize,
        resample: Resample,
        rng: &mut impl RngCore,
    ) -> Result<Self, Error> {
        Self::encode_with(
            model,
            transitions,
            (k, resample, model.config.baseline),
            rng,
        )
    }

    /// [`ContextEnsemble::encode`] with `k` members drawn by `resample`, every member
    /// encoded with the baseline `mode` in place of the model's.
    pub fn encode_with(
        model: &Model,
        transitions: &Transitions,
        (k, resample, mode): (usize, Resample, BaselineMode),
        rng: &mut impl RngCore,
    ) -> Result<Self, Error> {
        let n = transitions.len();
        if k == 0 || k > 64 {
            return Err(Error::EnsembleSize(k));
        }
        let mut order: Vec<usize> = (0..n).collect();
        if resample == Resample::DisjointSplit {
            for i in (1..n).rev() {
                order.swap(i, below(rng, i + 1));
            }
        }
        // One basis for every member: `auto` is decided once, on the whole set, so the
        // members differ by their transitions alone (and it costs its folds once).
        let bases = match mode.fixed() {
            Some(b) => alloc::vec![b; transitions.state_dims() + 1],
            None => Context::choose_bases(model, transitions)?,
        };
        let mut members = Vec::with_capacity(k);
        for m in 0..k {
            let rows: Vec<usize> = match resample {
                Resample::Bootstrap => (0..n).map(|_| below(rng, n)).collect(),
                Resample::DisjointSplit => order[m * n / k..(m + 1) * n / k].to_vec(),
            };
            let mut sub = Transitions::new(transitions.state_dims(), transitions.action_space())?;
            for (j, &i) in rows.iter().enumerate() {
                let start = j == 0 || transitions.episode_starts().contains(&i);
                sub.push(
                    transitions.state(i),
                    transitions.action(i),
                    transitions.next_state(i),
                    transitions.reward(i),
                    start,
                )?;
            }
            members.push(Context::encode_bases(model, &sub, &bases)?);
        }
        let ds = transitions.state_dims();
        let mut out = Vec::with_capacity(n * (ds + 1));
        for i in 0..n {
            out.extend_from_slice(transitions.next_state(i));
            out.push(transitions.reward(i));
        }
        let stats = FeatureStats::from_rows(&out, n, ds + 1);
        let scale = stats
            .std
            .iter()
            .map(|s| if *s > 0.0 { *s } else { 1.0 })
            .collect();
        Ok(ContextEnsemble {
            members,
            state_dims: ds,
            scale,
        })
    }

    /// The members.
    pub fn members(&self) -> &[Context] {
        &self.members
    }

    /// Bytes of all members' key/value caches.
    pub fn cache_bytes(&self) -> usize {
        self.members.iter().map(Context::cache_bytes).sum()
    }

    /// The std of each output over the whole set (next-state dims, then the reward).
    pub fn scale(&self) -> &[f32] {
        &self.scale
    }
}

/// Where [`EnsembleWorkspace::predict`] writes, for `b` queries: means and standard
/// deviations across members, raw units.
pub struct EnsemblePrediction<'a> {
    /// `[b, d_s]` mean next states.
    pub next_states: &'a mut [f32],
    /// `[b, d_s]` their standard deviations (sample std over members; 0 for one member).
    pub next_state_std: &'a mut [f32],
    /// `[b]` mean rewards.
    pub rewards: &'a mut [f32],
    /// `[b]` their standard deviations.
    pub reward_std: &'a mut [f32],
}

impl EnsemblePrediction<'_> {
    /// One number per query: the largest std over its outputs, each in units of that
    /// output's std over the context (MOPO's max-norm of the ensemble's spread).
    pub fn spread(&self, ens: &ContextEnsemble, i: usize) -> f32 {
        let ds = ens.state_dims;
        let states = self.next_state_std[i * ds..(i + 1) * ds]
            .iter()
            .zip(&ens.scale)
            .map(|(s, sc)| s / sc);
        states
            .chain(core::iter::once(self.reward_std[i] / ens.scale[ds]))
            .fold(0.0, f32::max)
    }
}

/// Reusable buffers for ensemble queries.
#[derive(Debug, Clone, Default)]
pub struct EnsembleWorkspace {
    query: Workspace,
    /// `[K, b, d_s]` every member's next states.
    ns: Vec<f32>,
    /// `[K, b]` every member's rewards.
    r: Vec<f32>,
}

/// Mean and sample standard deviation of `k` values `stride` apart, two passes.
fn mean_std(v: &[f32], k: usize, stride: usize, at: usize) -> (f32, f32) {
    let mean = (0..k).map(|m| v[m * stride + at]).sum::<f32>() / k as f32;
    if k < 2 {
        return (mean, 0.0);
    }
    let ss: f32 = (0..k)
        .map(|m| {
            let d = v[m * stride + at] - mean;
            d * d
        })
        .sum();
    (mean, libm::sqrtf(ss / (k - 1) as f32))
}

impl EnsembleWorkspace {
    /// A workspace sized for batches of up to `batch` queries.
    pub fn with_capacity(model: &Model, ens: &ContextEnsemble, batch: usize) -> Self {
        let mut w = EnsembleWorkspace {
            query: Workspace::with_capacity(model, &ens.members[0], batch),
            ..Default::default()
        };
        w.reserve(ens, batch);
        w
    }

    fn reserve(&mut self, ens: &ContextEnsemble, b: usize) {
        let k = ens.members.len();
        if self.ns.len() < k * b * ens.state_dims {
            self.ns.resize(k * b * ens.state_dims, 0.0);
        }
        if self.r.len() < k * b {
            self.r.resize(k * b, 0.0);
        }
    }

    /// Predicts a batch of queries with every member and writes the members' mean and
    /// sample standard deviation.
    pub fn predict(
        &mut self,
        model: &Model,
        ens: &ContextEnsemble,
        queries: Queries<'_>,
        out: &mut EnsemblePrediction<'_>,
    ) -> Result<(), Error> {
        let ds = ens.state_dims;
        let b = out.rewards.len();
        for found in [out.next_state_std.len(), out.next_states.len()] {
            if found != b * ds {
                return Err(Error::OutputLength {
                    expected: b * ds,
                    found,
                });
            }
        }
        if out.reward_std.len() != b {
            return Err(Error::OutputLength {
                expected: b,
                found: out.reward_std.len(),
            });
        }
        self.reserve(ens, b);
        let k = ens.members.len();
        for (m, ctx) in ens.members.iter().enumerate() {
            let ns = &mut self.ns[m * b * ds..(m + 1) * b * ds];
            let r = &mut self.r[m * b..(m + 1) * b];
            self.query
                .predict(model, ctx, queries, Predictions::new(ns, r))?;
        }
        for i in 0..b * ds {
            (out.next_states[i], out.next_state_std[i]) = mean_std(&self.ns, k, b * ds, i);
        }
        for i in 0..b {
            (out.rewards[i], out.reward_std[i]) = mean_std(&self.r, k, b, i);
        }
        Ok(())
    }
}
