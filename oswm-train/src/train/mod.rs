//! PFN-style training (docs/design.md §4): every step samples a fresh prior batch and an eval
//! position, and minimises the MSE of the query tokens. Checkpoints hold everything a
//! resumed run needs to continue bit for bit: the parameters, both Adam moments, the step
//! and the loss history; the random state is a pure function of the seed and the step.
//!
//! By concern: the TOML schema and the schedule (`config.rs`), the step (here), the
//! checkpoint codec (`checkpoint.rs`), the run directory with its CSV, plots and progress
//! line (`run_dir.rs`).

use crate::error::TrainError;
use crate::export::{export, ExportDtype};
use crate::network::Network;
use crate::optim::{learning_rate, sample_eval_pos, sample_log_uniform_eval_pos};
use crate::params::{init_params, Init};
use crate::prior::{sample_batch_with, Batch, PriorConfig, Targets};
use oswm_files::write_atomic;
use oswm_infer::config::{Activation, BranchConfig, ModelConfig, Target};
use oswm_infer::BaselineMode;
use oswm_matmul::MatmulPath;
use oswm_optim::{clip_grad_norm, Adam, AdamState};
use oswm_rng::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

mod checkpoint;
mod config;
mod distill;
mod run_dir;

pub use config::*;
pub use distill::*;
pub use run_dir::*;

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
    pub adam: AdamState<f32>,
    /// Updates taken.
    pub step: u64,
    /// Loss history.
    pub history: Vec<HistoryRow>,
    val_batch: Batch,
    teacher: Option<Teacher>,
}

/// Stream tags of the trainer's random numbers.
const VAL_STREAM: u64 = u64::MAX;
const POS_STREAM: u64 = u64::MAX - 1;

/// Validation eval position: 4/5 of the sequence (800 of 1001).
pub fn validation_eval_pos(seq_len: usize) -> usize {
    (seq_len - 1) * 4 / 5
}

/// Gradient buffers kept across steps: one per [`SEQUENCES_PER_BUFFER`] sequences of the
/// batch (each group accumulated in index order, the groups summed in index order: the
/// same for any thread count) and their total. Keeping them avoids mapping and zeroing
/// fresh pages every step.
#[derive(Debug, Clone, Default)]
pub struct Gradients {
    /// The batch gradient, after [`batch_loss`].
    pub total: Vec<f32>,
    /// `[groups][n_params]`: the products of the weight gradients accumulate into these,
    /// so they start on cache lines (`oswm_matmul::aligned`).
    per_group: Vec<oswm_matmul::Aligned<f32>>,
}

/// Sequences whose gradients accumulate into one buffer, one after the other. A buffer
/// per sequence made every step zero and then sum `batch` copies of the gradient (8 x 64
/// MB at the paper's size, 5 % of its bf16 step in `memset` and the sum); two a buffer
/// halve that and still leave 4 tasks for a batch of 8.
pub const SEQUENCES_PER_BUFFER: usize = 2;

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
    let p = &net.prepare(p);
    match grad {
        None => (0..batch.size)
            .into_par_iter()
            .map(|b| net.sequence_loss(p, None, (batch.x(b), batch.y(b)), t, pos, scale))
            .collect::<Vec<f64>>()
            .iter()
            .sum(),
        Some(g) => {
            let n = net.n_params;
            let groups = batch.size.div_ceil(SEQUENCES_PER_BUFFER);
            g.per_group.resize_with(groups, Default::default);
            let losses: Vec<Vec<f64>> = g
                .per_group
                .par_iter_mut()
                .enumerate()
                .map(|(j, gb)| {
                    gb.zeroed(n);
                    let first = j * SEQUENCES_PER_BUFFER;
                    (first..(first + SEQUENCES_PER_BUFFER).min(batch.size))
                        .map(|b| {
                            let seq = (batch.x(b), batch.y(b));
                            net.sequence_loss(p, Some(gb), seq, t, pos, scale)
                        })
                        .collect()
                })
                .collect();
            g.total.resize(n, 0.0);
            const CHUNK: usize = 1 << 14;
            let per = &g.per_group;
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
            losses.iter().flatten().sum()
        }
    }
}

/// Keeps freed memory in the process (glibc): without this, every step's activation
/// buffers are fresh mappings that the kernel zeroes, a third of a paper-size step.
/// One arena for all threads, because the worker threads' own arenas are heaps of at
/// most 64 MB that glibc unmaps when they empty, whatever the thresholds say: with them a
/// paper-size bf16 step spent a tenth of its time in page faults (`perf record` on the
/// `train_step` bench).
pub fn retain_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator thresholds; any value is valid to pass.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
        libc::mallopt(libc::M_ARENA_MAX, 1);
    }
}

impl Trainer {
    /// A fresh run: randomly initialised, or warm-started from `config.init_from`.
    pub fn new(config: TrainConfig) -> Result<Self, TrainError> {
        let mut t = Self::initialised(config)?;
        if let Some(path) = t.config.init_from.clone() {
            let bytes = std::fs::read(&path).map_err(|source| TrainError::Io {
                path: path.clone().into(),
                source,
            })?;
            t.params = checkpoint::warm_start_params(&t, &bytes).map_err(|e| match e {
                TrainError::Checkpoint(m) => TrainError::Checkpoint(format!("{path}: {m}")),
                other => other,
            })?;
        }
        Ok(t)
    }

    /// A run at step 0 with random parameters (what [`Trainer::new`] and
    /// [`Trainer::from_checkpoint`] start from).
    fn initialised(config: TrainConfig) -> Result<Self, TrainError> {
        let mc = config.model.to_config(&config.prior)?;
        let mut net = Network::new(mc);
        net.matmul = config.matmul.path()?;
        let params = init_params(&net, Init::Reference, config.seed);
        let adam = AdamState::new(net.n_params);
        let val_batch = config.validation_batch(mc.target);
        let teacher = match &config.distill {
            Some(spec) => Some(Teacher::load(spec, &config)?),
            None => None,
        };
        Ok(Trainer {
            config,
            net,
            params,
            adam,
            step: 0,
            history: Vec::new(),
            val_batch,
            teacher,
        })
    }

    /// Validation loss on the fixed held-out prior batch, with f32 products whatever the
    /// training path, so that pieces of a run on different machines plot one curve.
    pub fn validation_loss(&self) -> f64 {
        let pos = validation_eval_pos(self.config.prior.seq_len);
        let mut net = self.net.clone();
        net.matmul = MatmulPath::F32;
        batch_loss(&net, &self.params, &self.val_batch, pos, None)
    }

    /// One optimiser step; returns its history row. A non-finite loss or gradient is an
    /// error and leaves the parameters and the optimiser as they were.
    pub fn train_step(&mut self, grad: &mut Gradients) -> Result<HistoryRow, TrainError> {
        let c = &self.config;
        let mut batch = c.training_batch(self.net.config.target, self.step);
        let pos = c.eval_pos(self.step);
        if let Some(teacher) = &self.teacher {
            teacher.mix_into(&mut batch, pos);
        }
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
}
