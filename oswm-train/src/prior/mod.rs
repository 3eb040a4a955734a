//! The synthetic prior (docs/design.md §5): random environments, rolled out under random actions,
//! laid out as OSWM training sequences.
//!
//! Every dataset draws from its own stream `Rng::new(seed, [path.., index])`, so a batch is
//! the same bit for bit whatever the thread count.

pub mod config;
pub mod cost;
pub mod momentum;
pub mod nn;

pub use config::{MomentumConfig, PriorConfig};

use cost::{CostReward, Transition};
use momentum::Pair;
use nn::SmallNet;
use oswm_infer::baseline::SlotLayout;
use oswm_infer::{ActionSpace, Baseline, BaselineMode, Basis, FeatureStats, Target};
use oswm_rng::Rng;
use rayon::prelude::*;

/// The action space of one synthetic environment.
#[derive(Debug, Clone, PartialEq)]
pub enum PriorActions {
    /// `values[i]` is the force index `i` feeds to the dynamics; `x` records `i`.
    Discrete { values: Vec<f32> },
    /// A box `[-bound, bound]^dims`.
    Continuous { dims: usize, bound: f32 },
}

impl PriorActions {
    /// Action features in `x`.
    pub fn dims(&self) -> usize {
        match self {
            PriorActions::Discrete { .. } => 1,
            PriorActions::Continuous { dims, .. } => *dims,
        }
    }
}

/// How a random environment rewards a transition.
#[derive(Debug, Clone)]
enum Reward {
    /// The constant 1.
    Constant,
    /// A small random network of `[s, s', a]` (the paper's).
    Net(SmallNet),
    /// A control cost (`p_cost_reward`, not in the paper's prior).
    Cost(CostReward),
}

/// One random environment of the prior.
#[derive(Debug, Clone)]
pub struct PriorEnv {
    /// State dimension.
    pub state_dims: usize,
    /// Momentum pairs; they occupy state dims `0..momentum_dims` in order (before the
    /// slot permutation), two each or three for an angle observed as cosine and sine.
    pub pairs: Vec<Pair>,
    /// State dims the pairs occupy.
    pub momentum_dims: usize,
    nets: Vec<SmallNet>,
    reward: Reward,
    /// The action space.
    pub actions: PriorActions,
    init_offset: f32,
    init_scales: Vec<f32>,
    nn_width: usize,
    /// `[2, pairs]`: the pairs' positions before and after the current step, for a cost
    /// with angle terms.
    positions: Vec<f64>,
}

impl PriorEnv {
    /// Draws an environment.
    pub fn random(cfg: &PriorConfig, rng: &mut Rng) -> Self {
        let ds = cfg.state_dims_min + rng.below(cfg.state_dims_max - cfg.state_dims_min + 1);
        let k = if cfg.use_momentum {
            rng.below(ds / 2 + 1)
        } else {
            0
        };
        let actions = if rng.chance(cfg.p_discrete) {
            let n = cfg.discrete_actions[rng.below(cfg.discrete_actions.len())];
            let v = cfg.discrete_value_bound;
            PriorActions::Discrete {
                values: (0..n).map(|_| rng.range(-v, v) as f32).collect(),
            }
        } else {
            let dims = cfg.continuous_action_dims[rng.below(cfg.continuous_action_dims.len())];
            PriorActions::Continuous {
                dims,
                bound: rng.range(cfg.action_bound_min, cfg.action_bound_max) as f32,
            }
        };
        let da = actions.dims();
        let mut pairs: Vec<Pair> = (0..k)
            .map(|_| Pair::random(rng, &cfg.momentum, da))
            .collect();
        // k <= ds / 2 pairs of two fit; a third dim for each cosine-and-sine angle may
        // not, and then the last of them are observed by their cosine alone.
        let mut momentum_dims: usize = pairs.iter().map(Pair::dims).sum();
        for pair in pairs.iter_mut().rev() {
            if momentum_dims <= ds {
                break;
            }
            if pair.dims() == 3 {
                pair.observe_cosine_only();
                momentum_dims -= 1;
            }
        }
        let nets = (momentum_dims..ds)
            .map(|_| SmallNet::random(rng, ds + da, cfg.nn_width))
            .collect();
        // `p_cost_reward` draws from `rng` only when set: without it every dataset is the
        // paper prior's, bit for bit. A cost's goal is drawn below, once the dynamics are
        // whole.
        let constant = rng.chance(cfg.p_constant_reward);
        let cost = !constant && cfg.p_cost_reward > 0.0 && rng.chance(cfg.p_cost_reward);
        let reward = if constant || cost {
            Reward::Constant
        } else {
            Reward::Net(SmallNet::random(rng, 2 * ds + da, cfg.nn_width))
        };
        let init_offset = (cfg.init_offset * (rng.uniform() - 0.5)) as f32;
        let init_scales = (momentum_dims..ds)
            .map(|_| (cfg.init_scale * rng.uniform()) as f32)
            .collect();
        let mut env = PriorEnv {
            state_dims: ds,
            pairs,
            momentum_dims,
            nets,
            reward,
            actions,
            init_offset,
            init_scales,
            nn_width: cfg.nn_width,
            positions: Vec::new(),
        };
        if cost {
            let goal = env.clone().state_after_one_random_step(rng);
            let max = cfg
                .cost_action_weight_max
                .unwrap_or(cost::ACTION_WEIGHT_MAX);
            let mut c = CostReward::random(rng, &goal, da, max);
            if cfg.p_cost_angle > 0.0 {
                let angular: Vec<usize> = (0..env.pairs.len())
                    .filter(|&i| env.pairs[i].is_angle())
                    .collect();
                c = c.with_angle_terms(rng, &angular, cfg.p_cost_angle);
                env.positions = vec![0.0; 2 * env.pairs.len()];
            }
            env.reward = Reward::Cost(c);
        }
        env
    }

    /// A state the environment reaches: one uniformly random action after a reset (the
    /// goal of a cost reward; the NN dims' resets lie outside the range their dynamics
    /// visit, one step brings them into it).
    fn state_after_one_random_step(mut self, rng: &mut Rng) -> Vec<f32> {
        let ds = self.state_dims;
        let (mut s, mut next) = (vec![0.0; ds], vec![0.0; ds]);
        self.reset(rng, &mut s);
        let force = match &self.actions {
            PriorActions::Discrete { values } => vec![values[rng.below(values.len())]],
            PriorActions::Continuous { dims, bound } => {
                (0..*dims).map(|_| rng.range_f32(-bound, *bound)).collect()
            }
        };
        self.step(&s, &force, &mut next, &mut Vec::new());
        next
    }

    /// Resets every dimension; writes the observed state into `s`.
    pub fn reset(&mut self, rng: &mut Rng, s: &mut [f32]) {
        let mut at = 0;
        for pair in &mut self.pairs {
            pair.reset(rng);
            pair.observe_into(&mut s[at..]);
            at += pair.dims();
        }
        let k2 = self.momentum_dims;
        for (i, sc) in self.init_scales.iter().enumerate() {
            s[k2 + i] = (rng.uniform() as f32 - self.init_offset) * sc;
        }
    }

    /// One transition: NN dims from `(s, a)`, then the momentum update, then the reward
    /// from `(s, s', a)`. `a` is the force vector the dynamics see.
    #[inline(always)]
    pub fn step(&mut self, s: &[f32], a: &[f32], next: &mut [f32], scratch: &mut Vec<f32>) -> f32 {
        let ds = self.state_dims;
        let need = 3 * self.nn_width + 2 * ds + a.len();
        if scratch.len() < need {
            scratch.resize(need, 0.0);
        }
        let (input, net_scratch) = scratch.split_at_mut(2 * ds + a.len());
        input[..ds].copy_from_slice(s);
        input[ds..ds + a.len()].copy_from_slice(a);
        let k2 = self.momentum_dims;
        for (i, net) in self.nets.iter().enumerate() {
            next[k2 + i] = net.eval(&input[..ds + a.len()], net_scratch);
        }
        let k = self.pairs.len();
        let track = self.positions.len() == 2 * k;
        let mut at = 0;
        for (i, pair) in self.pairs.iter_mut().enumerate() {
            if track {
                self.positions[i] = pair.p;
            }
            pair.step(a);
            pair.observe_into(&mut next[at..]);
            at += pair.dims();
            if track {
                self.positions[k + i] = pair.p;
            }
        }
        match &self.reward {
            Reward::Constant => 1.0,
            Reward::Net(net) => {
                input[ds..2 * ds].copy_from_slice(&next[..ds]);
                input[2 * ds..].copy_from_slice(a);
                net.eval(input, net_scratch)
            }
            Reward::Cost(cost) => {
                let (before, after) = self.positions.split_at(self.positions.len() / 2);
                cost.reward(Transition {
                    s,
                    next: &next[..ds],
                    a,
                    positions: (before, after),
                })
            }
        }
    }
}

/// One raw dataset: `x` and `y` rows in time order, before normalisation and shuffling.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// `[seq_len, features]`: state in its (permuted) slots, action in its slots.
    pub x: Vec<f32>,
    /// `[seq_len, features]`: next state in the same slots, reward last.
    pub y: Vec<f32>,
    /// State dimension.
    pub state_dims: usize,
    /// Action features.
    pub action_dims: usize,
    /// Number of discrete actions, if discrete.
    pub discrete: Option<usize>,
    /// Number of momentum pairs.
    pub momentum_pairs: usize,
    /// State dims the momentum pairs occupy (the first ones, before the slot permutation).
    pub momentum_dims: usize,
    /// Slot of each state dim.
    pub state_slots: Vec<usize>,
    /// Slot (among the action slots) of each action dim.
    pub action_slots: Vec<usize>,
}

oswm_matmul::multiversion! {
    /// Rolls out one random environment for `cfg.seq_len` transitions.
    pub fn sample_dataset(cfg: &PriorConfig, rng: &mut Rng) -> Dataset {
        rollout(cfg, rng)
    }
}

#[inline(always)]
fn rollout(cfg: &PriorConfig, rng: &mut Rng) -> Dataset {
    let mut env = PriorEnv::random(cfg, rng);
    let (ds, da) = (env.state_dims, env.actions.dims());
    let f = cfg.max_state_dims + cfg.max_action_dims;
    let state_slots: Vec<usize> = rng.permutation(cfg.max_state_dims)[..ds].to_vec();
    let action_slots: Vec<usize> = rng.permutation(cfg.max_action_dims)[..da].to_vec();
    let t = cfg.seq_len;
    let mut x = vec![0.0f32; t * f];
    let mut y = vec![0.0f32; t * f];
    let mut s = vec![0.0f32; ds];
    let mut next = vec![0.0f32; ds];
    let mut force = vec![0.0f32; da];
    let mut recorded = vec![0.0f32; da];
    let mut scratch = Vec::new();
    for step in 0..t {
        if step % cfg.episode_length == 0 {
            env.reset(rng, &mut s);
        }
        match &env.actions {
            PriorActions::Discrete { values } => {
                let i = rng.below(values.len());
                recorded[0] = i as f32;
                force[0] = values[i];
            }
            PriorActions::Continuous { bound, .. } => {
                for (r, fo) in recorded.iter_mut().zip(force.iter_mut()) {
                    *fo = rng.range_f32(-bound, *bound);
                    *r = *fo;
                }
            }
        }
        let r = env.step(&s, &force, &mut next, &mut scratch);
        let xr = &mut x[step * f..(step + 1) * f];
        let yr = &mut y[step * f..(step + 1) * f];
        for (i, &slot) in state_slots.iter().enumerate() {
            xr[slot] = s[i];
            yr[slot] = next[i];
        }
        for (i, &slot) in action_slots.iter().enumerate() {
            xr[cfg.max_state_dims + slot] = recorded[i];
        }
        yr[f - 1] = r;
        std::mem::swap(&mut s, &mut next);
    }
    let discrete = match &env.actions {
        PriorActions::Discrete { values } => Some(values.len()),
        PriorActions::Continuous { .. } => None,
    };
    Dataset {
        x,
        y,
        state_dims: ds,
        action_dims: da,
        discrete,
        momentum_pairs: env.pairs.len(),
        momentum_dims: env.momentum_dims,
        state_slots,
        action_slots,
    }
}

/// A training batch: normalised, time-shuffled sequences.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// Sequences.
    pub size: usize,
    /// Tokens per sequence.
    pub seq_len: usize,
    /// Features of `x` and of `y`.
    pub features: usize,
    /// `[size, seq_len, features]`, z-scored per sequence and feature.
    pub x: Vec<f32>,
    /// `[size, seq_len, features]`, z-scored per sequence and feature.
    pub y: Vec<f32>,
}

impl Batch {
    /// `x` of sequence `b`.
    pub fn x(&self, b: usize) -> &[f32] {
        let n = self.seq_len * self.features;
        &self.x[b * n..(b + 1) * n]
    }

    /// `y` of sequence `b`.
    pub fn y(&self, b: usize) -> &[f32] {
        let n = self.seq_len * self.features;
        &self.y[b * n..(b + 1) * n]
    }
}

/// The dataset's `y` rows as `target` defines them: for [`Target::Delta`], every state slot
/// holds `s' - s` (the slots of `s` and `s'` match, and unused slots are 0 in both).
pub fn target_rows(cfg: &PriorConfig, target: Target, d: &Dataset) -> Vec<f32> {
    let f = cfg.max_state_dims + cfg.max_action_dims;
    let mut y = d.y.clone();
    for (yr, xr) in y.chunks_exact_mut(f).zip(d.x.chunks_exact(f)) {
        for (v, s) in yr[..cfg.max_state_dims].iter_mut().zip(xr) {
            *v = target.encode(*s, *v);
        }
    }
    y
}

/// How a sequence's targets are made: what the state slots hold, and the closed-form
/// baseline whose residual they become (fitted on the sequence's context part, its first
/// `context_rows` rows after the shuffle, as the engine fits a context).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Targets {
    /// Next state or state change.
    pub target: Target,
    /// The baseline; [`BaselineMode::Auto`] draws one of the three bases per sequence,
    /// so that a model trained with it has seen the residuals of each.
    pub baseline: BaselineMode,
    /// The rows the baseline is fitted on: the step's eval position.
    pub context_rows: usize,
}

impl Targets {
    /// `target` with no baseline (the paper's targets).
    pub fn plain(target: Target) -> Self {
        Targets {
            target,
            baseline: BaselineMode::None,
            context_rows: 0,
        }
    }
}

/// Sets the dataset's targets (next state or delta), normalises (with the zero-std rule)
/// and time-shuffles it; with a baseline, the targets are the residuals of its fit on the
/// context rows, queries likewise, normalised by the residuals' statistics.
pub fn training_sequence(
    cfg: &PriorConfig,
    targets: Targets,
    d: &Dataset,
    rng: &mut Rng,
) -> (Vec<f32>, Vec<f32>) {
    let f = cfg.max_state_dims + cfg.max_action_dims;
    let t = cfg.seq_len;
    let raw_y = target_rows(cfg, targets.target, d);
    let xs = FeatureStats::from_rows(&d.x, t, f);
    let order = rng.permutation(t);
    let basis = match targets.baseline.fixed() {
        Some(b) => b,
        None => Basis::ALL[rng.below(Basis::ALL.len())],
    };
    let mut x = vec![0.0; t * f];
    let mut y = vec![0.0; t * f];
    for (dst, &src) in order.iter().enumerate() {
        x[dst * f..(dst + 1) * f].copy_from_slice(&d.x[src * f..(src + 1) * f]);
        y[dst * f..(dst + 1) * f].copy_from_slice(&raw_y[src * f..(src + 1) * f]);
    }
    xs.normalise_rows(&mut x);
    // `none` keeps the statistics of the unshuffled rows: the batches of before, bit for bit.
    let ys = if basis == Basis::None {
        FeatureStats::from_rows(&raw_y, t, f)
    } else {
        let layout = SlotLayout {
            features: f,
            action_offset: cfg.max_state_dims,
            state_dims: cfg.max_state_dims,
            action_space: ActionSpace::Continuous {
                dims: cfg.max_action_dims,
            },
            reward_slot: f - 1,
        };
        let n = targets.context_rows.clamp(2, t);
        let fit = Baseline::fit(basis, &layout, &xs, (&x[..n * f], &y[..n * f], n));
        fit.residuals(&x, &mut y, t, f)
    };
    ys.normalise_rows(&mut y);
    (x, y)
}

/// [`sample_batch_with`] with the plain targets of `target`.
pub fn sample_batch(
    cfg: &PriorConfig,
    target: Target,
    seed: u64,
    path: &[u64],
    size: usize,
) -> Batch {
    sample_batch_with(cfg, Targets::plain(target), seed, path, size)
}

/// Samples `size` sequences with `targets`, in parallel; sequence `i` draws from
/// `Rng::new(seed, path + [i])` (the same environments for any targets).
pub fn sample_batch_with(
    cfg: &PriorConfig,
    targets: Targets,
    seed: u64,
    path: &[u64],
    size: usize,
) -> Batch {
    let seqs: Vec<(Vec<f32>, Vec<f32>)> = (0..size)
        .into_par_iter()
        .map(|i| {
            let mut p = path.to_vec();
            p.push(i as u64);
            let mut rng = Rng::new(seed, &p);
            let d = sample_dataset(cfg, &mut rng);
            training_sequence(cfg, targets, &d, &mut rng)
        })
        .collect();
    let f = cfg.max_state_dims + cfg.max_action_dims;
    let mut x = Vec::with_capacity(size * cfg.seq_len * f);
    let mut y = Vec::with_capacity(size * cfg.seq_len * f);
    for (a, b) in seqs {
        x.extend_from_slice(&a);
        y.extend_from_slice(&b);
    }
    Batch {
        size,
        seq_len: cfg.seq_len,
        features: f,
        x,
        y,
    }
}
