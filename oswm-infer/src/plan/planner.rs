//! The search: CEM (categorical for discrete actions) or MPPI over action sequences,
//! each horizon step one batched query of the whole population, warm-started from the
//! previous plan.

use super::{Dynamics, Method, Objective, PlanActions, PlanConfig};
use crate::context::ActionSpace;
use crate::error::Error;
use crate::{Predictions, Queries};
use alloc::vec::Vec;
use rand_core::RngCore;

/// A uniform draw in [0, 1) from 24 random bits.
fn uniform(rng: &mut impl RngCore) -> f32 {
    (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32
}

/// A standard normal draw (oswm-rng's Box-Muller of two 24-bit uniforms).
fn normal(rng: &mut impl RngCore) -> f32 {
    let u1 = uniform(rng);
    oswm_rng::box_muller(u1, uniform(rng))
}

/// A planner's state and buffers, allocated once for one model, context and config.
pub struct Planner {
    config: PlanConfig,
    actions: PlanActions,
    state_dims: usize,
    /// `[H, d_a]` mean (continuous) or `[H, n]` probabilities (discrete).
    mean: Vec<f32>,
    /// `[H, d_a]` standard deviations (continuous).
    std: Vec<f32>,
    /// `[P, H, d_a]` sampled action sequences.
    samples: Vec<f32>,
    /// `[E, H, d_a]` the best sequences of the last iteration, kept for the next one;
    /// the first `kept` of them are valid.
    elites: Vec<f32>,
    kept: usize,
    /// `[d_a]` the previous horizon step's noise (correlated noise).
    noise: Vec<f32>,
    /// `[P, d_s]` rollout states and next states.
    states: Vec<f32>,
    next: Vec<f32>,
    /// `[P, d_a]` the actions of one horizon step.
    step_actions: Vec<f32>,
    /// `[P]` discounted returns, liveness, and the order by return.
    returns: Vec<f32>,
    alive: Vec<bool>,
    order: Vec<usize>,
    /// `[P]` MPPI weights.
    weights: Vec<f32>,
    /// `[P]` the first sequence whose actions so far equal each sequence's (discrete
    /// sequences share their rollout up to where they part), and `[P]` each sequence's
    /// row in the step's query.
    prefix: Vec<usize>,
    row: Vec<usize>,
    /// `[P, n]` the first sequence of each (prefix, action) at a step (discrete actions).
    first: Vec<usize>,
    /// `[P, d_s]`, `[P, d_a]`, `[P, d_s]`, `[P]`: a step's distinct live queries and
    /// their answers.
    query_states: Vec<f32>,
    query_actions: Vec<f32>,
    query_next: Vec<f32>,
    query_rewards: Vec<f32>,
    /// Query each distinct live rollout once (false: every sequence, for the tests'
    /// comparison).
    share_rollouts: bool,
    /// `[d_a]` the action returned.
    chosen: Vec<f32>,
}

impl Planner {
    /// A planner for the environment of `dynamics` (its action space must match
    /// `actions`).
    pub fn new(
        dynamics: &impl Dynamics,
        actions: PlanActions,
        config: PlanConfig,
    ) -> Result<Self, Error> {
        let da = actions.dims();
        let ok = match (&actions, dynamics.action_space()) {
            (PlanActions::Box { low, high }, ActionSpace::Continuous { dims }) => {
                dims == low.len()
                    && dims == high.len()
                    && low
                        .iter()
                        .zip(high)
                        .all(|(l, h)| l.is_finite() && h.is_finite() && l < h)
            }
            (PlanActions::Discrete(n), ActionSpace::Discrete { n: m }) => *n == m && *n > 0,
            _ => false,
        };
        if !ok {
            return Err(Error::BadPlan(
                "the action space does not match the context's",
            ));
        }
        config.validate()?;
        let c = &config;
        let (h, p, ds) = (c.horizon, c.population, dynamics.state_dims());
        let width = match &actions {
            PlanActions::Box { .. } => da,
            PlanActions::Discrete(n) => *n,
        };
        let mut planner = Planner {
            config,
            actions,
            state_dims: ds,
            mean: alloc::vec![0.0; h * width],
            std: alloc::vec![0.0; h * da],
            samples: alloc::vec![0.0; p * h * da],
            elites: alloc::vec![0.0; Self::kept_count(c) * h * da],
            kept: 0,
            noise: alloc::vec![0.0; da],
            states: alloc::vec![0.0; p * ds],
            next: alloc::vec![0.0; p * ds],
            step_actions: alloc::vec![0.0; p * da],
            returns: alloc::vec![0.0; p],
            alive: alloc::vec![true; p],
            order: (0..p).collect(),
            weights: alloc::vec![0.0; p],
            prefix: alloc::vec![0; p],
            row: alloc::vec![0; p],
            first: alloc::vec![usize::MAX; p * width],
            query_states: alloc::vec![0.0; p * ds],
            query_actions: alloc::vec![0.0; p * da],
            query_next: alloc::vec![0.0; p * ds],
            query_rewards: alloc::vec![0.0; p],
            share_rollouts: true,
            chosen: alloc::vec![0.0; da],
        };
        planner.reset();
        Ok(planner)
    }

    /// How many sequences `keep_elites` keeps of the population (fewer than all, so
    /// there is always a fresh sample beside them and the mean).
    fn kept_count(c: &PlanConfig) -> usize {
        ((c.population as f32 * c.keep_elites) as usize).min(c.population - 2)
    }

    /// Forgets the previous plan (call at the start of an episode).
    pub fn reset(&mut self) {
        self.kept = 0;
        let h = self.config.horizon;
        match &self.actions {
            PlanActions::Box { low, high } => {
                let da = low.len();
                for t in 0..h {
                    for j in 0..da {
                        self.mean[t * da + j] = 0.5 * (low[j] + high[j]);
                        self.std[t * da + j] = self.config.init_std * (high[j] - low[j]);
                    }
                }
            }
            PlanActions::Discrete(n) => self.mean.iter_mut().for_each(|v| *v = 1.0 / *n as f32),
        }
    }

    /// Shifts the plan (and the kept sequences) one step forward, the last step starting
    /// afresh (a kept sequence repeats its last action).
    fn shift(&mut self) {
        let h = self.config.horizon;
        let width = self.mean.len() / h;
        self.mean.copy_within(width.., 0);
        let da = self.std.len() / h;
        self.std.copy_within(da.., 0);
        if h >= 2 {
            for e in self.elites[..self.kept * h * da].chunks_exact_mut(h * da) {
                e.copy_within(da.., 0);
                e.copy_within((h - 2) * da..(h - 1) * da, (h - 1) * da);
            }
        }
        match &self.actions {
            PlanActions::Box { low, high } => {
                for j in 0..da {
                    self.mean[(h - 1) * da + j] = 0.5 * (low[j] + high[j]);
                    self.std[(h - 1) * da + j] = self.config.init_std * (high[j] - low[j]);
                }
            }
            PlanActions::Discrete(n) => {
                for v in &mut self.mean[(h - 1) * width..] {
                    *v = 1.0 / *n as f32;
                }
            }
        }
    }

    /// Draws the population's action sequences from the current distribution.
    fn sample(&mut self, rng: &mut impl RngCore) {
        let (h, p) = (self.config.horizon, self.config.population);
        match &self.actions {
            PlanActions::Box { low, high } => {
                let da = low.len();
                let rho = self.config.noise_correlation;
                let fresh = libm::sqrtf(1.0 - rho * rho);
                for i in 0..p {
                    for t in 0..h {
                        for j in 0..da {
                            let k = t * da + j;
                            let n = normal(rng);
                            let e = if t == 0 {
                                n
                            } else {
                                rho * self.noise[j] + fresh * n
                            };
                            self.noise[j] = e;
                            let v = self.mean[k] + self.std[k] * e;
                            self.samples[(i * h + t) * da + j] = v.clamp(low[j], high[j]);
                        }
                    }
                }
                // Member 0 is the mean itself, so a good plan is never lost to sampling.
                self.samples[..h * da].copy_from_slice(&self.mean[..h * da]);
            }
            PlanActions::Discrete(n) => {
                let n = *n;
                for i in 0..p {
                    for t in 0..h {
                        let probs = &self.mean[t * n..(t + 1) * n];
                        let mut u = uniform(rng);
                        let mut a = n - 1;
                        for (k, q) in probs.iter().enumerate() {
                            if u < *q {
                                a = k;
                                break;
                            }
                            u -= q;
                        }
                        self.samples[i * h + t] = a as f32;
                    }
                }
            }
        }
        // The kept sequences follow the mean, replacing fresh samples.
        let n = self.kept * h * self.actions.dims();
        let first = match &self.actions {
            PlanActions::Box { .. } => h * self.actions.dims(),
            PlanActions::Discrete(_) => 0,
        };
        self.samples[first..first + n].copy_from_slice(&self.elites[..n]);
    }

    /// Rolls every sampled sequence out from `state`; fills `returns`. Each step asks
    /// the dynamics only for the distinct rollouts still alive: a terminated rollout
    /// earns nothing more, and discrete sequences that have taken the same actions so far
    /// share one rollout (with 2 actions and 100 sequences, 2 queries at the first step,
    /// 4 at the second, ...). Sharing needs each row's answer to depend on that row alone,
    /// as [`Dynamics`] requires.
    fn evaluate<T: crate::Termination, O: Objective>(
        &mut self,
        dynamics: &mut impl Dynamics,
        state: &[f32],
        termination: &mut T,
        objective: &mut O,
    ) -> Result<(), Error> {
        let (h, p, ds) = (self.config.horizon, self.config.population, self.state_dims);
        let da = self.actions.dims();
        for i in 0..p {
            self.states[i * ds..(i + 1) * ds].copy_from_slice(state);
        }
        self.returns.iter_mut().for_each(|r| *r = 0.0);
        self.alive.iter_mut().for_each(|a| *a = true);
        // Every sequence starts from the same state: one shared prefix.
        self.prefix.iter_mut().for_each(|q| *q = 0);
        let mut discount = 1.0;
        for t in 0..h {
            for i in 0..p {
                let src = &self.samples[(i * h + t) * da..(i * h + t + 1) * da];
                self.step_actions[i * da..(i + 1) * da].copy_from_slice(src);
            }
            let rows = self.gather_queries();
            if rows > 0 {
                dynamics.step_batch(
                    Queries::new(
                        &self.query_states[..rows * ds],
                        &self.query_actions[..rows * da],
                    ),
                    Predictions::new(
                        &mut self.query_next[..rows * ds],
                        &mut self.query_rewards[..rows],
                    ),
                )?;
            }
            for i in 0..p {
                if !self.alive[i] {
                    continue;
                }
                let k = self.row[i];
                self.next[i * ds..(i + 1) * ds]
                    .copy_from_slice(&self.query_next[k * ds..(k + 1) * ds]);
                let (s, a) = (
                    &self.states[i * ds..(i + 1) * ds],
                    &self.step_actions[i * da..(i + 1) * da],
                );
                let next = &self.next[i * ds..(i + 1) * ds];
                let r = objective.reward(s, a, next, self.query_rewards[k]);
                self.returns[i] += discount * if r.is_finite() { r } else { -1e30 };
                if termination.terminated(next, t + 1) || next.iter().any(|v| !v.is_finite()) {
                    self.alive[i] = false;
                }
            }
            core::mem::swap(&mut self.states, &mut self.next);
            discount *= self.config.discount;
        }
        Ok(())
    }

    /// Copies this step's distinct live (state, action) rows into the query buffers, sets
    /// each live sequence's `row` (and, for discrete actions, its `prefix`); returns the
    /// number of rows.
    fn gather_queries(&mut self) -> usize {
        let (p, ds) = (self.config.population, self.state_dims);
        let da = self.actions.dims();
        let mut rows = 0;
        let discrete = match &self.actions {
            PlanActions::Discrete(n) if self.share_rollouts => Some(*n),
            _ => None,
        };
        if discrete.is_some() {
            self.first.iter_mut().for_each(|f| *f = usize::MAX);
        }
        for i in 0..p {
            if !self.alive[i] {
                continue;
            }
            if let Some(n) = discrete {
                // Sequences with the same prefix share a state, so the same (prefix,
                // action) is the same query.
                let key = self.prefix[i] * n + self.step_actions[i] as usize;
                let owner = self.first[key];
                if owner != usize::MAX {
                    self.prefix[i] = owner;
                    self.row[i] = self.row[owner];
                    continue;
                }
                self.first[key] = i;
                self.prefix[i] = i;
            }
            self.query_states[rows * ds..(rows + 1) * ds]
                .copy_from_slice(&self.states[i * ds..(i + 1) * ds]);
            self.query_actions[rows * da..(rows + 1) * da]
                .copy_from_slice(&self.step_actions[i * da..(i + 1) * da]);
            self.row[i] = rows;
            rows += 1;
        }
        rows
    }

    /// Refits the distribution to the population's returns.
    fn refit(&mut self) {
        let (h, p) = (self.config.horizon, self.config.population);
        let returns = &self.returns;
        self.order
            .sort_unstable_by(|&a, &b| returns[b].total_cmp(&returns[a]));
        // Weights: uniform over the elites (CEM) or softmax of the returns (MPPI).
        self.weights.iter_mut().for_each(|w| *w = 0.0);
        match self.config.method {
            Method::Cem => {
                let elites = ((p as f32 * self.config.elite_fraction) as usize).clamp(1, p);
                for &i in &self.order[..elites] {
                    self.weights[i] = 1.0 / elites as f32;
                }
            }
            Method::Mppi => {
                let best = self.returns[self.order[0]];
                let mut total = 0.0;
                for i in 0..p {
                    let w = libm::expf((self.returns[i] - best) / self.config.temperature);
                    self.weights[i] = w;
                    total += w;
                }
                self.weights.iter_mut().for_each(|w| *w /= total);
            }
        }
        let da = self.actions.dims();
        let keep = Self::kept_count(&self.config);
        for (r, &i) in self.order[..keep].iter().enumerate() {
            let src = &self.samples[i * h * da..(i + 1) * h * da];
            self.elites[r * h * da..(r + 1) * h * da].copy_from_slice(src);
        }
        self.kept = keep;
        let old = self.config.momentum;
        match &self.actions {
            PlanActions::Box { low, high } => {
                for k in 0..h * da {
                    let mut m = 0.0;
                    for i in 0..p {
                        m += self.weights[i] * self.samples[i * h * da + k];
                    }
                    let mut v = 0.0;
                    for i in 0..p {
                        let d = self.samples[i * h * da + k] - m;
                        v += self.weights[i] * d * d;
                    }
                    let j = k % da;
                    self.mean[k] = old * self.mean[k] + (1.0 - old) * m;
                    // A floor keeps the search alive.
                    let sd = old * self.std[k] + (1.0 - old) * libm::sqrtf(v);
                    self.std[k] = sd.max(1e-3 * (high[j] - low[j]));
                }
            }
            PlanActions::Discrete(n) => {
                let n = *n;
                for t in 0..h {
                    let probs = &mut self.mean[t * n..(t + 1) * n];
                    probs.iter_mut().for_each(|q| *q *= old);
                    for i in 0..p {
                        probs[self.samples[i * h + t] as usize] += (1.0 - old) * self.weights[i];
                    }
                    // Smoothing keeps every action possible.
                    for q in probs.iter_mut() {
                        *q = 0.9 * *q + 0.1 / n as f32;
                    }
                }
            }
        }
    }

    /// The discounted return, in the model and by the objective, of the best sequence the
    /// last plan's final iteration sampled: what the planner expects a plan to earn over
    /// its horizon (0 before the first plan).
    pub fn planned_return(&self) -> f32 {
        self.order.first().map_or(0.0, |&i| self.returns[i])
    }

    /// Plans from `state` in `dynamics` (the one the planner was built for) and returns
    /// the first action (raw units; a discrete action is its index).
    pub fn plan<T: crate::Termination, O: Objective>(
        &mut self,
        dynamics: &mut impl Dynamics,
        state: &[f32],
        termination: &mut T,
        objective: &mut O,
        rng: &mut impl RngCore,
    ) -> Result<&[f32], Error> {
        crate::context::check_state("state", 0, self.state_dims, state)?;
        if dynamics.state_dims() != self.state_dims {
            return Err(Error::BadPlan(
                "the dynamics are not the ones the planner was built for",
            ));
        }
        if self.config.warm_start {
            self.shift();
        } else {
            self.reset();
        }
        for _ in 0..self.config.iterations {
            self.sample(rng);
            self.evaluate(dynamics, state, termination, objective)?;
            self.refit();
        }
        match &self.actions {
            PlanActions::Box { low, .. } => {
                let da = low.len();
                self.chosen.copy_from_slice(&self.mean[..da]);
            }
            PlanActions::Discrete(n) => {
                let probs = &self.mean[..*n];
                let best = (0..*n).fold(0, |b, k| if probs[k] > probs[b] { k } else { b });
                self.chosen[0] = best as f32;
            }
        }
        Ok(&self.chosen)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::PredictedReward;

    /// `[B, 1]` states that integrate their action, earning nothing.
    struct Integrator;

    impl Dynamics for Integrator {
        fn state_dims(&self) -> usize {
            1
        }
        fn action_space(&self) -> ActionSpace {
            ActionSpace::Continuous { dims: 2 }
        }
        fn step_batch(
            &mut self,
            Queries {
                states: s,
                actions: a,
            }: Queries<'_>,
            Predictions {
                next_states: n,
                rewards: r,
            }: Predictions<'_>,
        ) -> Result<(), Error> {
            for i in 0..r.len() {
                n[i] = s[i] + a[2 * i];
                r[i] = 0.0;
            }
            Ok(())
        }
    }

    /// A small xorshift generator (the engine has no RNG of its own).
    struct XorShift(u64);

    impl RngCore for XorShift {
        fn next_u32(&mut self) -> u32 {
            (self.next_u64() >> 32) as u32
        }
        fn next_u64(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }
        fn fill_bytes(&mut self, dest: &mut [u8]) {
            for b in dest {
                *b = self.next_u32() as u8;
            }
        }
        fn try_fill_bytes(&mut self, dest: &mut [u8]) -> Result<(), rand_core::Error> {
            self.fill_bytes(dest);
            Ok(())
        }
    }

    #[test]
    fn correlated_noise_has_the_asked_lag_one_correlation_and_unit_variance() {
        // Far inside a wide box (no clamping), the standardised noise of consecutive
        // steps has correlation rho and variance 1; rho = 0 draws steps independently.
        for rho in [0.0f32, 0.5, 0.9] {
            let config = PlanConfig {
                horizon: 20,
                population: 4000,
                noise_correlation: rho,
                init_std: 0.01,
                ..PlanConfig::default()
            };
            let boxed = PlanActions::Box {
                low: alloc::vec![-100.0; 2],
                high: alloc::vec![100.0; 2],
            };
            let mut p = Planner::new(&Integrator, boxed, config).unwrap();
            p.sample(&mut XorShift(0x9E37_79B9_7F4A_7C15));
            let (h, da) = (20, 2);
            let z = |i: usize, t: usize, j: usize| {
                (p.samples[(i * h + t) * da + j] - p.mean[t * da + j]) / p.std[t * da + j]
            };
            let (mut lag, mut var, mut n) = (0.0f64, 0.0f64, 0.0f64);
            for i in 1..config.population {
                for t in 1..h {
                    for j in 0..da {
                        lag += (z(i, t, j) * z(i, t - 1, j)) as f64;
                        var += (z(i, t, j) * z(i, t, j)) as f64;
                        n += 1.0;
                    }
                }
            }
            let (lag, var) = (lag / n, var / n);
            assert!((lag - rho as f64).abs() < 0.03, "rho {rho}: lag-one {lag}");
            assert!((var - 1.0).abs() < 0.03, "rho {rho}: variance {var}");
        }
    }

    /// A three-action system that records the rows of every batch it is asked: action
    /// k moves state 0 by k - 1, state 1 follows state 0 nonlinearly.
    struct Walk {
        batches: Vec<usize>,
    }

    impl Dynamics for Walk {
        fn state_dims(&self) -> usize {
            2
        }
        fn action_space(&self) -> ActionSpace {
            ActionSpace::Discrete { n: 3 }
        }
        fn step_batch(
            &mut self,
            Queries {
                states: s,
                actions: a,
            }: Queries<'_>,
            Predictions {
                next_states: n,
                rewards: r,
            }: Predictions<'_>,
        ) -> Result<(), Error> {
            self.batches.push(r.len());
            for i in 0..r.len() {
                n[2 * i] = s[2 * i] + a[i] - 1.0;
                n[2 * i + 1] = 0.9 * s[2 * i + 1] + 0.1 * s[2 * i] * s[2 * i];
                r[i] = -(n[2 * i] - 2.0) * (n[2 * i] - 2.0) - 0.1 * n[2 * i + 1];
            }
            Ok(())
        }
    }

    /// Plans `steps` control steps in `Walk` (an episode ends where |state 0| > 3),
    /// sharing rollouts or not; returns each step's action and planned return, and the
    /// batches the dynamics were asked.
    fn walk(share: bool, steps: usize) -> (Vec<(f32, f32)>, Vec<usize>) {
        let config = PlanConfig {
            horizon: 6,
            population: 50,
            iterations: 2,
            ..PlanConfig::default()
        };
        let mut dynamics = Walk {
            batches: Vec::new(),
        };
        let mut planner = Planner::new(&dynamics, PlanActions::Discrete(3), config).unwrap();
        planner.share_rollouts = share;
        let mut rng = XorShift(0x9E37_79B9);
        let mut state = [0.0f32, 0.5];
        let mut out = Vec::new();
        for _ in 0..steps {
            let mut ends = |s: &[f32], _: usize| s[0].abs() > 3.0;
            let a = planner
                .plan(
                    &mut dynamics,
                    &state,
                    &mut ends,
                    &mut PredictedReward,
                    &mut rng,
                )
                .unwrap()[0];
            out.push((a, planner.planned_return()));
            state[0] += a - 1.0;
        }
        (out, dynamics.batches)
    }

    #[test]
    fn shared_rollouts_plan_exactly_as_every_sequence_queried() {
        // Sequences with the same actions so far share one rollout (a terminated one is
        // asked no more either way): the plans and their returns are bit for bit those of
        // asking every live sequence every step, for far fewer rows.
        let (shared, shared_batches) = walk(true, 8);
        let (every, every_batches) = walk(false, 8);
        assert_eq!(shared.len(), every.len());
        for (a, b) in shared.iter().zip(&every) {
            assert_eq!(a.0.to_bits(), b.0.to_bits());
            assert_eq!(a.1.to_bits(), b.1.to_bits());
        }
        // Unshared, a step asks every live sequence (the first step all 50).
        assert_eq!(every_batches[0], 50);
        // The first step of the first plan asks one row per action at most.
        assert!(shared_batches[0] <= 3, "{shared_batches:?}");
        let (asked, all): (usize, usize) =
            (shared_batches.iter().sum(), every_batches.iter().sum());
        assert!(asked * 2 < all, "{asked} of {all} rows");
    }
}
