//! AdamW, the global gradient-norm clip, the learning-rate schedule and the eval-position
//! sampler of SPEC §4.

use oswm_rng::Rng;

/// AdamW hyperparameters. SPEC §4: lr 5e-5, betas (0.9, 0.999), eps 1e-8 and weight decay
/// 0 (several libraries default to 0.01).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamW {
    /// Peak learning rate.
    pub lr: f64,
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Denominator epsilon.
    pub eps: f64,
    /// Decoupled weight decay.
    pub weight_decay: f64,
}

/// The optimiser's state: both moments and the number of updates taken.
#[derive(Debug, Clone, PartialEq)]
pub struct AdamState {
    /// First moments.
    pub m: Vec<f32>,
    /// Second moments.
    pub v: Vec<f32>,
    /// Updates taken.
    pub t: u64,
}

impl AdamState {
    /// Zero moments for `n` parameters.
    pub fn new(n: usize) -> Self {
        AdamState {
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
        }
    }
}

impl AdamW {
    /// One update of `params` with gradient `grad` at learning rate `lr`.
    pub fn update(&self, params: &mut [f32], grad: &[f32], st: &mut AdamState, lr: f64) {
        st.t += 1;
        let (b1, b2) = (self.beta1 as f32, self.beta2 as f32);
        let bc1 = 1.0 - self.beta1.powi(st.t as i32);
        let bc2 = 1.0 - self.beta2.powi(st.t as i32);
        let step = (lr / bc1) as f32;
        let inv_bc2_sqrt = (1.0 / bc2.sqrt()) as f32;
        let decay = (1.0 - lr * self.weight_decay) as f32;
        let eps = self.eps as f32;
        for (((p, g), m), v) in params
            .iter_mut()
            .zip(grad)
            .zip(st.m.iter_mut())
            .zip(st.v.iter_mut())
        {
            *p *= decay;
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            *p -= step * *m / (v.sqrt() * inv_bc2_sqrt + eps);
        }
    }
}

/// Scales `grad` so that its global L2 norm is at most `max_norm`; returns the norm before.
pub fn clip_grad_norm(grad: &mut [f32], max_norm: f64) -> f64 {
    let norm = grad
        .iter()
        .map(|g| (*g as f64) * (*g as f64))
        .sum::<f64>()
        .sqrt();
    if norm > max_norm {
        let s = (max_norm / (norm + 1e-6)) as f32;
        grad.iter_mut().for_each(|g| *g *= s);
    }
    norm
}

/// Learning rate at `step` (0-based) of `total`: linear warm-up over `warmup` steps, then
/// cosine decay to 0 (the shape of `get_cosine_schedule_with_warmup`).
pub fn learning_rate(peak: f64, step: u64, total: u64, warmup: u64) -> f64 {
    if step < warmup {
        return peak * step as f64 / warmup.max(1) as f64;
    }
    let progress = (step - warmup) as f64 / (total - warmup).max(1) as f64;
    peak * 0.5 * (1.0 + (std::f64::consts::PI * progress.min(1.0)).cos())
}

/// Draws the eval position for sequences of `seq_len` tokens: from `[lo, hi)` with
/// `lo = (seq_len - 1) / 2` and `hi = seq_len - 1` (500..1000 for 1001 tokens), position
/// `lo + i` with weight `1 / (hi - lo - i)^0.4`, which favours large contexts.
pub fn sample_eval_pos(seq_len: usize, rng: &mut Rng) -> usize {
    let lo = (seq_len - 1) / 2;
    let hi = seq_len - 1;
    let n = hi - lo;
    let w = |i: usize| 1.0 / ((n - i) as f64).powf(0.4);
    let total: f64 = (0..n).map(w).sum();
    let mut u = rng.uniform() * total;
    for i in 0..n {
        u -= w(i);
        if u < 0.0 {
            return lo + i;
        }
    }
    hi - 1
}
