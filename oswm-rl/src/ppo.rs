//! PPO as stable-baselines3 2.x runs it, with its defaults: separate `[64, 64]` tanh actor
//! and critic, orthogonal init (gain sqrt 2, 0.01 on the policy head, 1 on the value
//! head, zero biases), a state-independent log std starting at 0, Adam (eps 1e-5) on
//! everything with a global grad-norm clip of 0.5, GAE, advantages normalised per
//! minibatch, the clipped surrogate, and bootstrapping on truncation.

use crate::mlp::{Mlp, Trace};
use oswm_env::{Env, EnvError, Space};
use oswm_optim::{clip_grad_norm, Adam, AdamState};
use oswm_rng::Rng;

/// Hyperparameters; [`Default`] is stable-baselines3's.
#[derive(Debug, Clone, PartialEq)]
pub struct PpoConfig {
    /// Learning rate.
    pub lr: f64,
    /// Steps per rollout (the reference code used 128).
    pub n_steps: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// Epochs per rollout.
    pub n_epochs: usize,
    /// Discount.
    pub gamma: f64,
    /// GAE lambda.
    pub gae_lambda: f64,
    /// Surrogate clip range.
    pub clip_range: f64,
    /// Entropy coefficient.
    pub ent_coef: f64,
    /// Value-loss coefficient.
    pub vf_coef: f64,
    /// Global gradient-norm clip.
    pub max_grad_norm: f64,
    /// Adam epsilon.
    pub adam_eps: f64,
    /// Normalise advantages in each minibatch.
    pub normalize_advantage: bool,
    /// Seed of initialisation, sampling and minibatch order.
    pub seed: u64,
    /// Decay the learning rate linearly towards 0 over each [`Ppo::learn`] call, set before
    /// every rollout to `lr` times the fraction of the call's steps still to come
    /// (CleanRL's default; stable-baselines3's, and so the paper's protocol, keeps it
    /// constant). A late policy then moves less, so the last one is close to the best.
    pub anneal_lr: bool,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            lr: 3e-4,
            n_steps: 2048,
            batch_size: 64,
            n_epochs: 10,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip_range: 0.2,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            adam_eps: 1e-5,
            normalize_advantage: true,
            seed: 0,
            anneal_lr: false,
        }
    }
}

/// The action distribution's family.
#[derive(Debug, Clone, PartialEq)]
pub enum ActionKind {
    /// Categorical over `n` actions.
    Discrete(usize),
    /// Diagonal Gaussian; actions sent to the environment are clipped to the box.
    Continuous {
        /// Lower bounds.
        low: Vec<f32>,
        /// Upper bounds.
        high: Vec<f32>,
    },
}

/// Actor, critic and log std.
#[derive(Debug, Clone, PartialEq)]
pub struct Policy {
    /// Observation -> logits or means.
    pub actor: Mlp,
    /// Observation -> value.
    pub critic: Mlp,
    /// State-independent log standard deviations (continuous actions).
    pub log_std: Vec<f64>,
    /// The distribution.
    pub kind: ActionKind,
}

/// One sampled action.
#[derive(Debug, Clone)]
pub struct Sample {
    /// What the distribution produced (unclipped), as stored for the update.
    pub raw: Vec<f64>,
    /// What the environment gets.
    pub env_action: Vec<f32>,
    /// Log probability of `raw`.
    pub log_prob: f64,
}

fn log_softmax(z: &[f64]) -> Vec<f64> {
    let m = z.iter().copied().fold(f64::MIN, f64::max);
    let lse = m + z.iter().map(|v| (v - m).exp()).sum::<f64>().ln();
    z.iter().map(|v| v - lse).collect()
}

const LOG_2PI: f64 = 1.837_877_066_409_345_5;

impl Policy {
    /// A fresh policy for these spaces.
    pub fn new(obs_dim: usize, action_space: &Space, rng: &mut Rng) -> Self {
        let (kind, out) = match action_space {
            Space::Discrete(n) => (ActionKind::Discrete(*n), *n),
            Space::Box { low, high } => (
                ActionKind::Continuous {
                    low: low.clone(),
                    high: high.clone(),
                },
                low.len(),
            ),
        };
        let actor = Mlp::new(obs_dim, &[64, 64], out, 0.01, rng);
        let critic = Mlp::new(obs_dim, &[64, 64], 1, 1.0, rng);
        let log_std = match kind {
            ActionKind::Discrete(_) => Vec::new(),
            ActionKind::Continuous { .. } => vec![0.0; out],
        };
        Policy {
            actor,
            critic,
            log_std,
            kind,
        }
    }

    fn obs64(obs: &[f32]) -> Vec<f64> {
        obs.iter().map(|v| *v as f64).collect()
    }

    /// The critic's value of an observation.
    pub fn value(&self, obs: &[f32]) -> f64 {
        self.critic
            .forward(&Self::obs64(obs), &mut Trace::default())[0]
    }

    /// Log probability of `raw` under the policy at `obs`, and the entropy.
    fn log_prob_entropy(&self, head: &[f64], raw: &[f64]) -> (f64, f64) {
        match &self.kind {
            ActionKind::Discrete(_) => {
                let lp = log_softmax(head);
                let h = -lp.iter().map(|l| l.exp() * l).sum::<f64>();
                (lp[raw[0] as usize], h)
            }
            ActionKind::Continuous { .. } => {
                let mut lp = 0.0;
                let mut h = 0.0;
                for ((m, a), ls) in head.iter().zip(raw).zip(&self.log_std) {
                    let s = ls.exp();
                    lp += -((a - m) * (a - m)) / (2.0 * s * s) - ls - 0.5 * LOG_2PI;
                    h += 0.5 + 0.5 * LOG_2PI + ls;
                }
                (lp, h)
            }
        }
    }

    /// Samples an action.
    pub fn sample(&self, obs: &[f32], rng: &mut Rng) -> Sample {
        let head = self.actor.forward(&Self::obs64(obs), &mut Trace::default());
        let raw = match &self.kind {
            ActionKind::Discrete(_) => {
                let lp = log_softmax(&head);
                let mut u = rng.uniform();
                let mut pick = lp.len() - 1;
                for (i, l) in lp.iter().enumerate() {
                    u -= l.exp();
                    if u < 0.0 {
                        pick = i;
                        break;
                    }
                }
                vec![pick as f64]
            }
            ActionKind::Continuous { .. } => head
                .iter()
                .zip(&self.log_std)
                .map(|(m, ls)| m + ls.exp() * rng.normal())
                .collect(),
        };
        let (log_prob, _) = self.log_prob_entropy(&head, &raw);
        Sample {
            env_action: self.to_env(&raw),
            raw,
            log_prob,
        }
    }

    fn to_env(&self, raw: &[f64]) -> Vec<f32> {
        match &self.kind {
            ActionKind::Discrete(_) => vec![raw[0] as f32],
            ActionKind::Continuous { low, high } => raw
                .iter()
                .zip(low.iter().zip(high))
                .map(|(a, (l, h))| (*a as f32).clamp(*l, *h))
                .collect(),
        }
    }

    /// The deterministic action (argmax, or the clipped mean).
    pub fn act(&self, obs: &[f32]) -> Vec<f32> {
        let head = self.actor.forward(&Self::obs64(obs), &mut Trace::default());
        match &self.kind {
            ActionKind::Discrete(_) => {
                let best = (0..head.len())
                    .max_by(|&i, &j| head[i].total_cmp(&head[j]))
                    .unwrap_or(0);
                vec![best as f32]
            }
            ActionKind::Continuous { .. } => self.to_env(&head),
        }
    }

    /// All parameters: actor, critic, log std.
    pub fn params(&self) -> Vec<f64> {
        let mut p = self.actor.params();
        p.extend(self.critic.params());
        p.extend(&self.log_std);
        p
    }

    /// Sets the [`Policy::params`] layout.
    pub fn set_params(&mut self, p: &[f64]) {
        let (na, nc) = (self.actor.len(), self.critic.len());
        self.actor.set_params(&p[..na]);
        self.critic.set_params(&p[na..na + nc]);
        self.log_std.copy_from_slice(&p[na + nc..]);
    }
}

/// Mean return of `episodes` deterministic episodes of `policy` on `env`.
pub fn evaluate(
    policy: &Policy,
    env: &mut dyn Env,
    episodes: usize,
    rng: &mut Rng,
) -> Result<f64, EnvError> {
    let mut total = 0.0;
    for _ in 0..episodes {
        let mut obs = env.reset(rng);
        loop {
            let s = env.step(&policy.act(&obs))?;
            total += s.reward;
            if s.terminated || s.truncated {
                break;
            }
            obs = s.observation.to_vec();
        }
    }
    Ok(total / episodes.max(1) as f64)
}

/// One stored transition of a minibatch, as the loss sees it.
#[derive(Debug, Clone)]
pub struct Sample64 {
    /// Observation.
    pub obs: Vec<f64>,
    /// The sampled (unclipped) action.
    pub raw: Vec<f64>,
    /// Its log probability when it was sampled.
    pub old_log_prob: f64,
    /// Its advantage (normalised if the config says so).
    pub advantage: f64,
    /// Its return (advantage plus value).
    pub ret: f64,
}

/// The PPO loss of a minibatch, `mean(-min(A r, A clip(r)) - ent_coef H + vf_coef (R - V)^2)`,
/// and with `grad` its gradient (laid out as [`Policy::params`]).
pub fn minibatch_loss(
    policy: &Policy,
    c: &PpoConfig,
    batch: &[Sample64],
    mut grad: Option<&mut [f64]>,
) -> f64 {
    let b = batch.len() as f64;
    let (na, nc) = (policy.actor.len(), policy.critic.len());
    let mut trace = Trace::default();
    let mut loss = 0.0;
    for smp in batch {
        let a = smp.advantage;
        let head = policy.actor.forward(&smp.obs, &mut trace);
        let (lp, h) = policy.log_prob_entropy(&head, &smp.raw);
        let ratio = (lp - smp.old_log_prob).exp();
        let clipped = ratio.clamp(1.0 - c.clip_range, 1.0 + c.clip_range);
        loss += (-(a * ratio).min(a * clipped) - c.ent_coef * h) / b;
        // d loss / d log prob: the unclipped term carries the gradient when it is the
        // minimum; the clipped one is constant.
        let dlp = if a * ratio <= a * clipped {
            -a * ratio / b
        } else {
            0.0
        };
        let dh = -c.ent_coef / b;
        let v = if let Some(grad) = grad.as_deref_mut() {
            let mut dhead = vec![0.0; head.len()];
            match &policy.kind {
                ActionKind::Discrete(_) => {
                    let lsm = log_softmax(&head);
                    let k = smp.raw[0] as usize;
                    for (j, d) in dhead.iter_mut().enumerate() {
                        let p = lsm[j].exp();
                        let onehot = if j == k { 1.0 } else { 0.0 };
                        *d = dlp * (onehot - p) + dh * (-p * (lsm[j] + h));
                    }
                }
                ActionKind::Continuous { .. } => {
                    for (j, d) in dhead.iter_mut().enumerate() {
                        let s2 = (2.0 * policy.log_std[j]).exp();
                        let diff = smp.raw[j] - head[j];
                        *d = dlp * diff / s2;
                        grad[na + nc + j] += dlp * (diff * diff / s2 - 1.0) + dh;
                    }
                }
            }
            policy.actor.backward(&trace, &dhead, &mut grad[..na]);
            let v = policy.critic.forward(&smp.obs, &mut trace)[0];
            let dv = -2.0 * c.vf_coef * (smp.ret - v) / b;
            policy
                .critic
                .backward(&trace, &[dv], &mut grad[na..na + nc]);
            v
        } else {
            policy.critic.forward(&smp.obs, &mut trace)[0]
        };
        loss += c.vf_coef * (smp.ret - v) * (smp.ret - v) / b;
    }
    loss
}

/// A PPO learner.
pub struct Ppo {
    /// Hyperparameters.
    pub config: PpoConfig,
    /// The policy being learned.
    pub policy: Policy,
    adam: AdamState<f64>,
    rng: Rng,
    obs: Option<Vec<f32>>,
    episode_start: bool,
    /// Environment steps taken.
    pub timesteps: usize,
}

struct Rollout {
    obs: Vec<Vec<f32>>,
    raw: Vec<Vec<f64>>,
    rewards: Vec<f64>,
    starts: Vec<bool>,
    values: Vec<f64>,
    log_probs: Vec<f64>,
}

impl Ppo {
    /// A learner for `env`'s spaces.
    pub fn new(env: &dyn Env, config: PpoConfig) -> Self {
        let mut rng = Rng::new(config.seed, &[0x5050]);
        let policy = Policy::new(
            env.observation_space().dims(),
            &env.action_space(),
            &mut rng,
        );
        let n = policy.params().len();
        Ppo {
            config,
            policy,
            adam: AdamState::new(n),
            rng,
            obs: None,
            episode_start: true,
            timesteps: 0,
        }
    }

    /// Trains for `steps` more environment steps; `on_step(policy, timesteps)` runs after
    /// every step (for evaluation and checkpoints).
    pub fn learn(
        &mut self,
        env: &mut dyn Env,
        steps: usize,
        mut on_step: impl FnMut(&Policy, usize),
    ) -> Result<(), EnvError> {
        let end = self.timesteps + steps;
        while self.timesteps < end {
            let lr = if self.config.anneal_lr {
                self.config.lr * (end - self.timesteps) as f64 / steps as f64
            } else {
                self.config.lr
            };
            let rollout = self.collect(env, &mut on_step)?;
            self.train(&rollout, lr);
        }
        Ok(())
    }

    fn collect(
        &mut self,
        env: &mut dyn Env,
        on_step: &mut impl FnMut(&Policy, usize),
    ) -> Result<(Rollout, f64, bool), EnvError> {
        let n = self.config.n_steps;
        let mut r = Rollout {
            obs: Vec::with_capacity(n),
            raw: Vec::with_capacity(n),
            rewards: Vec::with_capacity(n),
            starts: Vec::with_capacity(n),
            values: Vec::with_capacity(n),
            log_probs: Vec::with_capacity(n),
        };
        let mut obs = match self.obs.take() {
            Some(o) => o,
            None => {
                self.episode_start = true;
                env.reset(&mut self.rng)
            }
        };
        for _ in 0..n {
            let sample = self.policy.sample(&obs, &mut self.rng);
            let value = self.policy.value(&obs);
            let step = env.step(&sample.env_action)?;
            let mut reward = step.reward;
            if step.truncated && !step.terminated {
                reward += self.config.gamma * self.policy.value(&step.observation);
            }
            r.obs.push(obs);
            r.raw.push(sample.raw);
            r.rewards.push(reward);
            r.starts.push(self.episode_start);
            r.values.push(value);
            r.log_probs.push(sample.log_prob);
            self.timesteps += 1;
            on_step(&self.policy, self.timesteps);
            if step.terminated || step.truncated {
                obs = env.reset(&mut self.rng);
                self.episode_start = true;
            } else {
                obs = step.observation.to_vec();
                self.episode_start = false;
            }
        }
        let last_value = self.policy.value(&obs);
        self.obs = Some(obs);
        Ok((r, last_value, self.episode_start))
    }

    /// One PPO update on a rollout at learning rate `lr`.
    fn train(&mut self, (r, last_value, last_start): &(Rollout, f64, bool), lr: f64) {
        let c = self.config.clone();
        let n = r.rewards.len();
        let mut adv = vec![0.0; n];
        let mut last_gae = 0.0;
        for t in (0..n).rev() {
            let (next_nonterminal, next_value) = if t == n - 1 {
                (if *last_start { 0.0 } else { 1.0 }, *last_value)
            } else {
                (if r.starts[t + 1] { 0.0 } else { 1.0 }, r.values[t + 1])
            };
            let delta = r.rewards[t] + c.gamma * next_value * next_nonterminal - r.values[t];
            last_gae = delta + c.gamma * c.gae_lambda * next_nonterminal * last_gae;
            adv[t] = last_gae;
        }
        let returns: Vec<f64> = adv.iter().zip(&r.values).map(|(a, v)| a + v).collect();
        let np = self.adam.m.len();
        for _ in 0..c.n_epochs {
            let order = self.rng.permutation(n);
            for batch in order.chunks(c.batch_size) {
                let b = batch.len() as f64;
                let (mean, std) = if c.normalize_advantage && batch.len() > 1 {
                    let m = batch.iter().map(|&i| adv[i]).sum::<f64>() / b;
                    let var = batch.iter().map(|&i| (adv[i] - m).powi(2)).sum::<f64>() / (b - 1.0);
                    (m, var.sqrt())
                } else {
                    (0.0, 1.0)
                };
                let samples: Vec<Sample64> = batch
                    .iter()
                    .map(|&i| Sample64 {
                        obs: r.obs[i].iter().map(|v| *v as f64).collect(),
                        raw: r.raw[i].clone(),
                        old_log_prob: r.log_probs[i],
                        advantage: if c.normalize_advantage && batch.len() > 1 {
                            (adv[i] - mean) / (std + 1e-8)
                        } else {
                            adv[i]
                        },
                        ret: returns[i],
                    })
                    .collect();
                let mut grad = vec![0.0; np];
                minibatch_loss(&self.policy, &c, &samples, Some(&mut grad));
                clip_grad_norm(&mut grad, c.max_grad_norm);
                let adam = Adam {
                    lr,
                    beta1: 0.9,
                    beta2: 0.999,
                    eps: c.adam_eps,
                    weight_decay: 0.0,
                };
                let mut p = self.policy.params();
                adam.update(&mut p, &grad, &mut self.adam, lr);
                self.policy.set_params(&p);
            }
        }
    }
}
