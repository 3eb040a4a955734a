//! Fine-tuning a pretrained OSWM on the real transitions of its own context: the prior's
//! knowledge as the starting point, a few hundred AdamW steps of the PFN loss on the data
//! at hand, and a pull back towards the pretrained weights.
//!
//! Every step splits the training transitions at random into a context part and a query
//! part (the eval-position sampler of docs/design.md §4 on the transitions' count), normalised with
//! the statistics of the whole context as the engine normalises at inference, and
//! minimises the query part's MSE. A fixed share of the transitions is held out of every
//! split: its loss, with all training transitions as context, shows overfitting (it rises
//! while the training loss falls) and picks the parameters returned (the best held-out
//! loss seen, the pretrained ones included).

use crate::error::TrainError;
use crate::network::Network;
use crate::optim::sample_eval_pos;
use crate::prior::Batch;
use crate::train::{batch_loss, Gradients};
use oswm_infer::baseline::SlotLayout;
use oswm_infer::config::TensorModule;
use oswm_infer::context::{layout_x, layout_y};
use oswm_infer::{Baseline, FeatureStats, Transitions};
use oswm_optim::{clip_grad_norm, Adam, AdamState};
use oswm_rng::Rng;
use std::time::Instant;

/// Which parameters fine-tuning may change; the others keep their pretrained values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trainable {
    /// Every tensor.
    All,
    /// The last transformer layer and both decoders.
    LastLayer,
    /// The decoders only.
    Decoders,
}

impl Trainable {
    /// Parses `all`, `last-layer` or `decoders`.
    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "all" => Some(Trainable::All),
            "last-layer" => Some(Trainable::LastLayer),
            "decoders" => Some(Trainable::Decoders),
            _ => None,
        }
    }

    /// The name [`Trainable::from_name`] parses.
    pub fn name(self) -> &'static str {
        match self {
            Trainable::All => "all",
            Trainable::LastLayer => "last-layer",
            Trainable::Decoders => "decoders",
        }
    }

    /// Whether a tensor of `module`, in a model with `nlayers` layers, is trained.
    fn trains(self, module: TensorModule, nlayers: usize) -> bool {
        match (self, module) {
            (Trainable::All, _) | (_, TensorModule::Decoder) => true,
            (Trainable::LastLayer, TensorModule::Layer(l)) => l + 1 == nlayers,
            _ => false,
        }
    }
}

/// How to fine-tune.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FinetuneOptions {
    /// At most this many AdamW steps.
    pub steps: u64,
    /// Wall-clock budget in seconds; no step starts after it is spent.
    pub seconds: f64,
    /// AdamW learning rate (constant).
    pub lr: f64,
    /// Strength λ of the pull towards the pretrained weights θ₀: after each update
    /// θ ← θ₀ + (θ − θ₀) / (1 + lr·λ), the proximal step of (λ/2)‖θ − θ₀‖². 0 is none;
    /// infinity keeps θ₀.
    pub l2_to_start: f64,
    /// Which tensors train.
    pub trainable: Trainable,
    /// Random context/query splits per step (one gradient each, summed in order).
    pub splits_per_step: usize,
    /// Transitions per split at most: a split draws this many of the training
    /// transitions at random (all when there are fewer), so a step's cost stays bounded
    /// (attention is quadratic in it) for large contexts.
    pub split_rows: usize,
    /// Share of the transitions held out of training to measure overfitting and pick the
    /// returned parameters; 0 trains on all and returns the last step's parameters.
    pub holdout_fraction: f64,
    /// Steps between held-out losses.
    pub eval_every: u64,
    /// Seed of the split and of every step's permutation.
    pub seed: u64,
}

impl Default for FinetuneOptions {
    fn default() -> Self {
        FinetuneOptions {
            steps: 300,
            seconds: 15.0,
            lr: 1e-4,
            l2_to_start: 0.0,
            trainable: Trainable::All,
            splits_per_step: 2,
            split_rows: 256,
            holdout_fraction: 0.1,
            eval_every: 10,
            seed: 0,
        }
    }
}

impl FinetuneOptions {
    /// Checks every value against its range.
    pub fn validate(&self) -> Result<(), TrainError> {
        let bad = |m: &str| Err(TrainError::Config(format!("fine-tuning: {m}")));
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad("lr must be positive and finite");
        }
        if self.l2_to_start.is_nan() || self.l2_to_start < 0.0 {
            return bad("l2_to_start must be 0 or more (infinity keeps the pretrained weights)");
        }
        if self.seconds.is_nan() || self.seconds < 0.0 {
            return bad("seconds must be 0 or more");
        }
        if self.splits_per_step == 0 || self.splits_per_step > 64 {
            return bad("splits_per_step must lie in 1..=64");
        }
        if !(8..=100_000).contains(&self.split_rows) {
            return bad("split_rows must lie in 8..=100000");
        }
        if !(0.0..0.5).contains(&self.holdout_fraction) {
            return bad("holdout_fraction must lie in [0, 0.5)");
        }
        if self.eval_every == 0 {
            return bad("eval_every must be positive");
        }
        Ok(())
    }
}

/// One row of the fine-tuning history.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FinetuneRow {
    /// Updates taken (0: the pretrained weights).
    pub step: u64,
    /// Mean query loss of the step's splits (normalised MSE), before its update; NaN at 0.
    pub train_loss: f64,
    /// Held-out loss after `step` updates, where measured.
    pub holdout_loss: Option<f64>,
    /// Seconds since the start.
    pub seconds: f64,
}

/// What a fine-tuning run did.
#[derive(Debug, Clone, PartialEq)]
pub struct FinetuneReport {
    /// Transitions fine-tuned on (training and held-out).
    pub transitions: usize,
    /// Of these, held out.
    pub held_out: usize,
    /// Updates taken.
    pub steps: u64,
    /// The step whose parameters are returned.
    pub best_step: u64,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Every step's row.
    pub history: Vec<FinetuneRow>,
}

impl FinetuneReport {
    /// Metadata entries for the fine-tuned model file.
    pub fn metadata(&self, opts: &FinetuneOptions) -> Vec<(String, String)> {
        let mut m = vec![
            ("oswm.finetuned".to_string(), "true".to_string()),
            (
                "oswm.finetune_transitions".to_string(),
                self.transitions.to_string(),
            ),
            ("oswm.finetune_steps".to_string(), self.steps.to_string()),
            (
                "oswm.finetune_best_step".to_string(),
                self.best_step.to_string(),
            ),
            ("oswm.finetune_lr".to_string(), format!("{:e}", opts.lr)),
            (
                "oswm.finetune_l2_to_start".to_string(),
                format!("{:e}", opts.l2_to_start),
            ),
            (
                "oswm.finetune_trainable".to_string(),
                opts.trainable.name().to_string(),
            ),
            ("oswm.finetune_seed".to_string(), opts.seed.to_string()),
        ];
        m.sort();
        m
    }
}

/// The transitions laid out as the engine lays out a context (`x`, `y` rows, `[n, f]`),
/// normalised with the statistics of all of them; with a closed-form baseline the targets
/// are the residuals of its fit on all of them, as the engine encodes that context (for
/// `auto`, the basis the engine chooses for it with the starting parameters).
fn normalised_rows(
    net: &Network,
    start: &[f32],
    tr: &Transitions,
) -> Result<(Vec<f32>, Vec<f32>), TrainError> {
    let c = net.config;
    let (n, f) = (tr.len(), c.features());
    let mut x = vec![0.0; n * f];
    let mut y = vec![0.0; n * f];
    for i in 0..n {
        layout_x(&c, tr.state(i), tr.action(i), &mut x[i * f..(i + 1) * f]);
        let yr = &mut y[i * f..(i + 1) * f];
        layout_y(&c, tr.state(i), tr.next_state(i), tr.reward(i), yr);
    }
    let xs = FeatureStats::from_rows(&x, n, f);
    xs.normalise_rows(&mut x);
    let bases = match c.baseline.fixed() {
        Some(b) => vec![b; tr.state_dims() + 1],
        None => {
            let bytes = crate::export::to_safetensors(net, start, crate::export::ExportDtype::F32);
            let model = oswm_infer::Model::from_safetensors(&bytes)
                .map_err(|e| TrainError::Config(format!("the model to fine-tune: {e}")))?;
            oswm_infer::Context::choose_bases(&model, tr)
                .map_err(|e| TrainError::Config(format!("the context to fine-tune on: {e}")))?
        }
    };
    let layout = SlotLayout::new(&c, tr.state_dims(), tr.action_space());
    let fit = Baseline::fit_each(&bases, &layout, &xs, (&x, &y, n));
    let ys = fit.residuals(&x, &mut y, n, f);
    ys.normalise_rows(&mut y);
    Ok((x, y))
}

/// A batch of sequences, each the rows `order[k]` of `x`, `y` in that order.
fn gather(x: &[f32], y: &[f32], f: usize, orders: &[Vec<usize>]) -> Batch {
    let t = orders[0].len();
    let mut b = Batch {
        size: orders.len(),
        seq_len: t,
        features: f,
        x: Vec::with_capacity(orders.len() * t * f),
        y: Vec::with_capacity(orders.len() * t * f),
    };
    for order in orders {
        for &r in order {
            b.x.extend_from_slice(&x[r * f..(r + 1) * f]);
            b.y.extend_from_slice(&y[r * f..(r + 1) * f]);
        }
    }
    b
}

/// Fine-tunes `start` (parameters of `net`) on `tr`; returns the chosen parameters and the
/// report. `progress` sees every row as it is made. Deterministic per seed for any thread
/// count, but the time budget may end it at another step on another run.
pub fn finetune(
    net: &Network,
    start: &[f32],
    tr: &Transitions,
    opts: &FinetuneOptions,
    progress: &mut dyn FnMut(&FinetuneRow),
) -> Result<(Vec<f32>, FinetuneReport), TrainError> {
    opts.validate()?;
    let n = tr.len();
    let held_out = (n as f64 * opts.holdout_fraction).round() as usize;
    if n - held_out < 8 {
        return Err(TrainError::Config(format!(
            "fine-tuning needs at least 8 training transitions, found {} of {n}",
            n - held_out
        )));
    }
    let f = net.config.features();
    let (x, y) = normalised_rows(net, start, tr)?;
    let mut split = Rng::new(opts.seed, &[0]).permutation(n);
    let holdout: Vec<usize> = split.split_off(n - held_out);
    let train = split;
    let holdout_batch = (held_out > 0).then(|| {
        let mut order = train.clone();
        order.extend_from_slice(&holdout);
        gather(&x, &y, f, &[order])
    });
    let holdout_loss = |p: &[f32]| {
        holdout_batch
            .as_ref()
            .map(|b| batch_loss(net, p, b, train.len(), None))
    };

    let trained: Vec<(usize, usize)> = net
        .layout
        .iter()
        .enumerate()
        .filter(|(_, s)| opts.trainable.trains(s.module, net.config.nlayers))
        .map(|(i, s)| (net.offsets[i], net.offsets[i] + s.numel()))
        .collect();
    let adamw = Adam {
        lr: opts.lr,
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
        weight_decay: 0.0,
    };
    let started = Instant::now();
    let mut params = start.to_vec();
    let start_loss = holdout_loss(&params);
    let mut best = (start_loss.unwrap_or(f64::INFINITY), 0u64);
    let mut best_params = params.clone();
    let first = FinetuneRow {
        step: 0,
        train_loss: f64::NAN,
        holdout_loss: start_loss,
        seconds: started.elapsed().as_secs_f64(),
    };
    progress(&first);
    let mut history = vec![first];
    let mut adam = AdamState::new(net.n_params);
    let mut grad = Gradients::default();
    // [n_params] the gradient of the trained tensors only.
    let mut masked = vec![0.0f32; net.n_params];
    let mut step = 0u64;
    while step < opts.steps && started.elapsed().as_secs_f64() < opts.seconds {
        let mut rng = Rng::new(opts.seed, &[1, step]);
        let rows = train.len().min(opts.split_rows);
        let pos = sample_eval_pos(rows, &mut rng);
        let orders: Vec<Vec<usize>> = (0..opts.splits_per_step)
            .map(|_| {
                let perm = rng.permutation(train.len());
                perm[..rows].iter().map(|&i| train[i]).collect()
            })
            .collect();
        let batch = gather(&x, &y, f, &orders);
        let loss = batch_loss(net, &params, &batch, pos, Some(&mut grad));
        if !loss.is_finite() {
            return Err(TrainError::FinetuneDiverged { step });
        }
        masked.iter_mut().for_each(|g| *g = 0.0);
        for &(lo, hi) in &trained {
            masked[lo..hi].copy_from_slice(&grad.total[lo..hi]);
        }
        clip_grad_norm(&mut masked, 1.0);
        adamw.update(&mut params, &masked, &mut adam, opts.lr);
        if opts.l2_to_start.is_infinite() {
            // The limit of the proximal step: the pretrained weights, exactly.
            params.copy_from_slice(start);
        } else if opts.l2_to_start > 0.0 {
            let shrink = (1.0 / (1.0 + opts.lr * opts.l2_to_start)) as f32;
            for (p, s) in params.iter_mut().zip(start) {
                *p = s + (*p - s) * shrink;
            }
        }
        step += 1;
        let measure = step.is_multiple_of(opts.eval_every) || step == opts.steps;
        let h = if measure { holdout_loss(&params) } else { None };
        if let Some(v) = h {
            if v < best.0 {
                best = (v, step);
                best_params.copy_from_slice(&params);
            }
        }
        let row = FinetuneRow {
            step,
            train_loss: loss,
            holdout_loss: h,
            seconds: started.elapsed().as_secs_f64(),
        };
        progress(&row);
        history.push(row);
    }
    if let Some(last) = history.last_mut().filter(|r| r.holdout_loss.is_none()) {
        // The budget ended between two measurements: measure the last parameters too.
        if let Some(v) = holdout_loss(&params) {
            last.holdout_loss = Some(v);
            if v < best.0 {
                best = (v, step);
                best_params.copy_from_slice(&params);
            }
        }
    }
    let chosen = if held_out > 0 {
        best_params
    } else {
        best.1 = step;
        params
    };
    Ok((
        chosen,
        FinetuneReport {
            transitions: n,
            held_out,
            steps: step,
            best_step: best.1,
            seconds: started.elapsed().as_secs_f64(),
            history,
        },
    ))
}
