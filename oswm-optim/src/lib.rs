//! `oswm-optim`: the one Adam update and the one global gradient-norm clip of oswm, in
//! f32 for the trainer (AdamW, docs/design.md §4) and the MLP baselines, in f64 for PPO (as
//! stable-baselines3's torch Adam). One formula for all:
//!
//! `m = b1 m + (1 - b1) g`, `v = b2 v + (1 - b2) g^2`,
//! `p = p (1 - lr wd) - lr (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps)`,
//!
//! with the coefficients computed in the parameters' own type, so that an f64 caller and
//! an f32 caller each get the textbook update in their precision.

use core::ops::{Add, Div, Mul, Sub};

/// The float types the optimiser runs in.
pub trait Float:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self>
{
    /// `v` rounded to this type.
    fn from_f64(v: f64) -> Self;
    /// The value as f64 (exact).
    fn to_f64(self) -> f64;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Integer power.
    fn powi(self, n: i32) -> Self;
}

impl Float for f32 {
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    fn to_f64(self) -> f64 {
        self as f64
    }
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }
    fn powi(self, n: i32) -> Self {
        f32::powi(self, n)
    }
}

impl Float for f64 {
    fn from_f64(v: f64) -> Self {
        v
    }
    fn to_f64(self) -> f64 {
        self
    }
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    fn powi(self, n: i32) -> Self {
        f64::powi(self, n)
    }
}

/// Adam's hyperparameters; `weight_decay` is decoupled (AdamW), 0 for plain Adam.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Adam {
    /// Learning rate (the peak, where a schedule scales it per update).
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

/// Both moments and the number of updates taken.
#[derive(Debug, Clone, PartialEq)]
pub struct AdamState<T> {
    /// First moments.
    pub m: Vec<T>,
    /// Second moments.
    pub v: Vec<T>,
    /// Updates taken.
    pub t: u64,
}

impl<T: Float> AdamState<T> {
    /// Zero moments for `n` parameters.
    pub fn new(n: usize) -> Self {
        AdamState {
            m: vec![T::from_f64(0.0); n],
            v: vec![T::from_f64(0.0); n],
            t: 0,
        }
    }
}

/// The coefficients of one update, for parameters that do not live in one slice.
#[derive(Debug, Clone, Copy)]
pub struct AdamStep<T> {
    b1: T,
    b2: T,
    one_minus_b1: T,
    one_minus_b2: T,
    /// Bias corrections `1 - b^t`.
    c1: T,
    c2: T,
    lr: T,
    eps: T,
    /// `1 - lr * weight_decay`.
    decay: T,
}

impl<T: Float> AdamStep<T> {
    /// Updates one parameter `p` with gradient `g` and its moments `m`, `v`.
    #[inline(always)]
    pub fn apply(&self, p: &mut T, g: T, m: &mut T, v: &mut T) {
        *m = self.b1 * *m + self.one_minus_b1 * g;
        *v = self.b2 * *v + self.one_minus_b2 * g * g;
        *p = *p * self.decay - self.lr * (*m / self.c1) / ((*v / self.c2).sqrt() + self.eps);
    }
}

impl Adam {
    /// Counts the next update in `st` and returns its coefficients at learning rate `lr`.
    pub fn begin<T: Float>(&self, st: &mut AdamState<T>, lr: f64) -> AdamStep<T> {
        st.t += 1;
        let t = i32::try_from(st.t).unwrap_or(i32::MAX);
        let (b1, b2) = (T::from_f64(self.beta1), T::from_f64(self.beta2));
        let one = T::from_f64(1.0);
        AdamStep {
            b1,
            b2,
            one_minus_b1: one - b1,
            one_minus_b2: one - b2,
            c1: one - b1.powi(t),
            c2: one - b2.powi(t),
            lr: T::from_f64(lr),
            eps: T::from_f64(self.eps),
            decay: T::from_f64(1.0 - lr * self.weight_decay),
        }
    }

    /// One update of `params` with gradient `grad` at learning rate `lr`. Panics if the
    /// lengths differ.
    pub fn update<T: Float>(&self, params: &mut [T], grad: &[T], st: &mut AdamState<T>, lr: f64) {
        assert!(
            params.len() == grad.len() && params.len() == st.m.len() && params.len() == st.v.len(),
            "parameters, gradient and moments of different lengths"
        );
        let step = self.begin(st, lr);
        for (((p, g), m), v) in params
            .iter_mut()
            .zip(grad)
            .zip(st.m.iter_mut())
            .zip(st.v.iter_mut())
        {
            step.apply(p, *g, m, v);
        }
    }
}

/// Scales `grad` so that its global L2 norm (summed in f64) is at most `max_norm`;
/// returns the norm before. The squares go into 8 running sums, not one: a single f64
/// chain waits on each addition's latency (16M of them a step at the paper's size).
pub fn clip_grad_norm<T: Float>(grad: &mut [T], max_norm: f64) -> f64 {
    let mut lanes = [0.0f64; 8];
    let mut chunks = grad.chunks_exact(8);
    for c in &mut chunks {
        for (s, g) in lanes.iter_mut().zip(c) {
            *s += g.to_f64() * g.to_f64();
        }
    }
    let tail: f64 = chunks
        .remainder()
        .iter()
        .map(|g| g.to_f64() * g.to_f64())
        .sum();
    let norm = (lanes.iter().sum::<f64>() + tail).sqrt();
    if norm > max_norm {
        let s = T::from_f64(max_norm / (norm + 1e-6));
        grad.iter_mut().for_each(|g| *g = *g * s);
    }
    norm
}
