//! The training configuration as TOML: the model's shape, the prior, the optimiser, the
//! learning-rate schedule and their range checks.

use super::*;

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
    /// The closed-form baseline whose residuals the model learns: `none` (the paper),
    /// `linear`, `quadratic`, or `auto` (each sequence one of the three, drawn); the
    /// exported model names it (`oswm.baseline`), so contexts are encoded with it.
    #[serde(default = "d_baseline")]
    pub baseline: String,
}

fn d_baseline() -> String {
    BaselineMode::None.name().to_string()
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
            baseline: BaselineMode::from_name(&self.baseline).ok_or_else(|| {
                TrainError::Config(format!(
                    "model.baseline: unknown baseline `{}` (none, linear, quadratic or auto)",
                    self.baseline
                ))
            })?,
        };
        c.validate()
            .map_err(|e| TrainError::Config(format!("model: {e}")))?;
        Ok(c)
    }

    /// docs/design.md §3's sizes.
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
            baseline: d_baseline(),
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
    /// The precision of the matrix products: `auto` (bf16 inputs with f32 accumulation
    /// where the CPU has AMX-BF16, else f32), `f32`, or `bf16` (AMX-BF16, else
    /// AVX512-BF16, refused on a CPU with neither). `auto` passes over AVX512-BF16 alone
    /// because `vdpbf16ps` issues once a cycle where f32 FMAs issue twice: on the Xeon it
    /// was measured on, it multiplies at 0.6x the f32 path (`train_step` bench, `matmul`). Parameters, gradients, Adam state and the validation loss are
    /// f32 whatever it says, and a run may change it between pieces.
    #[serde(default, skip_serializing_if = "Precision::is_auto")]
    pub matmul: Precision,
    /// A checkpoint of another run (its `checkpoint.safetensors`, a path relative to the
    /// working directory), or a model file with f32 weights (an export), whose parameters
    /// start this run instead of a random initialisation: a warm start, so that a model trained long on one prior can go on
    /// learning under a changed one. Its model and feature sizes must be this run's; the
    /// optimiser state starts fresh (Adam's moments at zero, this run's own schedule and
    /// warm-up). Read once, when the run starts; resuming reads only this run's checkpoint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_from: Option<String>,
    /// The shortest context a training sequence may have. Absent: the paper's eval
    /// positions, from half the sequence to its end (contexts of 500-999 rows for 1,001
    /// tokens), so short contexts are never trained. Set: each step's eval position is
    /// drawn log-uniform from this many rows to the sequence's end, so that a context of
    /// 20 rows is trained about as often as one of 200 or 1,000.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_context_rows: Option<usize>,
    /// A teacher whose predictions the query targets are mixed with (`distill.rs`);
    /// absent: the prior's targets alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distill: Option<DistillSpec>,
    /// The model.
    pub model: ModelSpec,
    /// The prior.
    #[serde(default)]
    pub prior: PriorConfig,
}

/// The most bytes a training run may plan to allocate.
pub const MEMORY_LIMIT: u64 = 64 << 30;

/// The bytes a training run allocates, by what holds them ([`TrainConfig::memory_estimate`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrainMemory {
    /// Parameters, gradients and the two Adam moments.
    pub parameters: u64,
    /// What the forward passes keep for the backward passes, all worker threads.
    pub activations: u64,
    /// The prior batches of a step and of validation (inputs and targets).
    pub batches: u64,
}

impl TrainMemory {
    /// All of it.
    pub fn total(&self) -> u64 {
        self.parameters
            .saturating_add(self.activations)
            .saturating_add(self.batches)
    }

    /// The parts, for a message: `parameters and Adam 1.2 GiB, activations ..., batches ...`.
    pub fn parts(&self) -> String {
        format!(
            "parameters and Adam state {}, activations {}, prior batches {}",
            gib(self.parameters),
            gib(self.activations),
            gib(self.batches)
        )
    }
}

/// Bytes as GiB with two decimals.
pub fn gib(bytes: u64) -> String {
    format!("{:.2} GiB", bytes as f64 / (1u64 << 30) as f64)
}

/// What [`TrainConfig::matmul`] asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// bf16 on AMX where the CPU has it, f32 elsewhere.
    #[default]
    Auto,
    /// f32 everywhere.
    F32,
    /// bf16, or an error.
    Bf16,
}

impl Precision {
    fn is_auto(&self) -> bool {
        *self == Precision::Auto
    }

    /// Parses `auto`, `f32` or `bf16`.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "auto" => Some(Precision::Auto),
            "f32" => Some(Precision::F32),
            "bf16" => Some(Precision::Bf16),
            _ => None,
        }
    }

    /// The path this machine runs for it.
    pub fn path(self) -> Result<MatmulPath, TrainError> {
        match self {
            Precision::F32 => Ok(MatmulPath::F32),
            Precision::Auto if MatmulPath::AmxBf16.available() => Ok(MatmulPath::AmxBf16),
            Precision::Auto => Ok(MatmulPath::F32),
            Precision::Bf16 => MatmulPath::fastest_bf16().ok_or_else(|| {
                TrainError::Config(
                    "matmul = \"bf16\": this CPU has neither AMX-BF16 nor AVX512-BF16 (use auto or f32)"
                        .into(),
                )
            }),
        }
    }
}

/// The shape of the learning rate over a run; see [`TrainConfig::schedule`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Schedule {
    /// Warm-up then cosine decay, per restart cycle (docs/design.md §4).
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
        let c: TrainConfig = toml::from_str(text).map_err(|e| TrainError::toml(text, &e))?;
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
        if let Some(m) = c.min_context_rows {
            if m == 0 || m >= c.prior.seq_len - 1 {
                return bad("min_context_rows must lie between 1 and prior.seq_len - 2");
            }
        }
        c.check_ranges()?;
        if let Some(d) = &c.distill {
            d.check()?;
        }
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
        let m = self.memory_estimate()?;
        if m.total() > MEMORY_LIMIT {
            return fail(format!(
                "this configuration would allocate about {} ({}): more than the trainer's \
                 limit of {}; reduce the model, prior.seq_len or the batch",
                gib(m.total()),
                m.parts(),
                gib(MEMORY_LIMIT)
            ));
        }
        Ok(())
    }

    /// What a run of this configuration allocates, estimated from the configuration alone
    /// before anything is: parameters with their gradients and both Adam moments (f32),
    /// the activations one sequence's forward keeps for the backward pass (per layer the
    /// attention scores of every head, `[n, n]` each, and a few `[n, E]` and `[n, nhid]`
    /// rows) times the worker threads, and the prior batches of a step and of validation.
    pub fn memory_estimate(&self) -> Result<TrainMemory, TrainError> {
        let c = self.model.to_config(&self.prior)?;
        let n = self.prior.seq_len as u64;
        let features = (self.prior.max_state_dims + self.prior.max_action_dims) as u64;
        let rows = (self.batch_size + self.val_batch_size) as u64 * n;
        Ok(TrainMemory {
            parameters: (c.parameter_count() as u64).saturating_mul(16),
            activations: self.activation_bytes(&c),
            batches: 4 * 2 * features * rows,
        })
    }

    /// The activations the forward passes of a model of configuration `c` keep on this
    /// run's sequences, all worker threads together (see [`TrainConfig::memory_estimate`]).
    pub fn activation_bytes(&self, c: &ModelConfig) -> u64 {
        let n = self.prior.seq_len as u64;
        let per_layer = (c.nhead as u64)
            .saturating_mul(n.saturating_mul(n))
            .saturating_add(12 * n * (c.emsize + c.nhid) as u64);
        let workers = rayon::current_num_threads().min(self.batch_size.max(self.val_batch_size));
        per_layer.saturating_mul(4 * c.nlayers as u64 * workers as u64)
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
        same.matmul = self.matmul;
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
    ///
    /// With a baseline, each sequence's targets are the residuals of its fit on the
    /// sequence's first [`TrainConfig::eval_pos`] rows: the step's context part.
    pub fn training_batch(&self, target: Target, step: u64) -> Batch {
        let targets = self.targets(target, self.eval_pos(step));
        sample_batch_with(&self.prior, targets, self.seed, &[step], self.batch_size)
    }

    /// The targets of a batch whose context part is its first `context_rows` rows.
    fn targets(&self, target: Target, context_rows: usize) -> Targets {
        Targets {
            target,
            // Checked when the configuration is read (`ModelSpec::to_config`).
            baseline: BaselineMode::from_name(&self.model.baseline).unwrap_or_default(),
            context_rows,
        }
    }

    /// The eval position of update `step`: where its sequences split into context and
    /// queries ([`sample_eval_pos`] on the step's own random stream).
    pub fn eval_pos(&self, step: u64) -> usize {
        let mut rng = Rng::new(self.seed, &[POS_STREAM, step]);
        match self.min_context_rows {
            None => sample_eval_pos(self.prior.seq_len, &mut rng),
            Some(min) => sample_log_uniform_eval_pos(min, self.prior.seq_len, &mut rng),
        }
    }

    /// The fixed held-out prior batch of the validation loss (at [`validation_eval_pos`]).
    pub fn validation_batch(&self, target: Target) -> Batch {
        let targets = self.targets(target, validation_eval_pos(self.prior.seq_len));
        sample_batch_with(
            &self.prior,
            targets,
            self.seed,
            &[VAL_STREAM],
            self.val_batch_size,
        )
    }

    /// The optimiser.
    pub fn adamw(&self) -> Adam {
        Adam {
            lr: self.lr,
            beta1: self.beta1,
            beta2: self.beta2,
            eps: self.eps,
            weight_decay: self.weight_decay,
        }
    }
}
