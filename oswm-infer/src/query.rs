//! Queries: predict `(s', r)` for `(s, a)` against an encoded context.
//!
//! [`Workspace::predict`] is the cached path: a query token is embedded with `enc_x` only
//! and runs each layer against the context's stored keys and values, so its cost does not
//! include the context. Its buffers grow on the first call for a given batch size and
//! context length; later calls allocate nothing. [`predict_naive`] is the reference's
//! method, kept as the oracle and the benchmark baseline.

use crate::context::{check_state, layout_x, Context};
use crate::error::Error;
use crate::model::{BranchScratch, LayerScratch, Model};
use alloc::vec::Vec;

/// A batch of `b` queries, in the environment's units: states `[b, d_s]` and actions
/// `[b, d_a]` (a discrete action as its index).
#[derive(Debug, Clone, Copy)]
pub struct Queries<'a> {
    pub states: &'a [f32],
    pub actions: &'a [f32],
}

/// Where a batch's predictions are written: next states `[b, d_s]` and rewards `[b]`,
/// in the environment's units.
#[derive(Debug)]
pub struct Predictions<'a> {
    pub next_states: &'a mut [f32],
    pub rewards: &'a mut [f32],
}

impl<'a> Queries<'a> {
    pub fn new(states: &'a [f32], actions: &'a [f32]) -> Self {
        Queries { states, actions }
    }
}

impl<'a> Predictions<'a> {
    pub fn new(next_states: &'a mut [f32], rewards: &'a mut [f32]) -> Self {
        Predictions {
            next_states,
            rewards,
        }
    }

    /// The same buffers, borrowed again (to pass on without giving them up).
    pub fn reborrow(&mut self) -> Predictions<'_> {
        Predictions {
            next_states: self.next_states,
            rewards: self.rewards,
        }
    }
}

/// Reusable buffers of the query path.
#[derive(Debug, Clone, Default)]
pub struct Workspace {
    x: Vec<f32>,
    h: Vec<f32>,
    out: Vec<f32>,
    /// The closed-form baseline's terms of one query.
    terms: Vec<f64>,
    branch: BranchScratch,
    layer: LayerScratch,
}

/// Checks a batch of queries and its outputs; returns the batch size.
fn check_batch(ctx: &Context, q: Queries<'_>, out: &Predictions<'_>) -> Result<usize, Error> {
    let Queries { states, actions } = q;
    let (next_states, rewards) = (&*out.next_states, &*out.rewards);
    let ds = ctx.state_dims;
    let da = ctx.action_space.dims();
    let b = states.len() / ds;
    if states.len() != b * ds {
        return Err(Error::RowLength {
            what: "state",
            row: b,
            expected: ds,
            found: states.len() % ds,
        });
    }
    if actions.len() != b * da {
        return Err(Error::RowLength {
            what: "action",
            row: 0,
            expected: b * da,
            found: actions.len(),
        });
    }
    for i in 0..b {
        check_state("state", i, ds, &states[i * ds..(i + 1) * ds])?;
        ctx.action_space.check(i, &actions[i * da..(i + 1) * da])?;
    }
    if next_states.len() != b * ds {
        return Err(Error::OutputLength {
            expected: b * ds,
            found: next_states.len(),
        });
    }
    if rewards.len() != b {
        return Err(Error::OutputLength {
            expected: b,
            found: rewards.len(),
        });
    }
    Ok(b)
}

/// Lays out and normalises `b` queries into `x` (`[b, features]`).
fn normalised_queries(ctx: &Context, states: &[f32], actions: &[f32], b: usize, x: &mut [f32]) {
    let c = &ctx.config;
    let f = c.features();
    let (ds, da) = (ctx.state_dims, ctx.action_space.dims());
    for i in 0..b {
        let row = &mut x[i * f..(i + 1) * f];
        layout_x(
            c,
            &states[i * ds..(i + 1) * ds],
            &actions[i * da..(i + 1) * da],
            row,
        );
        for (j, v) in row.iter_mut().enumerate() {
            *v = ctx.x_stats.normalise(j, *v);
        }
    }
}

/// A typed error for the first query whose prediction is not finite (an input near the
/// f32 limits, or weights that overflow on it): the engine never returns NaN silently.
fn check_finite(ds: usize, next_states: &[f32], rewards: &[f32]) -> Result<(), Error> {
    for (i, r) in rewards.iter().enumerate() {
        if !r.is_finite()
            || next_states[i * ds..(i + 1) * ds]
                .iter()
                .any(|v| !v.is_finite())
        {
            return Err(Error::NonFinite {
                what: "prediction",
                row: i,
            });
        }
    }
    Ok(())
}

/// Maps `b` normalised predictions (`out`, overwritten) back to raw next states and
/// rewards: de-normalised, the baseline of each query's normalised input `x` added back,
/// and decoded; `states` are the queries' raw states, which a delta model's prediction is
/// added to. `terms` is the baseline's scratch.
fn denormalised_outputs(
    ctx: &Context,
    (x, out): (&[f32], &mut [f32]),
    states: &[f32],
    terms: &mut [f64],
    (next_states, rewards): (&mut [f32], &mut [f32]),
) {
    let c = &ctx.config;
    let f = c.features();
    let ds = ctx.state_dims;
    let rf = c.reward_feature();
    for (i, r) in rewards.iter_mut().enumerate() {
        let row = &mut out[i * f..(i + 1) * f];
        for j in (0..ds).chain(core::iter::once(rf)) {
            row[j] = ctx.y_stats.denormalise(j, row[j]);
        }
        ctx.baseline.add_to(&x[i * f..(i + 1) * f], terms, row);
        for j in 0..ds {
            next_states[i * ds + j] = c.target.decode(states[i * ds + j], row[j]);
        }
        *r = row[rf];
    }
}

impl Workspace {
    /// An empty workspace; buffers are sized on first use.
    pub fn new() -> Self {
        Self::default()
    }

    /// A workspace already sized for batches of up to `batch` queries against `ctx`,
    /// so that even the first call allocates nothing.
    pub fn with_capacity(model: &Model, ctx: &Context, batch: usize) -> Self {
        let mut w = Self::default();
        w.reserve(model, ctx, batch);
        w
    }

    fn reserve(&mut self, model: &Model, ctx: &Context, b: usize) {
        let c = &model.config;
        let grow = |v: &mut Vec<f32>, n: usize| {
            if v.len() < n {
                v.resize(n, 0.0)
            }
        };
        grow(&mut self.x, b * c.features());
        grow(&mut self.out, b * c.features());
        grow(&mut self.h, b * c.emsize);
        let t = ctx.baseline.terms();
        if self.terms.len() < t {
            self.terms.resize(t, 0.0);
        }
        self.branch.reserve(b, model.max_branch_width());
        self.layer.reserve(c, b, ctx.len, false);
    }

    /// Predicts the next states and rewards of a batch of queries against `ctx`.
    pub fn predict(
        &mut self,
        model: &Model,
        ctx: &Context,
        queries: Queries<'_>,
        out: Predictions<'_>,
    ) -> Result<(), Error> {
        ctx.check_model(model)?;
        let b = check_batch(ctx, queries, &out)?;
        let Queries { states, actions } = queries;
        let Predictions {
            next_states,
            rewards,
        } = out;
        self.reserve(model, ctx, b);
        let c = &model.config;
        let f = c.features();
        let x = &mut self.x[..b * f];
        normalised_queries(ctx, states, actions, b, x);
        let h = &mut self.h[..b * c.emsize];
        model.embed(x, None, b, h, &mut self.branch);
        for (l, layer) in model.layers.iter().enumerate() {
            layer.forward_cached(c, h, b, ctx.layer_kv(l), ctx.len, &mut self.layer);
        }
        let out = &mut self.out[..b * f];
        model.decode(h, b, out, &mut self.branch);
        denormalised_outputs(
            ctx,
            (x, out),
            states,
            &mut self.terms,
            (next_states, rewards),
        );
        check_finite(ctx.state_dims, next_states, rewards)
    }
}

/// The reference's method: re-embeds the whole context next to the queries and runs the
/// full forward (every token's keys and values, every layer) on each call. Same outputs
/// as [`Workspace::predict`]; allocates freely. Kept as the oracle and the baseline.
pub fn predict_naive(
    model: &Model,
    ctx: &Context,
    queries: Queries<'_>,
    out: Predictions<'_>,
) -> Result<(), Error> {
    ctx.check_model(model)?;
    let b = check_batch(ctx, queries, &out)?;
    let Queries { states, actions } = queries;
    let Predictions {
        next_states,
        rewards,
    } = out;
    let c = &model.config;
    let (f, e, n) = (c.features(), c.emsize, ctx.len);
    let rows = n + b;
    let mut h = alloc::vec![0.0; rows * e];
    let mut bs = BranchScratch::default();
    bs.reserve(rows, model.max_branch_width());
    model.embed(&ctx.x_norm, Some(&ctx.y_norm), n, &mut h[..n * e], &mut bs);
    let mut xq = alloc::vec![0.0; b * f];
    normalised_queries(ctx, states, actions, b, &mut xq);
    model.embed(&xq, None, b, &mut h[n * e..], &mut bs);
    let mut ls = LayerScratch::default();
    ls.reserve(c, rows, n, true);
    for layer in &model.layers {
        layer.forward_full(c, &mut h, (rows, n), model.half_cache, &mut ls, None);
    }
    let mut out = alloc::vec![0.0; b * f];
    model.decode(&h[n * e..], b, &mut out, &mut bs);
    let mut terms = alloc::vec![0.0; ctx.baseline.terms()];
    denormalised_outputs(
        ctx,
        (&xq, &mut out),
        states,
        &mut terms,
        (next_states, rewards),
    );
    check_finite(ctx.state_dims, next_states, rewards)
}
