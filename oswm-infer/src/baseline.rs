//! The closed-form baseline (OSWM-R): a ridge regression of the context's targets on a
//! basis of its standardised inputs, fitted when the context is encoded. The transformer
//! then reads and predicts only the residual, what the fit leaves; every query adds the
//! fit back.
//!
//! Why: a transformer trained on a prior of random networks does not represent the locally
//! linear part of real dynamics to the precision least squares reaches from a few dozen
//! rows, while the prior is good at what is left over.
//!
//! The fit, per output (the state slots in the model's target space, and the reward):
//! - inputs `z`: the model input `x` as the context's statistics normalise it, so the fit
//!   does not depend on the units; a discrete action enters as one-hot indicators of
//!   actions `1..n` (an index would order the actions, and its square means nothing);
//! - basis: [`Basis::Linear`] `[z, 1]`; [`Basis::Quadratic`] adds every `z_i z_j` of the
//!   continuous inputs and every continuous input times every indicator;
//! - the intercept is not penalised (the basis columns are centred), the rest by `λ`,
//!   chosen per output from a grid by the closed-form leave-one-out error
//!   `Σ (e_i / (1 - h_ii))²` (`h` the hat matrix's diagonal), all from one symmetric
//!   eigendecomposition of the centred Gram matrix, in f64 (nalgebra);
//! - off the context: the quadratic terms read each continuous input clipped to the
//!   context's range widened by [`CLIP_MARGIN`] of it, so a planner's query far outside
//!   the data sees the linear part's growth, never a square's (clipping the linear terms
//!   as tightly measured worse on Reacher-v4 at 500 rows, selection seed 100: 0.15 against
//!   0.0098); the linear terms only at [`LINEAR_CLIP_MARGIN`] times the range, so a linear
//!   system extrapolates exactly well past the data and the fit stays bounded.
//!
//! [`BaselineMode::Auto`] chooses the basis, `none` included, by what predicts held-out
//! rows of the context best with the transformer on top (see [`crate::Context::encode_with`]).

use crate::config::ModelConfig;
use crate::context::ActionSpace;
use crate::normalisation::FeatureStats;
use alloc::vec::Vec;
use nalgebra::{DMatrix, SymmetricEigen};
use serde::{Deserialize, Serialize};

/// The basis the targets are regressed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Basis {
    /// No baseline: the transformer predicts the whole target (the paper's OSWM).
    None,
    /// `[z, 1]`.
    Linear,
    /// `[z, z_i z_j, 1]`.
    Quadratic,
}

impl Basis {
    /// Every basis, simplest first (the order [`BaselineMode::Auto`] tries them in).
    pub const ALL: [Basis; 3] = [Basis::None, Basis::Linear, Basis::Quadratic];

    /// The name in metadata, configurations and the command line.
    pub fn name(self) -> &'static str {
        match self {
            Basis::None => "none",
            Basis::Linear => "linear",
            Basis::Quadratic => "quadratic",
        }
    }
}

/// What a model file or a caller asks for: a fixed basis, or the basis chosen per context.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BaselineMode {
    /// No baseline (files without `oswm.baseline` read as this).
    #[default]
    None,
    /// Always the linear basis.
    Linear,
    /// Always the quadratic basis.
    Quadratic,
    /// Per context, the basis whose held-out error with the transformer on top is least.
    Auto,
}

impl BaselineMode {
    /// Every mode, in the order the metadata documents them.
    pub const ALL: [BaselineMode; 4] = [
        BaselineMode::None,
        BaselineMode::Linear,
        BaselineMode::Quadratic,
        BaselineMode::Auto,
    ];

    /// The name in the metadata (`oswm.baseline`), configurations and the command line.
    pub fn name(self) -> &'static str {
        match self {
            BaselineMode::None => "none",
            BaselineMode::Linear => "linear",
            BaselineMode::Quadratic => "quadratic",
            BaselineMode::Auto => "auto",
        }
    }

    /// Parses a name of [`BaselineMode::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }

    /// The basis when the mode fixes one; `None` for `Auto`.
    pub fn fixed(self) -> Option<Basis> {
        match self {
            BaselineMode::None => Some(Basis::None),
            BaselineMode::Linear => Some(Basis::Linear),
            BaselineMode::Quadratic => Some(Basis::Quadratic),
            BaselineMode::Auto => None,
        }
    }
}

impl From<Basis> for BaselineMode {
    fn from(b: Basis) -> Self {
        match b {
            Basis::None => BaselineMode::None,
            Basis::Linear => BaselineMode::Linear,
            Basis::Quadratic => BaselineMode::Quadratic,
        }
    }
}

/// How far past the context's range (as a fraction of it, each side) the quadratic terms
/// follow their inputs before they are clipped.
pub const CLIP_MARGIN: f32 = 0.25;

/// How far past the context's range (as a multiple of it, each side) the linear terms
/// follow their inputs before they are clipped: far enough that a query a planner or an
/// agent makes from a real state is never clipped, near enough that the baseline stays
/// bounded, so a model rollout that runs away (PPO inside OSWM on Reacher-v4 once drove a
/// state until its prediction overflowed) cannot be carried to infinity by the fit.
pub const LINEAR_CLIP_MARGIN: f32 = 10.0;

impl Continuous {
    /// The input as the linear terms read it: clipped to the context's range widened by
    /// [`LINEAR_CLIP_MARGIN`] of it each side (`lo`, `hi` hold the range widened by
    /// [`CLIP_MARGIN`]).
    fn linear(&self, v: f32) -> f32 {
        let centre = 0.5 * (self.lo + self.hi);
        let range = (self.hi - self.lo) / (1.0 + 2.0 * CLIP_MARGIN);
        let half = range * (0.5 + LINEAR_CLIP_MARGIN);
        v.clamp(centre - half, centre + half)
    }
}

/// The ridge penalties tried for every output: `n · 10^k`, `k` in `LAMBDA_EXPONENTS`. With
/// standardised inputs the Gram matrix's diagonal is about `n`, so the grid runs from
/// almost plain least squares to a fit shrunk to the mean.
pub const LAMBDA_EXPONENTS: [i32; 13] = [-10, -9, -8, -7, -6, -5, -4, -3, -2, -1, 0, 1, 2];

/// A continuous input of the basis: its slot of `x` and, in normalised units, the range
/// its quadratic terms are clipped to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Continuous {
    pub(crate) slot: u32,
    pub(crate) lo: f32,
    pub(crate) hi: f32,
}

/// An indicator of a discrete action: 1 where the action slot's raw value is `action`.
/// The raw value is recovered from the normalised one through the slot's mean and std.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Indicator {
    pub(crate) slot: u32,
    pub(crate) action: f32,
    pub(crate) mean: f32,
    pub(crate) std: f32,
}

/// Which slots of `x` and `y` a baseline reads and writes: the environment's state and
/// action dimensions within the model's layout.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlotLayout {
    /// Features of `x` and `y`.
    pub features: usize,
    /// First action slot of `x` (the model's maximum state dimensions).
    pub action_offset: usize,
    /// State dimensions of the environment (state slots `0..state_dims` of `x` and `y`).
    pub state_dims: usize,
    /// The environment's action space.
    pub action_space: ActionSpace,
    /// The reward's slot of `y`.
    pub reward_slot: usize,
}

impl SlotLayout {
    /// The layout of an environment with `state_dims` states and `action_space` in the
    /// model of `config`.
    pub fn new(config: &ModelConfig, state_dims: usize, action_space: ActionSpace) -> Self {
        SlotLayout {
            features: config.features(),
            action_offset: config.max_state_dims,
            state_dims,
            action_space,
            reward_slot: config.reward_feature(),
        }
    }

    /// The slots of `y` the baseline predicts: the states, then the reward.
    fn outputs(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.state_dims).chain(core::iter::once(self.reward_slot))
    }
}

/// A fitted baseline: the basis, its inputs, and per output its own basis (`none`, or
/// one no richer than the baseline's), the coefficients, the intercept and the chosen
/// penalty. Evaluated on normalised inputs, it returns targets in
/// raw units (the target space of the model: next state or state change, and reward).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Baseline {
    /// The richest of the outputs' bases: the terms evaluated.
    pub(crate) basis: Basis,
    /// Each output's basis; its coefficients past that basis's terms are 0.
    pub(crate) bases: Vec<Basis>,
    pub(crate) continuous: Vec<Continuous>,
    pub(crate) indicators: Vec<Indicator>,
    /// Slots of `y` written, in order.
    pub(crate) outputs: Vec<u32>,
    /// `[outputs, terms]`, row-major.
    pub(crate) coefficients: Vec<f64>,
    pub(crate) intercepts: Vec<f64>,
    /// The penalty chosen for each output.
    pub(crate) lambdas: Vec<f64>,
}

/// The number of basis terms of `basis` over `m` continuous inputs and `k` indicators.
pub fn term_count(basis: Basis, m: usize, k: usize) -> usize {
    match basis {
        Basis::None => 0,
        Basis::Linear => m + k,
        Basis::Quadratic => m + k + m * (m + 1) / 2 + m * k,
    }
}

/// The terms of `basis` over the inputs of `b`.
fn term_count_of(basis: Basis, b: &Baseline) -> usize {
    term_count(basis, b.continuous.len(), b.indicators.len())
}

/// The most indicators a discrete action gets: an action space of more than
/// `MAX_INDICATORS + 1` actions enters as its index, a continuous input, instead.
pub const MAX_INDICATORS: usize = 15;

/// The most terms a baseline of `basis` over the model of `config` can have: every input
/// slot continuous, or all but one with the most indicators.
pub fn max_terms(config: &ModelConfig, basis: Basis) -> usize {
    let f = config.features();
    term_count(basis, f, 0).max(term_count(basis, f - 1, MAX_INDICATORS))
}

impl Baseline {
    /// The baseline that predicts nothing: `none`, today's OSWM.
    pub fn none() -> Self {
        Baseline {
            basis: Basis::None,
            bases: Vec::new(),
            continuous: Vec::new(),
            indicators: Vec::new(),
            outputs: Vec::new(),
            coefficients: Vec::new(),
            intercepts: Vec::new(),
            lambdas: Vec::new(),
        }
    }

    /// The richest basis of the outputs (`none` when no output has one).
    pub fn basis(&self) -> Basis {
        self.basis
    }

    /// Each output's basis, the state dimensions then the reward; empty for `none`.
    pub fn bases(&self) -> &[Basis] {
        &self.bases
    }

    /// The bases as a name: the basis where every output has the same (or `none`), else
    /// each output's, comma-separated (states, then the reward).
    pub fn name(&self) -> alloc::string::String {
        use alloc::string::ToString;
        match self.bases.first() {
            None => Basis::None.name().to_string(),
            Some(first) if self.bases.iter().all(|b| b == first) => first.name().to_string(),
            Some(_) => {
                let names: Vec<&str> = self.bases.iter().map(|b| b.name()).collect();
                names.join(",")
            }
        }
    }

    /// Number of basis terms (the intercept not counted).
    pub fn terms(&self) -> usize {
        term_count(self.basis, self.continuous.len(), self.indicators.len())
    }

    /// The penalty chosen for each output (states, then reward); empty for `none`.
    pub fn lambdas(&self) -> &[f64] {
        &self.lambdas
    }

    /// Fits `basis` to `rows` rows of normalised inputs `z` (`[rows, features]`, as
    /// `x_stats` normalised them) and raw targets `y` (`[rows, features]`), every output.
    pub fn fit(
        basis: Basis,
        layout: &SlotLayout,
        x_stats: &FeatureStats,
        rows: (&[f32], &[f32], usize),
    ) -> Self {
        let bases = alloc::vec![basis; layout.outputs().count()];
        Self::fit_each(&bases, layout, x_stats, rows)
    }

    /// [`Baseline::fit`] with a basis for each output (`bases`: the state dimensions,
    /// then the reward): an output's ridge fit reads its basis's terms alone.
    pub fn fit_each(
        bases: &[Basis],
        layout: &SlotLayout,
        x_stats: &FeatureStats,
        rows: (&[f32], &[f32], usize),
    ) -> Self {
        let (z, y, n) = rows;
        let basis = bases.iter().copied().max().unwrap_or(Basis::None);
        if basis == Basis::None || n < 2 || bases.len() != layout.outputs().count() {
            return Self::none();
        }
        let f = layout.features;
        let mut b = Baseline {
            basis,
            bases: bases.to_vec(),
            continuous: Vec::new(),
            indicators: Vec::new(),
            outputs: layout.outputs().map(|s| s as u32).collect(),
            coefficients: Vec::new(),
            intercepts: Vec::new(),
            lambdas: Vec::new(),
        };
        let active = |slot: usize| x_stats.std[slot] != 0.0;
        let range = |slot: usize| {
            let (lo, hi) = z
                .chunks_exact(f)
                .map(|r| r[slot])
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), v| {
                    (lo.min(v), hi.max(v))
                });
            let m = CLIP_MARGIN * (hi - lo);
            Continuous {
                slot: slot as u32,
                lo: lo - m,
                hi: hi + m,
            }
        };
        for s in (0..layout.state_dims).filter(|&s| active(s)) {
            b.continuous.push(range(s));
        }
        let a0 = layout.action_offset;
        match layout.action_space {
            ActionSpace::Continuous { dims } => {
                for s in (a0..a0 + dims).filter(|&s| active(s)) {
                    b.continuous.push(range(s));
                }
            }
            ActionSpace::Discrete { n: actions } if actions - 1 > MAX_INDICATORS => {
                if active(a0) {
                    b.continuous.push(range(a0));
                }
            }
            ActionSpace::Discrete { n: actions } => {
                if active(a0) {
                    for a in 1..actions {
                        b.indicators.push(Indicator {
                            slot: a0 as u32,
                            action: a as f32,
                            mean: x_stats.mean[a0],
                            std: x_stats.std[a0],
                        });
                    }
                }
            }
        }
        let p = b.terms();
        let o = b.outputs.len();
        // The design matrix and the targets, both centred (the intercept is unpenalised).
        let mut phi = DMatrix::<f64>::zeros(n, p);
        let mut row = alloc::vec![0.0f64; p];
        for i in 0..n {
            b.terms_into(&z[i * f..(i + 1) * f], &mut row);
            for (k, v) in row.iter().enumerate() {
                phi[(i, k)] = *v;
            }
        }
        let mut targets = DMatrix::<f64>::zeros(n, o);
        for i in 0..n {
            for (j, &slot) in b.outputs.iter().enumerate() {
                targets[(i, j)] = y[i * f + slot as usize] as f64;
            }
        }
        let phi_mean: Vec<f64> = (0..p).map(|k| phi.column(k).mean()).collect();
        let y_mean: Vec<f64> = (0..o).map(|j| targets.column(j).mean()).collect();
        for (k, m) in phi_mean.iter().enumerate() {
            phi.column_mut(k).add_scalar_mut(-m);
        }
        for (j, m) in y_mean.iter().enumerate() {
            targets.column_mut(j).add_scalar_mut(-m);
        }
        // One ridge path per basis in use: the linear terms are the first columns.
        let linear = term_count(Basis::Linear, b.continuous.len(), b.indicators.len());
        let path = |terms: usize| {
            let used = b
                .bases
                .iter()
                .any(|&x| x != Basis::None && term_count_of(x, &b) == terms);
            used.then(|| RidgePath::new(&phi.columns(0, terms).into_owned(), &targets))
        };
        let paths = [path(linear), if linear == p { None } else { path(p) }];
        b.coefficients = alloc::vec![0.0; o * p];
        for (j, m) in y_mean.iter().enumerate() {
            let terms = term_count_of(b.bases[j], &b);
            let fit = paths
                .iter()
                .flatten()
                .find(|path| path.terms() == terms)
                .filter(|_| terms > 0);
            let Some(fit) = fit else {
                // `none` for this output: it reads its target whole.
                b.intercepts.push(0.0);
                b.lambdas.push(0.0);
                continue;
            };
            let (lambda, beta) = fit.best(j, n);
            b.coefficients[j * p..j * p + terms].copy_from_slice(&beta);
            b.intercepts
                .push(m - beta.iter().zip(&phi_mean).map(|(c, m)| c * m).sum::<f64>());
            b.lambdas.push(lambda);
        }
        b
    }

    /// Writes the basis terms of one normalised input row `z` (`features` long) into
    /// `out` ([`Baseline::terms`] long): the one definition fit and evaluation share.
    fn terms_into(&self, z: &[f32], out: &mut [f64]) {
        let m = self.continuous.len();
        let mut k = 0;
        for c in &self.continuous {
            out[k] = c.linear(z[c.slot as usize]) as f64;
            k += 1;
        }
        for ind in &self.indicators {
            let raw = z[ind.slot as usize] * ind.std + ind.mean;
            out[k] = if libm::fabsf(raw - ind.action) < 0.5 {
                1.0
            } else {
                0.0
            };
            k += 1;
        }
        if self.basis == Basis::Quadratic {
            let clipped = |c: &Continuous| z[c.slot as usize].clamp(c.lo, c.hi) as f64;
            for i in 0..m {
                let zi = clipped(&self.continuous[i]);
                for cj in &self.continuous[i..] {
                    out[k] = zi * clipped(cj);
                    k += 1;
                }
            }
            for c in &self.continuous {
                let zc = clipped(c);
                for j in 0..self.indicators.len() {
                    out[k] = zc * out[m + j];
                    k += 1;
                }
            }
        }
    }

    /// Replaces the raw targets `y` (`[rows, features]`) by their residuals after this
    /// baseline on the normalised inputs `z`, and returns the statistics the residuals
    /// are normalised with ([`FeatureStats::from_residual_rows`]); for `none`, `y` stays
    /// and its own statistics are returned. The one place the engine (a context), the
    /// prior (a training sequence) and fine-tuning make the model's targets.
    pub fn residuals(
        &self,
        z: &[f32],
        y: &mut [f32],
        rows: usize,
        features: usize,
    ) -> FeatureStats {
        let target_stats = FeatureStats::from_rows(y, rows, features);
        if self.basis == Basis::None {
            return target_stats;
        }
        let mut terms = alloc::vec![0.0; self.terms()];
        for (zr, yr) in z.chunks_exact(features).zip(y.chunks_exact_mut(features)) {
            self.subtract_from(zr, &mut terms, yr);
        }
        FeatureStats::from_residual_rows(y, rows, features, &target_stats)
    }

    /// Adds the baseline's prediction for one normalised input row `z` to the raw target
    /// row `y` (both `features` long); `terms` is scratch of [`Baseline::terms`] values.
    /// A `none` baseline leaves `y` as it is.
    pub fn add_to(&self, z: &[f32], terms: &mut [f64], y: &mut [f32]) {
        self.apply(z, terms, y, 1.0);
    }

    /// Subtracts the baseline's prediction from `y`: the residual the transformer reads.
    pub fn subtract_from(&self, z: &[f32], terms: &mut [f64], y: &mut [f32]) {
        self.apply(z, terms, y, -1.0);
    }

    fn apply(&self, z: &[f32], terms: &mut [f64], y: &mut [f32], sign: f64) {
        if self.basis == Basis::None {
            return;
        }
        let p = self.terms();
        let terms = &mut terms[..p];
        self.terms_into(z, terms);
        for (j, &slot) in self.outputs.iter().enumerate() {
            let c = &self.coefficients[j * p..(j + 1) * p];
            let v =
                self.intercepts[j] + c.iter().zip(terms.iter()).map(|(a, t)| a * t).sum::<f64>();
            let s = slot as usize;
            y[s] = (y[s] as f64 + sign * v) as f32;
        }
    }

    /// The baseline's prediction for row `z` alone, in raw units: `y` zeroed, then
    /// [`Baseline::add_to`]. Allocates; for tests and diagnostics.
    pub fn predict(&self, z: &[f32], features: usize) -> Vec<f32> {
        let mut y = alloc::vec![0.0; features];
        let mut t = alloc::vec![0.0; self.terms()];
        self.add_to(z, &mut t, &mut y);
        y
    }

    /// Checks a baseline read from a snapshot against the layout it is to serve: every
    /// slot in range, every length consistent, every number finite.
    pub(crate) fn validate(&self, layout: &SlotLayout) -> Result<(), &'static str> {
        let f = layout.features;
        if self.basis == Basis::None {
            let empty = self.bases.is_empty()
                && self.continuous.is_empty()
                && self.indicators.is_empty()
                && self.outputs.is_empty()
                && self.coefficients.is_empty()
                && self.intercepts.is_empty()
                && self.lambdas.is_empty();
            return if empty {
                Ok(())
            } else {
                Err("a `none` baseline holds coefficients")
            };
        }
        if self.continuous.len() > f || self.indicators.len() > MAX_INDICATORS {
            return Err("baseline has more inputs than the model");
        }
        let x_slot_ok = |s: u32| {
            let s = s as usize;
            s < layout.state_dims
                || (s >= layout.action_offset
                    && s < layout.action_offset + layout.action_space.dims())
        };
        for c in &self.continuous {
            if !(x_slot_ok(c.slot) && c.lo.is_finite() && c.hi.is_finite() && c.lo <= c.hi) {
                return Err("a baseline input is out of range");
            }
        }
        for i in &self.indicators {
            if !(x_slot_ok(i.slot)
                && i.action.is_finite()
                && i.mean.is_finite()
                && i.std.is_finite())
            {
                return Err("a baseline indicator is out of range");
            }
        }
        let expected: Vec<u32> = layout.outputs().map(|s| s as u32).collect();
        if self.outputs != expected {
            return Err("baseline outputs differ from the context's");
        }
        if self.bases.len() != self.outputs.len()
            || self.bases.iter().copied().max() != Some(self.basis)
        {
            return Err("baseline bases differ from its outputs");
        }
        let p = self.terms();
        let o = self.outputs.len();
        if Some(self.coefficients.len()) != o.checked_mul(p)
            || self.intercepts.len() != o
            || self.lambdas.len() != o
        {
            return Err("baseline coefficients have the wrong length");
        }
        let all_finite = self
            .coefficients
            .iter()
            .chain(&self.intercepts)
            .chain(&self.lambdas)
            .all(|v| v.is_finite());
        if !all_finite {
            return Err("a baseline coefficient is not finite");
        }
        Ok(())
    }
}

/// Ridge fits of every output for every penalty of the grid, from one eigendecomposition
/// `Φᵀ Φ = V D Vᵀ` of the centred design `Φ` (`[n, p]`): with `U = Φ V` and
/// `w_k = 1 / (d_k + λ)`, the coefficients are `V diag(w) Uᵀ y`, the fitted values
/// `U diag(w) Uᵀ y` and the hat matrix's diagonal `1/n + Σ_k U_ik² w_k` (the `1/n` is the
/// unpenalised intercept's).
pub(crate) struct RidgePath {
    v: DMatrix<f64>,
    d: Vec<f64>,
    u: DMatrix<f64>,
    /// `Uᵀ y`, `[p, outputs]`.
    uty: DMatrix<f64>,
    y: DMatrix<f64>,
}

impl RidgePath {
    /// The number of terms (columns of the design).
    pub(crate) fn terms(&self) -> usize {
        self.d.len()
    }

    pub(crate) fn new(phi: &DMatrix<f64>, y: &DMatrix<f64>) -> Self {
        let gram = phi.transpose() * phi;
        let eig = SymmetricEigen::new(gram);
        let d = eig.eigenvalues.iter().map(|v| v.max(0.0)).collect();
        let u = phi * &eig.eigenvectors;
        let uty = u.transpose() * y;
        RidgePath {
            v: eig.eigenvectors,
            d,
            u,
            uty,
            y: y.clone(),
        }
    }

    /// The leave-one-out sum of squared errors of output `j` at penalty `lambda`.
    pub(crate) fn loo_error(&self, j: usize, lambda: f64) -> f64 {
        let n = self.u.nrows();
        let w: Vec<f64> = self.d.iter().map(|d| 1.0 / (d + lambda)).collect();
        let mut sse = 0.0;
        for i in 0..n {
            let mut fitted = 0.0;
            let mut h = 1.0 / n as f64;
            for (k, wk) in w.iter().enumerate() {
                let uik = self.u[(i, k)];
                fitted += uik * wk * self.uty[(k, j)];
                h += uik * uik * wk;
            }
            let e = (self.y[(i, j)] - fitted) / (1.0 - h).max(1e-12);
            sse += e * e;
        }
        sse
    }

    /// The coefficients of output `j` at penalty `lambda`, in the basis of `Φ`.
    pub(crate) fn coefficients(&self, j: usize, lambda: f64) -> Vec<f64> {
        let p = self.d.len();
        let mut beta = alloc::vec![0.0; p];
        for k in 0..p {
            let a = self.uty[(k, j)] / (self.d[k] + lambda);
            for (r, b) in beta.iter_mut().enumerate() {
                *b += self.v[(r, k)] * a;
            }
        }
        beta
    }

    /// The grid's penalty with the least leave-one-out error for output `j` (the larger
    /// one on a tie), and its coefficients.
    fn best(&self, j: usize, n: usize) -> (f64, Vec<f64>) {
        let mut best = (f64::INFINITY, 0.0);
        for e in LAMBDA_EXPONENTS {
            let lambda = n as f64 * libm::pow(10.0, e as f64);
            let err = self.loo_error(j, lambda);
            if err <= best.0 {
                best = (err, lambda);
            }
        }
        (best.1, self.coefficients(j, best.1))
    }
}

// The reference solver and the fixtures read clearest by index.
#[allow(clippy::needless_range_loop)]
#[cfg(test)]
mod tests {
    use super::*;

    /// Plain least squares with an unpenalised intercept and ridge `lambda` on the rest,
    /// through the normal equations solved by Gaussian elimination: the independent
    /// reference the eigen path is checked against.
    fn reference_ridge(x: &[Vec<f64>], y: &[f64], lambda: f64) -> (f64, Vec<f64>) {
        let p = x[0].len() + 1;
        let mut a = alloc::vec![alloc::vec![0.0; p + 1]; p];
        for (row, &t) in x.iter().zip(y) {
            let full: Vec<f64> = core::iter::once(1.0).chain(row.iter().copied()).collect();
            for r in 0..p {
                for c in 0..p {
                    a[r][c] += full[r] * full[c];
                }
                a[r][p] += full[r] * t;
            }
        }
        for (r, row) in a.iter_mut().enumerate().skip(1) {
            row[r] += lambda;
        }
        for col in 0..p {
            let piv = (col..p)
                .max_by(|&i, &j| a[i][col].abs().partial_cmp(&a[j][col].abs()).unwrap())
                .unwrap();
            a.swap(col, piv);
            for r in 0..p {
                if r != col {
                    let m = a[r][col] / a[col][col];
                    for c in col..=p {
                        a[r][c] -= m * a[col][c];
                    }
                }
            }
        }
        let sol: Vec<f64> = (0..p).map(|r| a[r][p] / a[r][r]).collect();
        (sol[0], sol[1..].to_vec())
    }

    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    fn centred(x: &[Vec<f64>], y: &[f64]) -> (DMatrix<f64>, DMatrix<f64>, Vec<f64>, f64) {
        let (n, p) = (x.len(), x[0].len());
        let mean: Vec<f64> = (0..p)
            .map(|k| x.iter().map(|r| r[k]).sum::<f64>() / n as f64)
            .collect();
        let ym = y.iter().sum::<f64>() / n as f64;
        let phi = DMatrix::from_fn(n, p, |i, k| x[i][k] - mean[k]);
        let t = DMatrix::from_fn(n, 1, |i, _| y[i] - ym);
        (phi, t, mean, ym)
    }

    #[test]
    fn the_eigen_path_equals_the_normal_equations() {
        let mut s = 7;
        for &(n, p) in &[(12usize, 3usize), (40, 7), (9, 12)] {
            let x: Vec<Vec<f64>> = (0..n)
                .map(|_| (0..p).map(|_| lcg(&mut s)).collect())
                .collect();
            let y: Vec<f64> = (0..n).map(|_| lcg(&mut s)).collect();
            let (phi, t, mean, ym) = centred(&x, &y);
            let path = RidgePath::new(&phi, &t);
            for lambda in [1e-3, 0.1, 10.0] {
                let beta = path.coefficients(0, lambda);
                let intercept = ym - beta.iter().zip(&mean).map(|(b, m)| b * m).sum::<f64>();
                let (ri, rb) = reference_ridge(&x, &y, lambda);
                assert!((intercept - ri).abs() < 1e-8, "{n}x{p} λ={lambda}");
                for (a, b) in beta.iter().zip(&rb) {
                    assert!((a - b).abs() < 1e-8, "{n}x{p} λ={lambda}: {a} vs {b}");
                }
            }
        }
    }

    #[test]
    fn the_leave_one_out_error_equals_explicit_refits() {
        let mut s = 11;
        let (n, p) = (15usize, 4usize);
        let x: Vec<Vec<f64>> = (0..n)
            .map(|_| (0..p).map(|_| lcg(&mut s)).collect())
            .collect();
        let y: Vec<f64> = x
            .iter()
            .map(|r| r[0] - 2.0 * r[1] + 0.3 * lcg(&mut s))
            .collect();
        let (phi, t, _, _) = centred(&x, &y);
        let path = RidgePath::new(&phi, &t);
        for lambda in [1e-4, 0.5, 20.0] {
            let mut explicit = 0.0;
            for i in 0..n {
                let xs: Vec<Vec<f64>> = (0..n).filter(|&r| r != i).map(|r| x[r].clone()).collect();
                let ys: Vec<f64> = (0..n).filter(|&r| r != i).map(|r| y[r]).collect();
                let (b0, b) = reference_ridge(&xs, &ys, lambda);
                let pred = b0 + b.iter().zip(&x[i]).map(|(c, v)| c * v).sum::<f64>();
                explicit += (y[i] - pred) * (y[i] - pred);
            }
            let closed = path.loo_error(0, lambda);
            assert!(
                (closed - explicit).abs() <= 1e-9 * explicit.max(1.0),
                "λ={lambda}: {closed} vs {explicit}"
            );
        }
    }

    fn layout(ds: usize, actions: ActionSpace) -> SlotLayout {
        SlotLayout {
            features: 6,
            action_offset: 4,
            state_dims: ds,
            action_space: actions,
            reward_slot: 5,
        }
    }

    /// Rows of a linear system `y = A z + c` on `n` random inputs, already normalised.
    fn linear_rows(n: usize) -> (Vec<f32>, Vec<f32>, FeatureStats) {
        let mut s = 3;
        let f = 6;
        let mut z = alloc::vec![0.0f32; n * f];
        let mut y = alloc::vec![0.0f32; n * f];
        for i in 0..n {
            let r = &mut z[i * f..(i + 1) * f];
            r[0] = lcg(&mut s) as f32;
            r[1] = lcg(&mut s) as f32;
            r[4] = lcg(&mut s) as f32;
            let t = &mut y[i * f..(i + 1) * f];
            t[0] = 0.5 * r[0] - 0.25 * r[4] + 3.0;
            t[1] = r[1] + r[0];
            t[5] = -2.0 * r[4] + 0.125;
        }
        let stats = FeatureStats {
            mean: alloc::vec![0.0; f],
            std: alloc::vec![1.0, 1.0, 0.0, 0.0, 1.0, 0.0],
        };
        (z, y, stats)
    }

    #[test]
    fn an_exactly_linear_system_is_fitted_to_float_precision() {
        let (z, y, stats) = linear_rows(50);
        let l = layout(2, ActionSpace::Continuous { dims: 1 });
        for basis in [Basis::Linear, Basis::Quadratic] {
            let b = Baseline::fit(basis, &l, &stats, (&z, &y, 50));
            // Far outside the context too (its inputs lie in [-1, 1]; the linear terms
            // are clipped past 21): the linear part extrapolates exactly.
            for q in [
                [0.3f32, -0.2, 0.0, 0.0, 0.7, 0.0],
                [15.0, -12.0, 0.0, 0.0, 10.0, 0.0],
            ] {
                let p = b.predict(&q, 6);
                let want = [
                    0.5 * q[0] - 0.25 * q[4] + 3.0,
                    q[1] + q[0],
                    -2.0 * q[4] + 0.125,
                ];
                for (got, w) in [p[0], p[1], p[5]].iter().zip(want) {
                    assert!(
                        (got - w).abs() <= 1e-4 * w.abs().max(1.0),
                        "{basis:?}: {got} vs {w}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_quadratic_terms_stay_bounded_off_the_context() {
        let (z, mut y, stats) = linear_rows(60);
        for i in 0..60 {
            let zi = z[i * 6];
            y[i * 6] = zi * zi;
        }
        let b = Baseline::fit(
            Basis::Quadratic,
            &layout(2, ActionSpace::Continuous { dims: 1 }),
            &stats,
            (&z, &y, 60),
        );
        let inside = b.predict(&[0.5, 0.0, 0.0, 0.0, 0.0, 0.0], 6)[0];
        assert!((inside - 0.25).abs() < 1e-3, "{inside}");
        // The context's inputs lie in [-1, 1]; 1e6 there would give 1e12 without the clip,
        // and past the linear terms' clip every input gives the value at its edge.
        let far = b.predict(&[1e6, 0.0, 0.0, 0.0, 0.0, 0.0], 6)[0];
        assert!(far.is_finite() && far.abs() < 1e2, "{far}");
        assert_eq!(far, b.predict(&[1e30, 0.0, 0.0, 0.0, 0.0, 0.0], 6)[0]);
    }

    #[test]
    fn a_discrete_action_enters_as_indicators() {
        // y = [1, -3, 0.5][a] + z0: an index basis could not fit it, indicators do exactly.
        let mut s = 5;
        let (n, f) = (60, 6);
        let mut z = alloc::vec![0.0f32; n * f];
        let mut y = alloc::vec![0.0f32; n * f];
        let offsets = [1.0f32, -3.0, 0.5];
        for i in 0..n {
            let a = i % 3;
            z[i * f] = lcg(&mut s) as f32;
            z[i * f + 4] = a as f32 - 1.0;
            y[i * f] = offsets[a] + z[i * f];
        }
        let stats = FeatureStats {
            mean: alloc::vec![0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            std: alloc::vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        };
        let l = layout(1, ActionSpace::Discrete { n: 3 });
        let b = Baseline::fit(Basis::Linear, &l, &stats, (&z, &y, n));
        assert_eq!(b.indicators.len(), 2);
        for a in 0..3 {
            let p = b.predict(&[0.25, 0.0, 0.0, 0.0, a as f32 - 1.0, 0.0], 6)[0];
            assert!((p - offsets[a] - 0.25).abs() < 1e-4, "action {a}: {p}");
        }
    }
}
