//! The context: real transitions of one environment, their normalisation, and every
//! layer's keys and values, computed once, with the closed-form baseline of the targets.

use crate::baseline::{Baseline, BaselineMode, Basis, SlotLayout};
use crate::config::ModelConfig;
use crate::error::Error;
use crate::kv_cache::{head_keys_len, head_values_len, KvCache, KvSlices};
use crate::model::{BranchScratch, LayerScratch, Model};
use crate::normalisation::FeatureStats;
use crate::{Predictions, Queries};
use alloc::vec::Vec;

/// The action space of the environment the context comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionSpace {
    /// A box of `dims` real actions.
    Continuous { dims: usize },
    /// `n` actions; the single action feature holds the index as a float.
    Discrete { n: usize },
}

impl ActionSpace {
    /// Number of action features.
    pub fn dims(self) -> usize {
        match self {
            ActionSpace::Continuous { dims } => dims,
            ActionSpace::Discrete { .. } => 1,
        }
    }

    /// Checks one action row; `row` names it in the error.
    pub(crate) fn check(self, row: usize, action: &[f32]) -> Result<(), Error> {
        if action.len() != self.dims() {
            return Err(Error::RowLength {
                what: "action",
                row,
                expected: self.dims(),
                found: action.len(),
            });
        }
        if action.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                what: "action",
                row,
            });
        }
        if let ActionSpace::Discrete { n } = self {
            let a = action[0];
            if a < 0.0 || a >= n as f32 || a != libm::floorf(a) {
                return Err(Error::BadDiscreteAction { row, value: a, n });
            }
        }
        Ok(())
    }
}

/// Real transitions `(s, a) -> (s', r)`, row by row, with the episode starts marked.
#[derive(Debug, Clone)]
pub struct Transitions {
    state_dims: usize,
    action_space: ActionSpace,
    states: Vec<f32>,
    actions: Vec<f32>,
    next_states: Vec<f32>,
    rewards: Vec<f32>,
    episode_starts: Vec<usize>,
}

pub(crate) fn check_state(
    what: &'static str,
    row: usize,
    dims: usize,
    s: &[f32],
) -> Result<(), Error> {
    if s.len() != dims {
        return Err(Error::RowLength {
            what,
            row,
            expected: dims,
            found: s.len(),
        });
    }
    if s.iter().any(|v| !v.is_finite()) {
        return Err(Error::NonFinite { what, row });
    }
    Ok(())
}

impl Transitions {
    /// An empty set for `state_dims` state features (1..=11 for the paper's model; checked
    /// against the model when the context is encoded) and the given action space.
    pub fn new(state_dims: usize, action_space: ActionSpace) -> Result<Self, Error> {
        if state_dims == 0 {
            return Err(Error::DimsOutOfRange {
                what: "state",
                dims: 0,
                max: usize::MAX,
            });
        }
        if action_space.dims() == 0 || matches!(action_space, ActionSpace::Discrete { n: 0 }) {
            return Err(Error::DimsOutOfRange {
                what: "action",
                dims: 0,
                max: usize::MAX,
            });
        }
        Ok(Transitions {
            state_dims,
            action_space,
            states: Vec::new(),
            actions: Vec::new(),
            next_states: Vec::new(),
            rewards: Vec::new(),
            episode_starts: Vec::new(),
        })
    }

    /// Appends one transition; `episode_start` marks `state` as the first state of an episode.
    pub fn push(
        &mut self,
        state: &[f32],
        action: &[f32],
        next_state: &[f32],
        reward: f32,
        episode_start: bool,
    ) -> Result<(), Error> {
        let row = self.len();
        check_state("state", row, self.state_dims, state)?;
        self.action_space.check(row, action)?;
        check_state("next state", row, self.state_dims, next_state)?;
        if !reward.is_finite() {
            return Err(Error::NonFinite {
                what: "reward",
                row,
            });
        }
        if episode_start {
            self.episode_starts.push(row);
        }
        self.states.extend_from_slice(state);
        self.actions.extend_from_slice(action);
        self.next_states.extend_from_slice(next_state);
        self.rewards.push(reward);
        Ok(())
    }

    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// State dimensions.
    pub fn state_dims(&self) -> usize {
        self.state_dims
    }

    /// The action space.
    pub fn action_space(&self) -> ActionSpace {
        self.action_space
    }

    /// State of row `i`.
    pub fn state(&self, i: usize) -> &[f32] {
        &self.states[i * self.state_dims..(i + 1) * self.state_dims]
    }

    /// Action of row `i`.
    pub fn action(&self, i: usize) -> &[f32] {
        let d = self.action_space.dims();
        &self.actions[i * d..(i + 1) * d]
    }

    /// Next state of row `i`.
    pub fn next_state(&self, i: usize) -> &[f32] {
        &self.next_states[i * self.state_dims..(i + 1) * self.state_dims]
    }

    /// Reward of row `i`.
    pub fn reward(&self, i: usize) -> f32 {
        self.rewards[i]
    }

    /// Rows that start an episode.
    pub fn episode_starts(&self) -> &[usize] {
        &self.episode_starts
    }

    /// The transitions of `rows`, in that order; a row starts an episode where `start`
    /// marks it or where it does not follow the row before it.
    pub(crate) fn subset(
        &self,
        rows: impl Iterator<Item = usize>,
        start: &[bool],
    ) -> Result<Transitions, Error> {
        let mut out = Transitions::new(self.state_dims, self.action_space)?;
        let mut previous = None;
        for i in rows {
            let first = start[i] || previous.is_none_or(|p: usize| p + 1 != i);
            out.push(
                self.state(i),
                self.action(i),
                self.next_state(i),
                self.reward(i),
                first,
            )?;
            previous = Some(i);
        }
        Ok(out)
    }

    /// The states and actions of `rows`, as query batches.
    pub(crate) fn inputs(&self, rows: core::ops::Range<usize>) -> (Vec<f32>, Vec<f32>) {
        let (ds, da) = (self.state_dims, self.action_space.dims());
        (
            self.states[rows.start * ds..rows.end * ds].to_vec(),
            self.actions[rows.start * da..rows.end * da].to_vec(),
        )
    }
}

/// Writes the model input `x = [s, 0.., a, 0..]` (state in slots `0..d_s`, action in
/// `max_state_dims..`) into `out` (`features` long).
#[inline]
pub fn layout_x(config: &ModelConfig, state: &[f32], action: &[f32], out: &mut [f32]) {
    out.iter_mut().for_each(|v| *v = 0.0);
    out[..state.len()].copy_from_slice(state);
    out[config.max_state_dims..config.max_state_dims + action.len()].copy_from_slice(action);
}

/// Writes the target `y = [t, 0.., r]` into `out` (`features` long), where `t` is the
/// next state or the state change `next_state - state`, as `config.target` says.
#[inline]
pub fn layout_y(
    config: &ModelConfig,
    state: &[f32],
    next_state: &[f32],
    reward: f32,
    out: &mut [f32],
) {
    out.iter_mut().for_each(|v| *v = 0.0);
    for ((o, s), n) in out.iter_mut().zip(state).zip(next_state) {
        *o = config.target.encode(*s, *n);
    }
    out[config.reward_feature()] = reward;
}

/// An encoded context: normalisation statistics, the closed-form baseline, the normalised
/// rows (inputs, and the targets' residuals after the baseline), and the keys and values
/// of every layer. Encoding costs one forward over the context; every query after
/// that costs only its own path.
#[derive(Debug, Clone)]
pub struct Context {
    pub(crate) config: ModelConfig,
    /// [`Model::fingerprint`] of the model that encoded it.
    pub(crate) model_fingerprint: u64,
    pub(crate) state_dims: usize,
    pub(crate) action_space: ActionSpace,
    pub(crate) x_stats: FeatureStats,
    pub(crate) y_stats: FeatureStats,
    pub(crate) x_norm: Vec<f32>,
    pub(crate) y_norm: Vec<f32>,
    /// Per layer and head, the keys transposed (`[d, len]`) and packed, and the values
    /// (`[len, d]`) packed.
    pub(crate) cache: KvCache,
    pub(crate) len: usize,
    pub(crate) start_states: Vec<f32>,
    /// The closed-form fit of the targets; `y_norm` and `y_stats` are of its residuals.
    pub(crate) baseline: Baseline,
}

fn sq(v: f64) -> f64 {
    v * v
}

/// The fewest transitions [`BaselineMode::Auto`] chooses a basis for; a smaller context
/// is encoded with `none` (a held-out fifth of fewer than two rows judges nothing).
pub const AUTO_MIN_ROWS: usize = 10;

/// One held-out block of [`BaselineMode::Auto`]'s cross-validation.
#[derive(Debug, Clone, PartialEq)]
pub struct FoldScore {
    /// The rows the block was predicted from.
    pub rows: usize,
    /// Per output (the state dimensions, then the reward), each basis's mean squared
    /// error over the block in [`Basis::ALL`] order, in units of the output's variance
    /// over the context (infinite where a prediction was not finite).
    pub errors: Vec<[f64; 3]>,
}

impl FoldScore {
    /// Each basis's error averaged over the outputs.
    pub fn mean(&self) -> [f64; 3] {
        let mut m = [0.0; 3];
        for e in &self.errors {
            for (a, v) in m.iter_mut().zip(e) {
                *a += v / self.errors.len() as f64;
            }
        }
        m
    }

    /// Each basis's error as the geometric mean over the outputs (each floored at
    /// [`AUTO_ERROR_FLOOR`]): what [`BaselineMode::Auto`] compares, so that an output
    /// predicted 10,000x better counts whatever its share of the arithmetic mean.
    pub fn geometric_mean(&self) -> [f64; 3] {
        let mut m = [0.0; 3];
        for (k, a) in m.iter_mut().enumerate() {
            *a = geometric_mean(self.errors.iter().map(|e| e[k]));
        }
        m
    }
}

/// The error (in units of the output's variance over the context) below which
/// [`BaselineMode::Auto`] counts two errors as equal: an f32 prediction of a fitted
/// output is exact to about 1e-14 of its variance.
pub const AUTO_ERROR_FLOOR: f64 = 1e-12;

/// The geometric mean of `errors`, each floored at [`AUTO_ERROR_FLOOR`] (infinite where
/// one is infinite or NaN).
fn geometric_mean(errors: impl Iterator<Item = f64>) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for e in errors {
        if !e.is_finite() {
            return f64::INFINITY;
        }
        sum += libm::log(e.max(AUTO_ERROR_FLOOR));
        n += 1;
    }
    if n == 0 {
        return f64::INFINITY;
    }
    libm::exp(sum / n as f64)
}

/// What [`BaselineMode::Auto`] chooses by ([`Context::basis_scores`]).
#[derive(Debug, Clone, PartialEq)]
pub struct BasisScores {
    /// One score a held-out block; none for a context of fewer than [`AUTO_MIN_ROWS`].
    pub folds: Vec<FoldScore>,
    /// The outputs: the state dimensions and the reward.
    pub outputs: usize,
    /// The terms of each basis (the most over the blocks).
    pub terms: [usize; 3],
    /// The per-output mixture ([`BasisScores::per_output`]) where it is not one basis
    /// for every output, with its error on each held-out block (the geometric mean over
    /// the outputs, as [`FoldScore::geometric_mean`]): the mixture is encoded and judged
    /// whole, since one output's basis changes what the transformer predicts for the
    /// others.
    pub mixture: Option<(Vec<Basis>, Vec<f64>)>,
}

/// The median of `v` (sorted in place; NaN sorts last).
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        (v[m - 1] + v[m]) / 2.0
    }
}

impl BasisScores {
    /// The basis [`BaselineMode::Auto`] takes for each output (the state dimensions, then
    /// the reward): one basis for every output ([`BasisScores::uniform`]) unless the
    /// per-output mixture, encoded and scored on the same blocks, has a lower median
    /// error over them; `none` without blocks. Errors are compared as geometric means
    /// over the outputs ([`FoldScore::geometric_mean`]).
    ///
    /// Why: one output's basis changes the transformer's prediction of the others (on
    /// SimpleEnv the reward is predicted better with the state's linear fit under it
    /// than with its own), so choosing each output on its own was more than 10 % worse
    /// than the best single basis in 29 of 120 cells of selection seeds 100-103 with the
    /// default model, 20 with this rule. The geometric mean, because the arithmetic one
    /// is the worst-predicted output's: on CartPole-v0's contexts (its reward 1 a step
    /// and 0 past the pole's fall) it chose `none` for states a linear fit predicts
    /// 10,000x better. The mixture wins where outputs want different fits: CartPole-v0's
    /// reward, which no linear fit helps, beside states linear to 1e-7.
    pub fn choice(&self) -> Vec<Basis> {
        let uniform = alloc::vec![self.uniform(); self.outputs];
        let Some((mixture, errors)) = &self.mixture else {
            return uniform;
        };
        let k = Basis::ALL
            .iter()
            .position(|b| *b == uniform[0])
            .unwrap_or(0);
        let single = self.median_over_folds(|f| f.geometric_mean()[k]);
        let mut mixed = errors.clone();
        if median(&mut mixed) < single {
            mixture.clone()
        } else {
            uniform
        }
    }

    /// The one basis for every output, from the blocks' errors (the geometric mean over
    /// the outputs): from `none`, `linear` where its median error over the blocks is under
    /// [`AUTO_LINEAR_RATIO`] of `none`'s, then `quadratic` where its median is under
    /// [`AUTO_QUADRATIC_RATIO`] of the basis kept so far and the blocks number at least
    /// [`AUTO_QUADRATIC_MIN_FOLDS`]; `none` without blocks.
    ///
    /// Why the ratios and the median: measured on the one-step tables of selection seeds
    /// 100-103 with the default model (120 cells: six environments, five context sizes;
    /// `python3 tools/experiments/baseline/compare_rules.py` with the candidates' tables,
    /// `results/default-residual/baseline/`). A wrongly chosen quadratic fit costs up to 270x (Pendulum-v1 and Reacher-v4 at 100
    /// rows, two episodes: judged on one episode it extrapolates to the next), hence the
    /// blocks it needs and the margin it must win by; the median is not swayed by one
    /// block of states the others do not cover.
    pub fn uniform(&self) -> Basis {
        self.pick(|f, k| f.geometric_mean()[k])
    }

    /// Each output's own best basis, by the same rule as [`BasisScores::uniform`] applied
    /// to that output's errors alone: the candidate mixture.
    pub fn per_output(&self) -> Vec<Basis> {
        (0..self.outputs)
            .map(|j| self.pick(|f, k| f.errors[j][k]))
            .collect()
    }

    /// The median over the blocks of `error(block)`.
    fn median_over_folds(&self, error: impl Fn(&FoldScore) -> f64) -> f64 {
        let mut v: Vec<f64> = self.folds.iter().map(error).collect();
        median(&mut v)
    }

    /// The rule of [`BasisScores::uniform`] on `error(block, basis index)`: from `none`,
    /// `linear` under [`AUTO_LINEAR_RATIO`] of its median, then `quadratic` under
    /// [`AUTO_QUADRATIC_RATIO`] of the kept one's on [`AUTO_QUADRATIC_MIN_FOLDS`] blocks or
    /// more; `none` without blocks.
    fn pick(&self, error: impl Fn(&FoldScore, usize) -> f64) -> Basis {
        if self.folds.is_empty() {
            return Basis::None;
        }
        let med = |k: usize| self.median_over_folds(|f| error(f, k));
        let (mut basis, mut err) = (Basis::None, med(0));
        if med(1) < AUTO_LINEAR_RATIO * err {
            (basis, err) = (Basis::Linear, med(1));
        }
        if self.folds.len() >= AUTO_QUADRATIC_MIN_FOLDS && med(2) < AUTO_QUADRATIC_RATIO * err {
            basis = Basis::Quadratic;
        }
        basis
    }
}

/// How much better than `none` (its median cross-validated error, as a fraction of
/// `none`'s) the linear basis must be for [`BaselineMode::Auto`] to take it: any better
/// (a wrongly taken linear fit costs little). With 0.8 and three blocks for quadratic,
/// the rule (then on arithmetic means) was over 1.1x the best fixed basis in one cell
/// more of the selection seeds (20 against 19).
pub const AUTO_LINEAR_RATIO: f64 = 1.0;

/// How much better than the basis kept so far the quadratic one must be.
pub const AUTO_QUADRATIC_RATIO: f64 = 0.5;

/// The fewest held-out blocks on which [`BaselineMode::Auto`] judges a quadratic basis:
/// with two or three episodes, each is judged by a fit to one or two others alone.
pub const AUTO_QUADRATIC_MIN_FOLDS: usize = 4;

/// The most blocks [`BaselineMode::Auto`] cross-validates over.
pub const AUTO_FOLDS: usize = 5;

/// The held-out blocks of [`BaselineMode::Auto`] over `n` rows: whole episodes where the
/// context has two or more (up to [`AUTO_FOLDS`] blocks of consecutive episodes, as even
/// in episodes as they divide), else [`AUTO_FOLDS`] blocks of consecutive rows.
fn auto_folds(n: usize, starts: &[usize]) -> Vec<core::ops::Range<usize>> {
    let mut bounds: Vec<usize> = starts.iter().copied().filter(|&s| s > 0 && s < n).collect();
    bounds.sort_unstable();
    bounds.dedup();
    let episodes = bounds.len() + 1;
    if episodes < 2 {
        return (0..AUTO_FOLDS)
            .map(|k| k * n / AUTO_FOLDS..(k + 1) * n / AUTO_FOLDS)
            .collect();
    }
    // Episode e spans edges[e]..edges[e + 1].
    let edges: Vec<usize> = core::iter::once(0)
        .chain(bounds)
        .chain(core::iter::once(n))
        .collect();
    let k = episodes.min(AUTO_FOLDS);
    (0..k)
        .map(|f| edges[f * episodes / k]..edges[(f + 1) * episodes / k])
        .collect()
}

impl Context {
    /// Normalises the transitions and runs them through every layer once, with the
    /// baseline the model's metadata names ([`ModelConfig::baseline`]).
    pub fn encode(model: &Model, transitions: &Transitions) -> Result<Context, Error> {
        Self::encode_with(model, transitions, model.config.baseline)
    }

    /// [`Context::encode`] with the baseline `mode` in place of the model's.
    ///
    /// [`BaselineMode::Auto`] cross-validates the basis (none, linear, quadratic) over
    /// blocks of whole episodes (up to [`AUTO_FOLDS`]; blocks of rows for a context of one
    /// episode): each block is held out in turn, the rest encoded once per basis, the
    /// block predicted (each output's squared error over its variance in the context);
    /// [`BasisScores::choice`] picks from the blocks' errors (one basis for every output,
    /// or a per-output mixture where that, encoded on the same blocks, does better), and
    /// that encodes the whole context. Episodes, not scattered rows: a row's neighbours in time say almost
    /// what it says, so scattered held-out rows reward a basis that fits the episodes
    /// seen, where a query (a planner's, an agent's) brings states of new episodes. It
    /// costs `3 · AUTO_FOLDS` encodings of about 80 % of the rows, `4 · AUTO_FOLDS` where
    /// a mixture is judged. Contexts of fewer than
    /// [`AUTO_MIN_ROWS`] rows get `none`.
    pub fn encode_with(
        model: &Model,
        transitions: &Transitions,
        mode: BaselineMode,
    ) -> Result<Context, Error> {
        let bases = match mode.fixed() {
            Some(b) => alloc::vec![b; transitions.state_dims() + 1],
            None => Self::choose_bases(model, transitions)?,
        };
        Self::encode_bases(model, transitions, &bases)
    }

    /// The bases [`BaselineMode::Auto`] picks for `transitions`, one an output (the state
    /// dimensions, then the reward; see [`Context::encode_with`]).
    pub fn choose_bases(model: &Model, transitions: &Transitions) -> Result<Vec<Basis>, Error> {
        Ok(Self::basis_scores(model, transitions)?.choice())
    }

    /// What [`BaselineMode::Auto`] judges by: each basis's error on each held-out block,
    /// and the per-output mixture's where it is not one basis for every output.
    pub fn basis_scores(model: &Model, transitions: &Transitions) -> Result<BasisScores, Error> {
        let n = transitions.len();
        Self::check_dims(model, transitions)?;
        let mut scores = BasisScores {
            folds: Vec::new(),
            outputs: transitions.state_dims() + 1,
            terms: [0; 3],
            mixture: None,
        };
        if n < AUTO_MIN_ROWS {
            return Ok(scores);
        }
        let ds = transitions.state_dims();
        let truth = |i: usize, j: usize| {
            if j < ds {
                transitions.next_state(i)[j] as f64
            } else {
                transitions.reward(i) as f64
            }
        };
        // Each output's variance over the context: the unit its error is counted in.
        let weight: Vec<f64> = (0..=ds)
            .map(|j| {
                let m = (0..n).map(|i| truth(i, j)).sum::<f64>() / n as f64;
                let v = (0..n).map(|i| sq(truth(i, j) - m)).sum::<f64>() / n as f64;
                if v > 0.0 {
                    1.0 / v
                } else {
                    1.0
                }
            })
            .collect();
        let mut start = alloc::vec![false; n];
        for &i in transitions.episode_starts() {
            start[i] = true;
        }
        let blocks: Vec<(core::ops::Range<usize>, Transitions)> =
            auto_folds(n, transitions.episode_starts())
                .into_iter()
                .map(|held| {
                    let rows = (0..held.start).chain(held.end..n);
                    Ok((held.clone(), transitions.subset(rows, &start)?))
                })
                .collect::<Result<_, Error>>()?;
        let mut ws = crate::query::Workspace::new();
        // Each output's error over the held-out block with the rest encoded under `bases`
        // (infinite where a prediction was not finite), and the baseline's terms.
        let mut block_errors = |held: &core::ops::Range<usize>,
                                fit: &Transitions,
                                bases: &[Basis]|
         -> Result<(Vec<f64>, usize), Error> {
            let ctx = Self::encode_bases(model, fit, bases)?;
            let (states, actions) = transitions.inputs(held.clone());
            let h = held.len();
            let mut next = alloc::vec![0.0; h * ds];
            let mut rewards = alloc::vec![0.0; h];
            if ws
                .predict(
                    model,
                    &ctx,
                    Queries::new(&states, &actions),
                    Predictions::new(&mut next, &mut rewards),
                )
                .is_err()
            {
                return Ok((alloc::vec![f64::INFINITY; ds + 1], ctx.baseline.terms()));
            }
            let errors = weight
                .iter()
                .enumerate()
                .map(|(j, w)| {
                    let err: f64 = held
                        .clone()
                        .enumerate()
                        .map(|(q, i)| {
                            let p = if j < ds { next[q * ds + j] } else { rewards[q] } as f64;
                            sq(p - truth(i, j)) * w
                        })
                        .sum();
                    err / h as f64
                })
                .collect();
            Ok((errors, ctx.baseline.terms()))
        };
        for (held, fit) in &blocks {
            let mut fold = FoldScore {
                rows: fit.len(),
                errors: alloc::vec![[0.0; 3]; ds + 1],
            };
            for (k, basis) in Basis::ALL.into_iter().enumerate() {
                let (errors, terms) = block_errors(held, fit, &alloc::vec![basis; ds + 1])?;
                scores.terms[k] = scores.terms[k].max(terms);
                for (e, v) in fold.errors.iter_mut().zip(errors) {
                    e[k] = v;
                }
            }
            scores.folds.push(fold);
        }
        let mixture = scores.per_output();
        if mixture.iter().any(|b| *b != mixture[0]) {
            let mut errors = Vec::with_capacity(blocks.len());
            for (held, fit) in &blocks {
                let (e, _) = block_errors(held, fit, &mixture)?;
                errors.push(geometric_mean(e.into_iter()));
            }
            scores.mixture = Some((mixture, errors));
        }
        Ok(scores)
    }

    fn check_dims(model: &Model, transitions: &Transitions) -> Result<(), Error> {
        let c = model.config;
        let n = transitions.len();
        if n < 2 {
            return Err(Error::ContextTooSmall(n));
        }
        let ds = transitions.state_dims();
        if ds > c.max_state_dims {
            return Err(Error::DimsOutOfRange {
                what: "state",
                dims: ds,
                max: c.max_state_dims,
            });
        }
        let da = transitions.action_space().dims();
        if da > c.max_action_dims {
            return Err(Error::DimsOutOfRange {
                what: "action",
                dims: da,
                max: c.max_action_dims,
            });
        }
        Ok(())
    }

    /// Encodes with a basis for each output (`bases`: the state dimensions, then the
    /// reward; for [`BaselineMode::Auto`]'s choice made once for several contexts, as a
    /// [`crate::ContextEnsemble`] does).
    pub fn encode_bases(
        model: &Model,
        transitions: &Transitions,
        bases: &[Basis],
    ) -> Result<Context, Error> {
        Self::check_dims(model, transitions)?;
        if bases.len() != transitions.state_dims() + 1 {
            return Err(Error::BaselineBases {
                expected: transitions.state_dims() + 1,
                found: bases.len(),
            });
        }
        let c = model.config;
        let n = transitions.len();
        let ds = transitions.state_dims();
        let f = c.features();
        let mut x = alloc::vec![0.0; n * f];
        let mut y = alloc::vec![0.0; n * f];
        for i in 0..n {
            layout_x(
                &c,
                transitions.state(i),
                transitions.action(i),
                &mut x[i * f..(i + 1) * f],
            );
            layout_y(
                &c,
                transitions.state(i),
                transitions.next_state(i),
                transitions.reward(i),
                &mut y[i * f..(i + 1) * f],
            );
        }
        let x_stats = FeatureStats::from_rows(&x, n, f);
        x_stats.normalise_rows(&mut x);
        let layout = SlotLayout::new(&c, ds, transitions.action_space());
        let baseline = Baseline::fit_each(bases, &layout, &x_stats, (&x, &y, n));
        let y_stats = baseline.residuals(&x, &mut y, n, f);
        y_stats.normalise_rows(&mut y);

        let e = c.emsize;
        let mut h = alloc::vec![0.0; n * e];
        let mut bs = BranchScratch::default();
        bs.reserve(n, model.max_branch_width());
        model.embed(&x, Some(&y), n, &mut h, &mut bs);
        let mut ls = LayerScratch::default();
        ls.reserve(&c, n, n, true);
        let kl = c.nhead * head_keys_len(&c, n);
        let vl = c.nhead * head_values_len(&c, n);
        let mut keys = alloc::vec![0.0; c.nlayers * kl];
        let mut values = alloc::vec![0.0; c.nlayers * vl];
        for (l, layer) in model.layers.iter().enumerate() {
            let k = &mut keys[l * kl..(l + 1) * kl];
            let v = &mut values[l * vl..(l + 1) * vl];
            layer.forward_full(&c, &mut h, (n, n), model.half_cache, &mut ls, Some((k, v)));
        }
        let mut start_states = Vec::new();
        for &i in transitions.episode_starts() {
            start_states.extend_from_slice(transitions.state(i));
        }
        Ok(Context {
            config: c,
            model_fingerprint: model.fingerprint,
            state_dims: ds,
            action_space: transitions.action_space(),
            x_stats,
            y_stats,
            x_norm: x,
            y_norm: y,
            cache: KvCache::from_f32(keys, values, model.half_cache),
            len: n,
            start_states,
            baseline,
        })
    }

    /// The closed-form baseline the context was encoded with.
    pub fn baseline(&self) -> &Baseline {
        &self.baseline
    }

    /// Number of context transitions.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Always false: a context has at least two transitions.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// State dimensions of the environment.
    pub fn state_dims(&self) -> usize {
        self.state_dims
    }

    /// The environment's action space.
    pub fn action_space(&self) -> ActionSpace {
        self.action_space
    }

    /// Normalisation statistics of the model input `x` (raw units).
    pub fn x_stats(&self) -> &FeatureStats {
        &self.x_stats
    }

    /// Normalisation statistics of the target `y` (raw units).
    pub fn y_stats(&self) -> &FeatureStats {
        &self.y_stats
    }

    /// The smallest and largest value of state dimension `dim` over the context's states,
    /// raw units: the region the context covers, outside which a prediction extrapolates
    /// (and bootstrap members of one context extrapolate alike). `None` for `dim` past the
    /// environment's state dimensions.
    pub fn state_range(&self, dim: usize) -> Option<(f32, f32)> {
        if dim >= self.state_dims {
            return None;
        }
        let f = self.config.features();
        let (lo, hi) = self
            .x_norm
            .chunks_exact(f)
            .map(|row| row[dim])
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            });
        Some((
            self.x_stats.denormalise(dim, lo),
            self.x_stats.denormalise(dim, hi),
        ))
    }

    /// Number of episode starts recorded in the context.
    pub fn episode_start_count(&self) -> usize {
        self.start_states.len() / self.state_dims
    }

    /// State of episode start `i`.
    pub fn episode_start(&self, i: usize) -> &[f32] {
        &self.start_states[i * self.state_dims..(i + 1) * self.state_dims]
    }

    /// Keys and values of layer `l`, as [`crate::model::Layer::forward_full`] stores them.
    pub(crate) fn layer_kv(&self, l: usize) -> KvSlices<'_> {
        self.cache.layer(l, self.config.nlayers)
    }

    /// Bytes of the key/value cache (what every query reads besides the weights).
    pub fn cache_bytes(&self) -> usize {
        self.cache.bytes()
    }

    /// The fingerprint of the model that encoded this context.
    pub fn model_fingerprint(&self) -> u64 {
        self.model_fingerprint
    }

    pub(crate) fn check_model(&self, model: &Model) -> Result<(), Error> {
        if self.config != model.config || self.model_fingerprint != model.fingerprint {
            return Err(Error::ContextModelMismatch);
        }
        Ok(())
    }
}
