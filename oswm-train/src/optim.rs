//! The learning-rate schedule and the eval-position sampler of docs/design.md §4 (AdamW and the
//! gradient-norm clip are `oswm-optim`'s, shared with PPO and the baselines).

use oswm_rng::Rng;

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
/// Draws an eval position log-uniform in `[min, seq_len - 1)`: contexts of every order of
/// magnitude from `min` rows, for a model that must also predict from short contexts.
pub fn sample_log_uniform_eval_pos(min: usize, seq_len: usize, rng: &mut Rng) -> usize {
    let hi = seq_len - 1;
    let (lo, span) = ((min as f64).ln(), (hi as f64).ln() - (min as f64).ln());
    let pos = (lo + rng.uniform() * span).exp().floor() as usize;
    pos.clamp(min, hi - 1)
}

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
