//! What the one-step experiments share (proxy loss, context size, fine-tuning,
//! uncertainty): test sets drawn around an expert, the least-squares fit, the error of a
//! predictor in a context's normalised next-state space, and the experts themselves.

use crate::world_model::collect_with_random_fraction;
use crate::Result;
use oswm_infer::context::layout_y;
use oswm_infer::{Context, FeatureStats, Model, ModelConfig, Target, Transitions, Workspace};
use oswm_infer::{Predictions, Queries};
use oswm_rl::ppo::Policy;
use oswm_rng::Rng;
use std::path::Path;

/// A test set: `n` of `pool` transitions at each random fraction.
pub fn test_set(
    env: &str,
    expert: &Policy,
    n: usize,
    pool: usize,
    rng: &mut Rng,
) -> Result<Vec<Transitions>> {
    let mut e = crate::protocol::make(env)?;
    let mut out = Vec::new();
    for p in [0.0, 0.5, 1.0] {
        let all = collect_with_random_fraction(e.as_mut(), expert, p, pool, 50, rng)?;
        let pick = rng.permutation(all.len());
        let mut sub = Transitions::new(all.state_dims(), all.action_space())?;
        for &i in pick.iter().take(n) {
            sub.push(
                all.state(i),
                all.action(i),
                all.next_state(i),
                all.reward(i),
                false,
            )?;
        }
        out.push(sub);
    }
    Ok(out)
}

/// Squared error of one prediction in the context's normalised target space, summed over
/// the next-state dims and the reward; returns the sum and the number of terms.
/// Adds each term's squared normalised error (the next-state dims, then the reward) of one
/// prediction into `sums` (`[state dims + 1]`).
fn add_normalised_se(
    ys: &FeatureStats,
    reward_feature: usize,
    pred: (&[f32], f32),
    truth: (&[f32], f32),
    sums: &mut [f64],
) {
    let terms = pred
        .0
        .iter()
        .zip(truth.0)
        .enumerate()
        .map(|(j, (p, t))| (j, *p, *t));
    let reward = std::iter::once((reward_feature, pred.1, truth.1));
    for (sum, (j, p, t)) in sums.iter_mut().zip(terms.chain(reward)) {
        *sum += (ys.normalise(j, p) as f64 - ys.normalise(j, t) as f64).powi(2);
    }
}

/// Least squares `[s', r] ~ W [s, a, 1]` on the context (a tiny ridge keeps constant
/// features solvable); returns the coefficient matrix `[inputs, outputs]`.
#[allow(clippy::needless_range_loop)]
pub fn least_squares(ctx: &Transitions) -> Vec<Vec<f64>> {
    let (ds, da) = (ctx.state_dims(), ctx.action_space().dims());
    let k = ds + da + 1;
    let row = |i: usize| -> Vec<f64> {
        ctx.state(i)
            .iter()
            .chain(ctx.action(i))
            .map(|v| *v as f64)
            .chain(std::iter::once(1.0))
            .collect()
    };
    let mut xtx = vec![vec![0.0; k]; k];
    let mut xty = vec![vec![0.0; ds + 1]; k];
    for i in 0..ctx.len() {
        let x = row(i);
        let y: Vec<f64> = ctx
            .next_state(i)
            .iter()
            .map(|v| *v as f64)
            .chain(std::iter::once(ctx.reward(i) as f64))
            .collect();
        for a in 0..k {
            for b in 0..k {
                xtx[a][b] += x[a] * x[b];
            }
            for (c, yc) in y.iter().enumerate() {
                xty[a][c] += x[a] * yc;
            }
        }
    }
    let scale = (0..k).map(|a| xtx[a][a]).fold(0.0f64, f64::max).max(1.0);
    for (a, r) in xtx.iter_mut().enumerate() {
        r[a] += 1e-10 * scale;
    }
    // Gauss-Jordan elimination with partial pivoting on [X^T X | X^T Y].
    for col in 0..k {
        let piv = (col..k)
            .max_by(|&a, &b| xtx[a][col].abs().total_cmp(&xtx[b][col].abs()))
            .unwrap_or(col);
        xtx.swap(col, piv);
        xty.swap(col, piv);
        let d = xtx[col][col];
        if d.abs() < 1e-300 {
            continue;
        }
        for b in 0..k {
            xtx[col][b] /= d;
        }
        for c in 0..=ds {
            xty[col][c] /= d;
        }
        for a in 0..k {
            if a != col {
                let f = xtx[a][col];
                if f != 0.0 {
                    for b in 0..k {
                        xtx[a][b] -= f * xtx[col][b];
                    }
                    for c in 0..=ds {
                        xty[a][c] -= f * xty[col][c];
                    }
                }
            }
        }
    }
    xty
}

/// Statistics of a context's `[s', 0.., r]` rows laid out as a next-state model's `y`:
/// the space every model's error is measured in, whatever its target (a delta model's own
/// `y` statistics are those of `s' - s`).
pub fn next_state_stats(c: &ModelConfig, tr: &Transitions) -> FeatureStats {
    let c = ModelConfig {
        target: Target::NextState,
        ..*c
    };
    let f = c.features();
    let mut y = vec![0.0; tr.len() * f];
    for (i, row) in y.chunks_exact_mut(f).enumerate() {
        layout_y(&c, tr.state(i), tr.next_state(i), tr.reward(i), row);
    }
    FeatureStats::from_rows(&y, tr.len(), f)
}

/// A world model under test: `(s, a) -> (s', r)` in raw units.
pub type Predictor<'a> = dyn FnMut(&[f32], &[f32]) -> Result<(Vec<f32>, f32)> + 'a;

/// Mean squared one-step error of `predict` over the test sets, per term (each next-state
/// dim and the reward), in the normalised space of `ys`: the mean of
/// [`one_step_mse_per_term`].
pub fn one_step_mse(
    ys: &FeatureStats,
    reward_feature: usize,
    tests: &[Transitions],
    predict: &mut Predictor<'_>,
) -> Result<f64> {
    let terms = one_step_mse_per_term(ys, reward_feature, tests, predict)?;
    Ok(terms.iter().sum::<f64>() / terms.len().max(1) as f64)
}

/// Mean squared one-step error of `predict` over the test sets for each term apart: the
/// next-state dims in order, then the reward (`[state dims + 1]`), in the normalised space
/// of `ys`. Says where a model's error is (a velocity, the reward) where the mean cannot.
pub fn one_step_mse_per_term(
    ys: &FeatureStats,
    reward_feature: usize,
    tests: &[Transitions],
    predict: &mut Predictor<'_>,
) -> Result<Vec<f64>> {
    let terms = tests.first().map_or(0, |t| t.state_dims() + 1);
    let (mut sums, mut n) = (vec![0.0; terms], 0usize);
    for t in tests {
        for i in 0..t.len() {
            let (ns, r) = predict(t.state(i), t.action(i))?;
            let truth = (t.next_state(i), t.reward(i));
            add_normalised_se(ys, reward_feature, (&ns, r), truth, &mut sums);
            n += 1;
        }
    }
    Ok(sums.into_iter().map(|s| s / n.max(1) as f64).collect())
}

/// OSWM with `ctx` as a [`Predictor`].
pub fn oswm_predictor<'a>(model: &'a Model, ctx: &'a Context) -> Box<Predictor<'a>> {
    let mut ws = Workspace::new();
    Box::new(move |s: &[f32], a: &[f32]| {
        let (mut ns, mut r) = (vec![0.0; s.len()], [0.0]);
        ws.predict(
            model,
            ctx,
            Queries::new(s, a),
            Predictions::new(&mut ns, &mut r),
        )?;
        Ok((ns, r[0]))
    })
}

/// Least squares (coefficients of [`least_squares`]) as a [`Predictor`].
pub fn least_squares_predictor(w: &[Vec<f64>]) -> Box<Predictor<'_>> {
    Box::new(move |s: &[f32], a: &[f32]| {
        let x: Vec<f64> = s
            .iter()
            .chain(a)
            .map(|v| *v as f64)
            .chain(std::iter::once(1.0))
            .collect();
        let ds = s.len();
        let pred: Vec<f32> = (0..=ds)
            .map(|c| x.iter().zip(w).map(|(xv, wr)| xv * wr[c]).sum::<f64>() as f32)
            .collect();
        Ok((pred[..ds].to_vec(), pred[ds]))
    })
}

/// The MLP ensemble as a [`Predictor`].
pub fn ensemble_predictor(e: &crate::baselines::Ensemble) -> Box<Predictor<'_>> {
    Box::new(move |s: &[f32], a: &[f32]| {
        let pred = e.predict(s, a);
        Ok((pred[..s.len()].to_vec(), pred[s.len()]))
    })
}

/// The expert for `env`: loaded from `dir/{env}.safetensors`, or trained and saved there.
pub fn expert(env: &str, dir: &Path, steps: usize, seed: u64) -> Result<Policy> {
    let path = dir.join(format!("{env}.safetensors"));
    if path.exists() {
        return crate::expert::load(&path, env);
    }
    let (p, ret) = crate::expert::train(env, steps, seed)?;
    std::fs::create_dir_all(dir).map_err(|e| crate::Error::io(dir, e))?;
    crate::expert::save(&p, env, &path)?;
    crate::errln!(
        "trained expert for {env}: test return {ret:.1}, saved to {}",
        path.display()
    );
    Ok(p)
}
