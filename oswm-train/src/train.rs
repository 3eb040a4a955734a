//! PFN-style training (SPEC §4): every step samples a fresh prior batch and an eval
//! position, and minimises the MSE of the query tokens. Checkpoints hold everything a
//! resumed run needs to continue bit for bit: the parameters, both Adam moments, the step
//! and the loss history; the random state is a pure function of the seed and the step.

use crate::error::TrainError;
use crate::export::{export, write_atomic, ExportDtype};
use crate::network::Network;
use crate::optim::{clip_grad_norm, learning_rate, sample_eval_pos, AdamState, AdamW};
use crate::params::{init_params, Init};
use crate::prior::{sample_batch, Batch, PriorConfig};
use oswm_infer::config::{Activation, BranchConfig, ModelConfig, Target};
use oswm_rng::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A branch's shape as written in TOML.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BranchSpec {
    /// Hidden width.
    pub width: usize,
    /// Hidden blocks.
    pub depth: usize,
    /// `gelu`, `sigmoid`, `tanh` or `relu`.
    pub activation: String,
    /// Linears carry biases.
    pub bias: bool,
    /// Hidden blocks add the first linear's output.
    pub residual: bool,
}

/// The model's shape as written in TOML; [`ModelSpec::to_config`] checks it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    /// Transformer width.
    pub emsize: usize,
    /// Attention heads.
    pub nhead: usize,
    /// Transformer layers.
    pub nlayers: usize,
    /// Feed-forward width.
    pub nhid: usize,
    /// Encoder branches.
    pub encoder: BranchSpec,
    /// Decoder branches.
    pub decoder: BranchSpec,
    /// What the state outputs predict: `next_state` (the paper) or `delta` (`s' - s`).
    #[serde(default = "d_target")]
    pub target: String,
}

fn d_target() -> String {
    Target::NextState.name().to_string()
}

impl ModelSpec {
    /// The engine's configuration for this shape, with the prior's slot counts.
    pub fn to_config(&self, prior: &PriorConfig) -> Result<ModelConfig, TrainError> {
        let branch = |b: &BranchSpec| -> Result<BranchConfig, TrainError> {
            Ok(BranchConfig {
                width: b.width,
                depth: b.depth,
                activation: Activation::from_name(&b.activation).ok_or_else(|| {
                    TrainError::Config(format!("unknown activation `{}`", b.activation))
                })?,
                bias: b.bias,
                residual: b.residual,
            })
        };
        let c = ModelConfig {
            max_state_dims: prior.max_state_dims,
            max_action_dims: prior.max_action_dims,
            emsize: self.emsize,
            nhead: self.nhead,
            nlayers: self.nlayers,
            nhid: self.nhid,
            layer_norm_eps: 1e-5,
            encoder: branch(&self.encoder)?,
            decoder: branch(&self.decoder)?,
            target: Target::from_name(&self.target).ok_or_else(|| {
                TrainError::Config(format!(
                    "model.target: unknown target `{}` (next_state or delta)",
                    self.target
                ))
            })?,
        };
        c.validate()
            .map_err(|e| TrainError::Config(format!("model: {e}")))?;
        Ok(c)
    }

    /// SPEC §3's sizes.
    pub fn paper() -> Self {
        ModelSpec {
            emsize: 512,
            nhead: 4,
            nlayers: 6,
            nhid: 1024,
            encoder: BranchSpec {
                width: 512,
                depth: 3,
                activation: "gelu".into(),
                bias: true,
                residual: true,
            },
            decoder: BranchSpec {
                width: 64,
                depth: 2,
                activation: "sigmoid".into(),
                bias: false,
                residual: true,
            },
            target: d_target(),
        }
    }
}

/// A whole training run, as read from `--config`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Seed of the initialisation and of every prior batch.
    pub seed: u64,
    /// Optimiser steps.
    pub steps: u64,
    /// Sequences per step.
    pub batch_size: usize,
    /// Peak learning rate.
    #[serde(default = "d_lr")]
    pub lr: f64,
    /// The learning-rate schedule: `cosine` (the paper's; warm-up over `warmup_fraction`
    /// of each cycle, then cosine decay to 0, cycles split by `restarts`) or `constant`
    /// (warm-up over `warmup_steps`, the peak rate held, then a cosine decay to 0 over the
    /// last `decay_steps`: for a run whose final length is not known in advance, since
    /// raising `steps` only moves the decay, which no step taken so far has reached).
    #[serde(default, skip_serializing_if = "Schedule::is_cosine")]
    pub schedule: Schedule,
    /// Fraction of each schedule cycle spent in linear warm-up (`cosine` schedule).
    #[serde(default = "d_warmup")]
    pub warmup_fraction: f64,
    /// Steps of linear warm-up (`constant` schedule).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub warmup_steps: u64,
    /// Steps of the final cosine decay to 0 (`constant` schedule).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub decay_steps: u64,
    /// Steps at which the learning-rate schedule restarts (SGDR-style warm restarts): a
    /// cycle of warm-up and cosine decay runs from step 0, and from each restart, to the
    /// next restart or to `steps`. A finished run continues under a configuration that
    /// adds a restart at its last step and more steps, as if it had been planned so.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub restarts: Vec<u64>,
    /// AdamW beta1.
    #[serde(default = "d_b1")]
    pub beta1: f64,
    /// AdamW beta2.
    #[serde(default = "d_b2")]
    pub beta2: f64,
    /// AdamW epsilon.
    #[serde(default = "d_eps")]
    pub eps: f64,
    /// AdamW decoupled weight decay (0 in the reference).
    #[serde(default)]
    pub weight_decay: f64,
    /// Global gradient-norm clip.
    #[serde(default = "d_clip")]
    pub clip_norm: f64,
    /// Steps between validation losses.
    pub eval_every: u64,
    /// Sequences of the fixed validation batch.
    pub val_batch_size: usize,
    /// Steps between checkpoints.
    pub checkpoint_every: u64,
    /// The model.
    pub model: ModelSpec,
    /// The prior.
    #[serde(default)]
    pub prior: PriorConfig,
}

/// The shape of the learning rate over a run; see [`TrainConfig::schedule`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Schedule {
    /// Warm-up then cosine decay, per restart cycle (SPEC §4).
    #[default]
    Cosine,
    /// Warm-up, a constant phase, and a cosine decay over the last `decay_steps`.
    Constant,
}

impl Schedule {
    fn is_cosine(&self) -> bool {
        *self == Schedule::Cosine
    }
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

fn d_lr() -> f64 {
    5e-5
}
fn d_warmup() -> f64 {
    0.25
}
fn d_b1() -> f64 {
    0.9
}
fn d_b2() -> f64 {
    0.999
}
fn d_eps() -> f64 {
    1e-8
}
fn d_clip() -> f64 {
    1.0
}

impl TrainConfig {
    /// Parses and checks a TOML configuration.
    pub fn from_toml(text: &str) -> Result<Self, TrainError> {
        let bad = |m: &str| Err(TrainError::Config(m.to_string()));
        let c: TrainConfig = toml::from_str(text).map_err(|e| TrainError::Config(e.to_string()))?;
        c.prior.validate()?;
        c.model.to_config(&c.prior)?;
        if c.steps == 0 || c.batch_size == 0 || c.val_batch_size == 0 {
            return bad("steps, batch_size and val_batch_size must be positive");
        }
        if c.eval_every == 0 || c.checkpoint_every == 0 {
            return bad("eval_every and checkpoint_every must be positive");
        }
        if c.prior.seq_len < 3 {
            return bad("prior.seq_len must be at least 3");
        }
        c.check_ranges()?;
        if c.schedule == Schedule::Constant {
            if !c.restarts.is_empty() {
                return bad("restarts belong to the cosine schedule, not to `constant`");
            }
            if c.warmup_steps.saturating_add(c.decay_steps) > c.steps {
                return bad("warmup_steps + decay_steps must not exceed steps");
            }
        } else if c.warmup_steps != 0 || c.decay_steps != 0 {
            return bad("warmup_steps and decay_steps belong to schedule = \"constant\"");
        }
        let mut last = 0;
        for &r in &c.restarts {
            if r <= last || r >= c.steps {
                return bad("restarts must increase strictly and lie between 0 and steps");
            }
            last = r;
        }
        Ok(c)
    }

    /// Every optimiser value against its range, and the sizes against what a step would
    /// allocate, before anything is allocated.
    fn check_ranges(&self) -> Result<(), TrainError> {
        let fail = |m: String| Err(TrainError::Config(m));
        let finite_in = |key: &str, v: f64, lo: f64, hi: f64, open_lo: bool| {
            let ok = v.is_finite() && v <= hi && if open_lo { v > lo } else { v >= lo };
            if ok {
                Ok(())
            } else {
                let l = if open_lo { "(" } else { "[" };
                Err(TrainError::Config(format!(
                    "{key} = {v} must lie in {l}{lo}, {hi}]"
                )))
            }
        };
        finite_in("lr", self.lr, 0.0, 1.0, true)?;
        finite_in("beta1", self.beta1, 0.0, 1.0 - f64::EPSILON, false)?;
        finite_in("beta2", self.beta2, 0.0, 1.0 - f64::EPSILON, false)?;
        finite_in("eps", self.eps, 0.0, 1.0, true)?;
        finite_in("weight_decay", self.weight_decay, 0.0, 1.0, false)?;
        finite_in("clip_norm", self.clip_norm, 0.0, f64::MAX, true)?;
        finite_in("warmup_fraction", self.warmup_fraction, 0.0, 1.0, false)?;
        for (key, v, max) in [
            ("steps", self.steps, 1u64 << 32),
            ("batch_size", self.batch_size as u64, 4096),
            ("val_batch_size", self.val_batch_size as u64, 4096),
        ] {
            if v > max {
                return fail(format!("{key} = {v} exceeds its limit {max}"));
            }
        }
        // What one sequence's forward keeps for the backward pass, roughly: per layer the
        // attention scores of every head ([n, n] each) and a few [n, E] and [n, nhid]
        // activations. A batch runs one sequence per worker thread.
        let m = &self.model;
        let n = self.prior.seq_len as f64;
        let per_layer = (m.nhead as f64) * n * n + 12.0 * n * (m.emsize + m.nhid) as f64;
        let bytes = 4.0 * m.nlayers as f64 * per_layer;
        let workers = rayon::current_num_threads().min(self.batch_size.max(self.val_batch_size));
        let total = bytes * workers as f64;
        const LIMIT: f64 = 64.0 * (1u64 << 30) as f64;
        if total > LIMIT {
            return fail(format!(
                "a step would keep about {:.1} GiB of activations ({} workers x {:.2} GiB for \
                 sequences of {} tokens): reduce prior.seq_len, the model or the threads",
                total / (1u64 << 30) as f64,
                workers,
                bytes / (1u64 << 30) as f64,
                self.prior.seq_len
            ));
        }
        Ok(())
    }

    /// Learning rate of the update at `step` (0-based): warm-up then cosine decay within
    /// the schedule cycle that holds it, or for the `constant` schedule warm-up, the peak,
    /// then the final decay.
    pub fn learning_rate(&self, step: u64) -> f64 {
        if self.schedule == Schedule::Constant {
            if step < self.warmup_steps {
                return self.lr * step as f64 / self.warmup_steps as f64;
            }
            let decay_start = self.steps - self.decay_steps;
            if step < decay_start {
                return self.lr;
            }
            return learning_rate(self.lr, step - decay_start, self.decay_steps, 0);
        }
        let start = self
            .restarts
            .iter()
            .rev()
            .find(|&&r| r <= step)
            .copied()
            .unwrap_or(0);
        let end = self
            .restarts
            .iter()
            .find(|&&r| r > step)
            .copied()
            .unwrap_or(self.steps);
        let len = end - start;
        let warmup = (len as f64 * self.warmup_fraction).round() as u64;
        learning_rate(self.lr, step - start, len, warmup)
    }

    /// Whether a run trained under `stored` for `taken` steps continues under `self`
    /// exactly as a run of `self` from scratch would: the same configuration except for
    /// `steps` and `restarts`, and the same learning rate at every step already taken.
    pub fn continues(&self, stored: &TrainConfig, taken: u64) -> bool {
        let mut same = stored.clone();
        same.steps = self.steps;
        same.restarts.clone_from(&self.restarts);
        same == *self
            && taken <= self.steps
            && (0..taken).all(|s| stored.learning_rate(s) == self.learning_rate(s))
    }

    /// The TOML text of this configuration.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a TrainConfig always serialises")
    }

    /// The prior batch that update `step` (0-based) trains on: the same for any trainer
    /// of this configuration (the PyTorch one in `python/` draws it through here too).
    pub fn training_batch(&self, target: Target, step: u64) -> Batch {
        sample_batch(&self.prior, target, self.seed, &[step], self.batch_size)
    }

    /// The eval position of update `step`: where its sequences split into context and
    /// queries ([`sample_eval_pos`] on the step's own random stream).
    pub fn eval_pos(&self, step: u64) -> usize {
        sample_eval_pos(
            self.prior.seq_len,
            &mut Rng::new(self.seed, &[POS_STREAM, step]),
        )
    }

    /// The fixed held-out prior batch of the validation loss (at [`validation_eval_pos`]).
    pub fn validation_batch(&self, target: Target) -> Batch {
        sample_batch(
            &self.prior,
            target,
            self.seed,
            &[VAL_STREAM],
            self.val_batch_size,
        )
    }

    /// The optimiser.
    pub fn adamw(&self) -> AdamW {
        AdamW {
            lr: self.lr,
            beta1: self.beta1,
            beta2: self.beta2,
            eps: self.eps,
            weight_decay: self.weight_decay,
        }
    }
}

/// One row of the loss history.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HistoryRow {
    /// Step (1-based: the number of updates taken).
    pub step: u64,
    /// Training loss of that step's batch.
    pub train_loss: f64,
    /// Validation loss, if measured at that step.
    pub val_loss: Option<f64>,
    /// Learning rate used.
    pub lr: f64,
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
}

/// A training run in memory.
pub struct Trainer {
    /// Its configuration.
    pub config: TrainConfig,
    /// The network's structure.
    pub net: Network,
    /// Parameters.
    pub params: Vec<f32>,
    /// Adam state.
    pub adam: AdamState,
    /// Updates taken.
    pub step: u64,
    /// Loss history.
    pub history: Vec<HistoryRow>,
    val_batch: Batch,
}

/// Stream tags of the trainer's random numbers.
const VAL_STREAM: u64 = u64::MAX;
const POS_STREAM: u64 = u64::MAX - 1;

/// Validation eval position: 4/5 of the sequence (800 of 1001).
pub fn validation_eval_pos(seq_len: usize) -> usize {
    (seq_len - 1) * 4 / 5
}

/// Gradient buffers kept across steps: one per sequence of the batch (so that their sum
/// runs in index order, the same for any thread count) and their total. Keeping them
/// avoids mapping and zeroing fresh pages every step.
#[derive(Debug, Clone, Default)]
pub struct Gradients {
    /// The batch gradient, after [`batch_loss`].
    pub total: Vec<f32>,
    per_sequence: Vec<Vec<f32>>,
}

/// Mean loss of a batch at eval position `pos`; with `grad`, also its gradient in
/// `grad.total`.
pub fn batch_loss(
    net: &Network,
    p: &[f32],
    batch: &Batch,
    pos: usize,
    grad: Option<&mut Gradients>,
) -> f64 {
    let t = batch.seq_len;
    let scale = 1.0 / (batch.size * (t - pos) * batch.features) as f32;
    match grad {
        None => (0..batch.size)
            .into_par_iter()
            .map(|b| net.sequence_loss(p, None, batch.x(b), batch.y(b), t, pos, scale))
            .collect::<Vec<f64>>()
            .iter()
            .sum(),
        Some(g) => {
            let n = net.n_params;
            g.per_sequence.resize_with(batch.size, Vec::new);
            let losses: Vec<f64> = g
                .per_sequence
                .par_iter_mut()
                .enumerate()
                .map(|(b, gb)| {
                    gb.clear();
                    gb.resize(n, 0.0);
                    net.sequence_loss(p, Some(gb), batch.x(b), batch.y(b), t, pos, scale)
                })
                .collect();
            g.total.resize(n, 0.0);
            const CHUNK: usize = 1 << 14;
            let per = &g.per_sequence;
            g.total
                .par_chunks_mut(CHUNK)
                .enumerate()
                .for_each(|(c, out)| {
                    let (lo, len) = (c * CHUNK, out.len());
                    out.iter_mut().for_each(|v| *v = 0.0);
                    for gb in per {
                        out.iter_mut()
                            .zip(&gb[lo..lo + len])
                            .for_each(|(a, b)| *a += b);
                    }
                });
            losses.iter().sum()
        }
    }
}

/// Keeps freed memory in the process (glibc): without this, every step's activation
/// buffers are fresh mappings that the kernel zeroes, a third of a paper-size step.
pub fn retain_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator thresholds; any value is valid to pass.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}

impl Trainer {
    /// A fresh run.
    pub fn new(config: TrainConfig) -> Result<Self, TrainError> {
        let mc = config.model.to_config(&config.prior)?;
        let net = Network::new(mc);
        let params = init_params(&net, Init::Reference, config.seed);
        let adam = AdamState::new(net.n_params);
        let val_batch = config.validation_batch(mc.target);
        Ok(Trainer {
            config,
            net,
            params,
            adam,
            step: 0,
            history: Vec::new(),
            val_batch,
        })
    }

    /// Validation loss on the fixed held-out prior batch.
    pub fn validation_loss(&self) -> f64 {
        let pos = validation_eval_pos(self.config.prior.seq_len);
        batch_loss(&self.net, &self.params, &self.val_batch, pos, None)
    }

    /// One optimiser step; returns its history row. A non-finite loss or gradient is an
    /// error and leaves the parameters and the optimiser as they were.
    pub fn train_step(&mut self, grad: &mut Gradients) -> Result<HistoryRow, TrainError> {
        let c = &self.config;
        let batch = c.training_batch(self.net.config.target, self.step);
        let pos = c.eval_pos(self.step);
        let loss = batch_loss(&self.net, &self.params, &batch, pos, Some(grad));
        if !loss.is_finite() {
            return Err(TrainError::NonFiniteLoss { step: self.step });
        }
        let norm = clip_grad_norm(&mut grad.total, c.clip_norm);
        if !norm.is_finite() {
            return Err(TrainError::NonFiniteLoss { step: self.step });
        }
        let lr = c.learning_rate(self.step);
        c.adamw()
            .update(&mut self.params, &grad.total, &mut self.adam, lr);
        self.step += 1;
        let val_loss = (self.step.is_multiple_of(c.eval_every) || self.step == c.steps)
            .then(|| self.validation_loss());
        let row = HistoryRow {
            step: self.step,
            train_loss: loss,
            val_loss,
            lr,
            grad_norm: norm,
        };
        self.history.push(row);
        Ok(row)
    }

    /// The checkpoint's bytes (a safetensors file).
    pub fn checkpoint_bytes(&self) -> Vec<u8> {
        let hist: Vec<f64> = self
            .history
            .iter()
            .flat_map(|h| {
                [
                    h.step as f64,
                    h.train_loss,
                    h.val_loss.unwrap_or(f64::NAN),
                    h.lr,
                    h.grad_norm,
                ]
            })
            .collect();
        let tensors = vec![
            (
                "params".to_string(),
                safetensors::Dtype::F32,
                vec![self.params.len()],
                f32_bytes(&self.params),
            ),
            (
                "adam_m".to_string(),
                safetensors::Dtype::F32,
                vec![self.adam.m.len()],
                f32_bytes(&self.adam.m),
            ),
            (
                "adam_v".to_string(),
                safetensors::Dtype::F32,
                vec![self.adam.v.len()],
                f32_bytes(&self.adam.v),
            ),
            (
                "history".to_string(),
                safetensors::Dtype::F64,
                vec![self.history.len(), 5],
                hist.iter().flat_map(|v| v.to_le_bytes()).collect(),
            ),
        ];
        let meta = vec![
            ("step".to_string(), self.step.to_string()),
            ("adam_t".to_string(), self.adam.t.to_string()),
            ("config".to_string(), self.config.to_toml()),
        ];
        crate::export::safetensors_bytes(&tensors, &meta)
    }

    /// Restores a run from checkpoint bytes; the configuration must equal `config`.
    pub fn from_checkpoint(config: TrainConfig, bytes: &[u8]) -> Result<Self, TrainError> {
        let bad = |m: &str| TrainError::Checkpoint(m.to_string());
        let (_, md) =
            safetensors::SafeTensors::read_metadata(bytes).map_err(|e| bad(&e.to_string()))?;
        let meta = md.metadata().clone().ok_or_else(|| bad("no metadata"))?;
        let stored = TrainConfig::from_toml(meta.get("config").ok_or_else(|| bad("no config"))?)?;
        let step: u64 = meta
            .get("step")
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| bad("step"))?;
        if !config.continues(&stored, step) {
            return Err(TrainError::ConfigMismatch);
        }
        let mut t = Trainer::new(config)?;
        let st = safetensors::SafeTensors::deserialize(bytes).map_err(|e| bad(&e.to_string()))?;
        let read = |name: &str, n: usize| -> Result<Vec<f32>, TrainError> {
            let v = st.tensor(name).map_err(|_| bad(name))?;
            if v.shape() != [n] || v.dtype() != safetensors::Dtype::F32 {
                return Err(bad(name));
            }
            Ok(v.data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect())
        };
        t.params = read("params", t.net.n_params)?;
        t.adam.m = read("adam_m", t.net.n_params)?;
        t.adam.v = read("adam_v", t.net.n_params)?;
        t.step = step;
        t.adam.t = meta
            .get("adam_t")
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| bad("adam_t"))?;
        let h = st.tensor("history").map_err(|_| bad("history"))?;
        let vals: Vec<f64> = h
            .data()
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect();
        t.history = vals
            .chunks_exact(5)
            .map(|r| HistoryRow {
                step: r[0] as u64,
                train_loss: r[1],
                val_loss: (!r[2].is_nan()).then_some(r[2]),
                lr: r[3],
                grad_norm: r[4],
            })
            .collect();
        // The fields must tell one story: one Adam update and one history row a step,
        // the rows numbered 1..=step, the parameters finite.
        if t.adam.t != step {
            return Err(TrainError::Checkpoint(format!(
                "adam_t {} differs from step {step}",
                t.adam.t
            )));
        }
        if t.history.len() as u64 != step
            || t.history
                .iter()
                .enumerate()
                .any(|(i, h)| h.step != i as u64 + 1)
        {
            return Err(TrainError::Checkpoint(format!(
                "the history holds {} rows, not steps 1..={step}",
                t.history.len()
            )));
        }
        if t.params
            .iter()
            .chain(&t.adam.m)
            .chain(&t.adam.v)
            .any(|v| !v.is_finite())
        {
            return Err(bad("params or Adam moments (not finite)"));
        }
        Ok(t)
    }
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Files of a run directory.
pub struct RunDir {
    /// The directory.
    pub dir: PathBuf,
}

impl RunDir {
    /// Checkpoint path.
    pub fn checkpoint(&self) -> PathBuf {
        self.dir.join("checkpoint.safetensors")
    }
    /// Exported model path.
    pub fn model(&self) -> PathBuf {
        self.dir.join("model.safetensors")
    }
    /// Removes the temporary files that a killed trainer's [`write_atomic`] left beside
    /// the run's outputs (`.NAME.tmpPID`). One trainer owns a run directory at a time,
    /// so none of them can belong to a live write.
    fn remove_stale_temporaries(&self) {
        let names = [
            "checkpoint.safetensors",
            "model.safetensors",
            "loss.csv",
            "loss.png",
            "config.toml",
        ];
        let Ok(entries) = std::fs::read_dir(&self.dir) else {
            return;
        };
        for entry in entries.flatten() {
            let file = entry.file_name();
            let file = file.to_string_lossy();
            let stale = names.iter().any(|n| {
                file.strip_prefix(&format!(".{n}.tmp"))
                    .is_some_and(|pid| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
            });
            if stale {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }

    /// Loss curve CSV path.
    pub fn loss_csv(&self) -> PathBuf {
        self.dir.join("loss.csv")
    }
    /// Copy of the configuration.
    pub fn config(&self) -> PathBuf {
        self.dir.join("config.toml")
    }
}

/// The loss history as CSV.
pub fn history_csv(history: &[HistoryRow]) -> String {
    let mut s = String::from("step,train_loss,val_loss,lr,grad_norm\n");
    for h in history {
        let val = h.val_loss.map(|v| format!("{v:.6e}")).unwrap_or_default();
        s.push_str(&format!(
            "{},{:.6e},{},{:.6e},{:.4e}\n",
            h.step, h.train_loss, val, h.lr, h.grad_norm
        ));
    }
    s
}

fn fmt_duration(s: f64) -> String {
    let s = s.max(0.0) as u64;
    format!("{}h{:02}m{:02}s", s / 3600, (s / 60) % 60, s % 60)
}

/// Writes the checkpoint, the CSV and the exported model, each atomically.
pub fn save(t: &Trainer, run: &RunDir, dtype: ExportDtype) -> std::io::Result<()> {
    write_atomic(&run.checkpoint(), &t.checkpoint_bytes())?;
    write_atomic(&run.loss_csv(), history_csv(&t.history).as_bytes())?;
    crate::plot::loss_png(&t.history, &run.dir.join("loss.png"))?;
    export(&t.net, &t.params, dtype, &run.model())
}

/// Runs (or resumes) training into `out`, printing progress to stderr.
pub fn run(
    config: TrainConfig,
    out: &Path,
    resume: bool,
    max_steps_now: Option<u64>,
) -> Result<Trainer, TrainError> {
    let run = RunDir {
        dir: out.to_path_buf(),
    };
    std::fs::create_dir_all(out).map_err(TrainError::io(out))?;
    run.remove_stale_temporaries();
    let mut t = if resume && run.checkpoint().exists() {
        let bytes = std::fs::read(run.checkpoint()).map_err(TrainError::io(run.checkpoint()))?;
        let t = Trainer::from_checkpoint(config, &bytes)?;
        // A kill after the checkpoint but before the export or the curves leaves those
        // at an older step: the checkpoint is the truth, so write them again from it.
        save(&t, &run, ExportDtype::F32).map_err(TrainError::io(out))?;
        t
    } else {
        if !resume && run.checkpoint().exists() {
            return Err(TrainError::RunExists(out.to_path_buf()));
        }
        Trainer::new(config)?
    };
    write_atomic(&run.config(), t.config.to_toml().as_bytes())
        .map_err(TrainError::io(run.config()))?;
    let tty = std::io::stderr().is_terminal();
    let total = t.config.steps;
    let start_step = t.step;
    let stop_at = max_steps_now.map_or(total, |m| (start_step + m).min(total));
    note(&format!(
        "training {} parameters, batch {} x {}, steps {}..{} of {}\n",
        t.net.n_params, t.config.batch_size, t.config.prior.seq_len, start_step, stop_at, total
    ));
    let started = Instant::now();
    retain_freed_memory();
    let mut grad = Gradients::default();
    let mut last_val = t.history.iter().rev().find_map(|h| h.val_loss);
    while t.step < stop_at {
        let row = t.train_step(&mut grad)?;
        if let Some(v) = row.val_loss {
            last_val = Some(v);
        }
        let done = (t.step - start_step) as f64;
        let rate = done / started.elapsed().as_secs_f64();
        let eta = (total - t.step) as f64 / rate;
        let val = last_val.map_or("-".to_string(), |v| format!("{v:.4}"));
        let width = 30usize;
        let filled = (width as u64 * t.step / total) as usize;
        let bar: String = "#".repeat(filled) + &".".repeat(width - filled);
        let line = format!(
            "[{bar}] {}/{} loss {:.4} val {val} lr {:.2e} {:.3} steps/s ETA {}",
            t.step,
            total,
            row.train_loss,
            row.lr,
            rate,
            fmt_duration(eta)
        );
        if tty {
            note(&format!("\r{line}"));
        } else if row.val_loss.is_some() || t.step % 10 == 0 {
            note(&format!("{line}\n"));
        }
        if t.step % t.config.checkpoint_every == 0 || t.step == stop_at {
            save(&t, &run, ExportDtype::F32).map_err(TrainError::io(out))?;
        }
    }
    if tty {
        note("\n");
    }
    Ok(t)
}

/// Progress on stderr, best effort: a closed or full stderr must not stop (or panic) a
/// training run, and there is nowhere else to report it.
fn note(text: &str) {
    use std::io::Write;
    let _ = std::io::stderr().write_all(text.as_bytes());
}
