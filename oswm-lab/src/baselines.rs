//! Model-based-RL baselines fitted on the same context as OSWM, for the proxy-loss table:
//! an ensemble of MLPs (two hidden layers of 200, tanh, inputs and targets z-scored, Adam,
//! early stopping on a held-out tenth), as a model-based-RL user would fit one.
#![allow(clippy::needless_range_loop)] // layer-indexed dense algebra reads clearer indexed
use crate::Result;
use oswm_infer::{Predictions, Queries};

use oswm_infer::Target;
use oswm_infer::Transitions;
use oswm_matmul::{m, matmul, mt};
use oswm_optim::{Adam, AdamState};
use oswm_rng::Rng;

struct Net {
    w: [Vec<f32>; 3],
    b: [Vec<f32>; 3],
    dims: [usize; 4],
}

fn uniform(rng: &mut Rng, n: usize, fan_in: usize) -> Vec<f32> {
    let b = 1.0 / (fan_in as f64).sqrt();
    (0..n).map(|_| rng.range(-b, b) as f32).collect()
}

impl Net {
    fn new(dims: [usize; 4], rng: &mut Rng) -> Self {
        let w = [0, 1, 2].map(|l| uniform(rng, dims[l + 1] * dims[l], dims[l]));
        let b = [0, 1, 2].map(|l| uniform(rng, dims[l + 1], dims[l]));
        Net { w, b, dims }
    }

    /// Activations of every layer for `rows` inputs.
    fn forward(&self, x: &[f32], rows: usize) -> [Vec<f32>; 3] {
        let mut acts: [Vec<f32>; 3] = Default::default();
        let mut input = x.to_vec();
        for l in 0..3 {
            let (i, o) = (self.dims[l], self.dims[l + 1]);
            let mut y = vec![0.0; rows * o];
            matmul(
                &mut y,
                o,
                m(&input, i),
                mt(&self.w[l], i),
                [rows, o, i],
                false,
            );
            for r in 0..rows {
                for (v, b) in y[r * o..(r + 1) * o].iter_mut().zip(&self.b[l]) {
                    *v += b;
                    if l < 2 {
                        *v = v.tanh();
                    }
                }
            }
            acts[l] = y.clone();
            input = y;
        }
        acts
    }
}

/// An ensemble whose prediction is the members' mean.
pub struct Ensemble {
    target: Target,
    state_dims: usize,
    action_space: oswm_infer::ActionSpace,
    nets: Vec<Net>,
    x_mean: Vec<f32>,
    x_std: Vec<f32>,
    y_mean: Vec<f32>,
    y_std: Vec<f32>,
}

/// Inputs `[s, a]` and targets `[t, r]` (`t` the next state or the delta) of every row.
fn rows_of(tr: &Transitions, target: Target) -> (Vec<f32>, Vec<f32>, usize, usize) {
    let (ds, da) = (tr.state_dims(), tr.action_space().dims());
    let mut x = Vec::with_capacity(tr.len() * (ds + da));
    let mut y = Vec::with_capacity(tr.len() * (ds + 1));
    for i in 0..tr.len() {
        x.extend_from_slice(tr.state(i));
        x.extend_from_slice(tr.action(i));
        let (s, ns) = (tr.state(i), tr.next_state(i));
        y.extend(s.iter().zip(ns).map(|(a, b)| target.encode(*a, *b)));
        y.push(tr.reward(i));
    }
    (x, y, ds + da, ds + 1)
}

fn stats(v: &[f32], cols: usize) -> (Vec<f32>, Vec<f32>) {
    let s = oswm_infer::FeatureStats::from_rows(v, v.len() / cols, cols);
    let std = s
        .std
        .iter()
        .map(|v| if *v == 0.0 { 1.0 } else { *v })
        .collect();
    (s.mean, std)
}

impl Ensemble {
    /// Fits `members` networks on the context, each from its own initialisation and
    /// minibatch order, to predict `target` (next state, or `s' - s` as PETS and MBPO
    /// do) and the reward, inputs and targets standardised.
    pub fn fit(tr: &Transitions, members: usize, seed: u64, target: Target) -> Self {
        let (x, y, nin, nout) = rows_of(tr, target);
        let (x_mean, x_std) = stats(&x, nin);
        let (y_mean, y_std) = stats(&y, nout);
        let norm = |v: &[f32], mean: &[f32], std: &[f32], cols: usize| -> Vec<f32> {
            v.chunks(cols)
                .flat_map(|r| {
                    r.iter()
                        .zip(mean)
                        .zip(std)
                        .map(|((a, m), s)| (a - m) / s)
                        .collect::<Vec<_>>()
                })
                .collect()
        };
        let xn = norm(&x, &x_mean, &x_std, nin);
        let yn = norm(&y, &y_mean, &y_std, nout);
        let n = tr.len();
        let nets = (0..members)
            .map(|k| {
                let mut rng = Rng::new(seed, &[k as u64]);
                let order = rng.permutation(n);
                let n_val = (n / 10).max(1);
                let (val, train) = order.split_at(n_val);
                train_one(&xn, &yn, nin, nout, train, val, &mut rng)
            })
            .collect();
        Ensemble {
            target,
            state_dims: tr.state_dims(),
            action_space: tr.action_space(),
            nets,
            x_mean,
            x_std,
            y_mean,
            y_std,
        }
    }

    /// Predicts `[s', r]` for one `(s, a)`.
    pub fn predict(&self, s: &[f32], a: &[f32]) -> Vec<f32> {
        let mut out = vec![0.0; s.len() + 1];
        let (next, reward) = out.split_at_mut(s.len());
        self.predict_rows(s, a, next, reward);
        out
    }

    /// Predicts next states `[B, d_s]` and rewards `[B]` for `B` rows of states and
    /// actions at once: one batched forward per member.
    pub fn predict_rows(
        &self,
        states: &[f32],
        actions: &[f32],
        next: &mut [f32],
        rewards: &mut [f32],
    ) {
        let rows = rewards.len();
        let (ds, nin) = (self.state_dims, self.x_mean.len());
        let da = nin - ds;
        // [B, d_s + d_a] standardised inputs.
        let mut x = Vec::with_capacity(rows * nin);
        for r in 0..rows {
            let raw = states[r * ds..(r + 1) * ds]
                .iter()
                .chain(&actions[r * da..(r + 1) * da]);
            x.extend(
                raw.zip(self.x_mean.iter().zip(&self.x_std))
                    .map(|(v, (m, sd))| (v - m) / sd),
            );
        }
        // [B, d_s + 1] the members' mean, standardised.
        let nout = self.y_mean.len();
        let mut out = vec![0.0f32; rows * nout];
        for net in &self.nets {
            let acts = net.forward(&x, rows);
            out.iter_mut()
                .zip(&acts[2])
                .for_each(|(o, v)| *o += v / self.nets.len() as f32);
        }
        for r in 0..rows {
            let y = &out[r * nout..(r + 1) * nout];
            for j in 0..ds {
                let v = y[j] * self.y_std[j] + self.y_mean[j];
                next[r * ds + j] = self.target.decode(states[r * ds + j], v);
            }
            rewards[r] = y[ds] * self.y_std[ds] + self.y_mean[ds];
        }
    }
}

/// The ensemble as the planner's world model (allocates per call: a host-side baseline,
/// not a device path).
impl oswm_infer::plan::Dynamics for Ensemble {
    fn state_dims(&self) -> usize {
        self.state_dims
    }

    fn action_space(&self) -> oswm_infer::ActionSpace {
        self.action_space
    }

    fn step_batch(
        &mut self,
        Queries { states, actions }: Queries<'_>,
        Predictions {
            next_states: next,
            rewards,
        }: Predictions<'_>,
    ) -> Result<(), oswm_infer::Error> {
        self.predict_rows(states, actions, next, rewards);
        Ok(())
    }
}

fn gather(v: &[f32], cols: usize, idx: &[usize]) -> Vec<f32> {
    idx.iter()
        .flat_map(|&i| v[i * cols..(i + 1) * cols].to_vec())
        .collect()
}

fn mse(net: &Net, x: &[f32], y: &[f32], rows: usize) -> f64 {
    let acts = net.forward(x, rows);
    acts[2]
        .iter()
        .zip(y)
        .map(|(a, b)| ((a - b) as f64).powi(2))
        .sum::<f64>()
        / y.len() as f64
}

/// Adam on minibatches of 64 until the held-out error has not improved for 30 epochs
/// (at most 1,000 epochs); returns the best weights.
fn train_one(
    x: &[f32],
    y: &[f32],
    nin: usize,
    nout: usize,
    train: &[usize],
    val: &[usize],
    rng: &mut Rng,
) -> Net {
    let dims = [nin, 200, 200, nout];
    let mut net = Net::new(dims, rng);
    let (xv, yv) = (gather(x, nin, val), gather(y, nout, val));
    let sizes: Vec<usize> = (0..3)
        .map(|l| dims[l] * dims[l + 1] + dims[l + 1])
        .collect();
    let total: usize = sizes.iter().sum();
    let mut adam_state = AdamState::<f32>::new(total);
    let adam = Adam {
        lr: 1e-3,
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
        weight_decay: 0.0,
    };
    let (mut best, mut best_net, mut stale) = (f64::MAX, None, 0);
    for _epoch in 0..1000 {
        let order = rng.permutation(train.len());
        for chunk in order.chunks(64) {
            let idx: Vec<usize> = chunk.iter().map(|&i| train[i]).collect();
            let (xb, yb) = (gather(x, nin, &idx), gather(y, nout, &idx));
            let rows = idx.len();
            let acts = net.forward(&xb, rows);
            let mut d: Vec<f32> = acts[2]
                .iter()
                .zip(&yb)
                .map(|(a, b)| 2.0 * (a - b) / (rows * nout) as f32)
                .collect();
            let mut grads: Vec<Vec<f32>> = Vec::new();
            for l in (0..3).rev() {
                let (i, o) = (dims[l], dims[l + 1]);
                let input: &[f32] = if l == 0 { &xb } else { &acts[l - 1] };
                let mut gw = vec![0.0; o * i];
                matmul(&mut gw, i, mt(&d, o), m(input, i), [o, i, rows], false);
                let mut gb = vec![0.0; o];
                for r in 0..rows {
                    gb.iter_mut()
                        .zip(&d[r * o..(r + 1) * o])
                        .for_each(|(g, v)| *g += v);
                }
                if l > 0 {
                    let mut dx = vec![0.0; rows * i];
                    matmul(&mut dx, i, m(&d, o), m(&net.w[l], i), [rows, i, o], false);
                    for (v, a) in dx.iter_mut().zip(&acts[l - 1]) {
                        *v *= 1.0 - a * a;
                    }
                    d = dx;
                }
                gw.extend(gb);
                grads.push(gw);
            }
            grads.reverse();
            let step = adam.begin(&mut adam_state, adam.lr);
            let AdamState { m: am, v: av, .. } = &mut adam_state;
            let mut at = 0;
            for l in 0..3 {
                let nw = net.w[l].len();
                for (j, g) in grads[l].iter().enumerate() {
                    let k = at + j;
                    let p = if j < nw {
                        &mut net.w[l][j]
                    } else {
                        &mut net.b[l][j - nw]
                    };
                    step.apply(p, *g, &mut am[k], &mut av[k]);
                }
                at += sizes[l];
            }
        }
        let v = mse(&net, &xv, &yv, val.len());
        if v < best * 0.999 {
            best = v;
            best_net = Some((net.w.clone(), net.b.clone()));
            stale = 0;
        } else {
            stale += 1;
            if stale >= 30 {
                break;
            }
        }
    }
    if let Some((w, b)) = best_net {
        net.w = w;
        net.b = b;
    }
    net
}

#[cfg(test)]
mod tests {
    use super::*;
    use oswm_infer::ActionSpace;

    #[test]
    fn the_ensemble_fits_a_smooth_system_far_better_than_the_mean() {
        let mut rng = Rng::new(4, &[]);
        let mut tr = Transitions::new(2, ActionSpace::Continuous { dims: 1 }).unwrap();
        let f = |s: &[f32], a: f32| -> (Vec<f32>, f32) {
            (vec![s[0] + 0.1 * s[1], (s[1] + a).sin()], -s[0] * s[0])
        };
        for i in 0..300 {
            let s = [rng.range_f32(-1.0, 1.0), rng.range_f32(-1.0, 1.0)];
            let a = rng.range_f32(-1.0, 1.0);
            let (ns, r) = f(&s, a);
            tr.push(&s, &[a], &ns, r, i == 0).unwrap();
        }
        for target in [Target::NextState, Target::Delta] {
            let e = Ensemble::fit(&tr, 2, 0, target);
            let mut rng = Rng::new(5, &[]);
            let (mut err, mut var) = (0.0, 0.0);
            for _ in 0..200 {
                let s = [rng.range_f32(-0.9, 0.9), rng.range_f32(-0.9, 0.9)];
                let a = rng.range_f32(-0.9, 0.9);
                let (ns, r) = f(&s, a);
                let p = e.predict(&s, &[a]);
                err += (p[0] - ns[0]).powi(2) + (p[1] - ns[1]).powi(2) + (p[2] - r).powi(2);
                var += ns[0].powi(2) + ns[1].powi(2) + (r + 0.33).powi(2);
            }
            assert!(
                err < 0.02 * var,
                "{target:?}: error {err} vs variance {var}"
            );
        }
    }
}
