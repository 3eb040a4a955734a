//! The paper's Table 3: the proxy loss of each context strategy. For each environment a
//! test set of 1,500 transitions (500 each at 0, 50 and 100 % random actions from an
//! expert, each 500 drawn from 5,000), then for each strategy a context of 1,000
//! transitions and the mean squared error of the one-step predictions in the context's
//! normalised target space (next-state dims and reward, z-scored with the context's
//! statistics). Beside OSWM, two models fitted to the same context: least squares on
//! `[s, a, 1]` and an ensemble of 5 MLPs ([`crate::baselines::Ensemble`]).

use crate::world_model::{collect_context, collect_with_random_fraction, Strategy};
use crate::Result;
use oswm_env::ActionRepeat;
use oswm_infer::context::layout_y;
use oswm_infer::{Context, FeatureStats, Model, ModelConfig, Target, Transitions, Workspace};
use oswm_plot::{line_chart, Labels, Series, PALETTE};
use oswm_rl::ppo::{evaluate, Policy};
use oswm_rng::Rng;
use std::fmt::Write as _;
use std::path::Path;

/// Strategies in table order.
pub const STRATEGIES: [(&str, Strategy); 5] = [
    ("random", Strategy::Random),
    ("repeat", Strategy::Repeat),
    ("expert", Strategy::Expert),
    ("p-expert", Strategy::PExpert),
    ("mixture", Strategy::Mixture),
];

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

/// A table cell: `-` where nothing was measured (no ensemble fitted, `--ensemble 0`).
fn cell(v: f64) -> String {
    if v.is_nan() {
        "-".into()
    } else {
        format!("{v:.2e}")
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
        ws.predict(model, ctx, s, a, &mut ns, &mut r)?;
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

/// Proxy losses of OSWM, least squares and the MLP ensemble for one context against the
/// test sets.
pub fn proxy_losses(
    model: &Model,
    ctx_tr: &Transitions,
    tests: &[Transitions],
    ensemble_size: usize,
    seed: u64,
) -> Result<(f64, f64, f64)> {
    let ctx = Context::encode(model, ctx_tr)?;
    let rf = model.config.reward_feature();
    let ys = next_state_stats(&model.config, ctx_tr);
    let mut p = oswm_predictor(model, &ctx);
    let oswm = one_step_mse(&ys, rf, tests, &mut *p)?;
    let w = least_squares(ctx_tr);
    let mut p = least_squares_predictor(&w);
    let ls = one_step_mse(&ys, rf, tests, &mut *p)?;
    let mlp = if ensemble_size > 0 {
        let e = crate::baselines::Ensemble::fit(ctx_tr, ensemble_size, seed, Target::NextState);
        let mut p = ensemble_predictor(&e);
        one_step_mse(&ys, rf, tests, &mut *p)?
    } else {
        f64::NAN
    };
    Ok((oswm, ls, mlp))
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

/// What `oswm experiment proxy-loss` measures.
#[derive(Debug, Clone)]
pub struct ProxyLossOptions<'a> {
    /// Environment names.
    pub envs: Vec<String>,
    /// Folder of the expert policies, trained (and saved there) where missing.
    pub experts: &'a Path,
    /// PPO steps of an expert trained here.
    pub expert_steps: usize,
    /// Members of the MLP ensemble fitted beside OSWM (0: none).
    pub ensemble_size: usize,
    /// Seed of contexts, test sets, experts and the ensemble.
    pub seed: u64,
    /// Measure an int8 copy of the model on the same contexts beside it.
    pub int8: bool,
    /// Fine-tune the model on each context first.
    pub finetune: Option<&'a oswm_train::finetune::FinetuneOptions>,
}

/// Runs the experiment into `out/proxy_loss.md`; returns the table.
pub fn run(
    file: &crate::model_file::ModelFile,
    opts: &ProxyLossOptions,
    out: &Path,
) -> Result<String> {
    let ProxyLossOptions {
        ref envs,
        experts,
        expert_steps,
        ensemble_size,
        seed,
        int8,
        finetune,
    } = *opts;
    use oswm_train::export::{to_safetensors, ExportDtype};
    let model = &file.model;
    let int8_model = if int8 {
        let bytes = to_safetensors(&file.net, &file.params, ExportDtype::Int8);
        Some(
            Model::from_safetensors(&bytes).map_err(|source| crate::Error::Engine {
                context: "int8 copy: ".into(),
                source,
            })?,
        )
    } else {
        None
    };
    let mut growth: Vec<(String, f64)> = Vec::new();
    std::fs::create_dir_all(out).map_err(|e| crate::Error::io(out, e))?;
    let head = STRATEGIES
        .iter()
        .map(|(n, _)| *n)
        .collect::<Vec<_>>()
        .join(" | ");
    let mut table = format!(
        "# Proxy loss of each context strategy (the paper's Table 3)\n\n\
         `oswm experiment proxy-loss --envs {} --ensemble {ensemble_size} --seed {seed}{flag} --out {}`. \
         Contexts: 1,000 transitions, episodes cut at 50 steps and reset at their end (no \
         steps past it: the test set holds none). Test set: 1,500 real transitions, 500 each with 0, 50 and 100 % random actions \
         from the expert's trajectories. Each cell: the MSE over the next-state dimensions \
         and the reward, in the context's normalised target space, of OSWM / least squares \
         on [s, a, 1] / {ensemble}, all fitted on the same 1,000-transition context. The \
         expert is PPO on the real environment; its return is the mean over 100 real \
         episodes.\n\n\
         {int8_note}\
         | env | expert return | {head} | paper (raw MSE) |\n|---|---|---|---|---|---|---|---|\n",
        envs.join(","),
        out.display(),
        ensemble = if ensemble_size == 0 {
            "no MLP ensemble (skipped, NaN)".to_string()
        } else {
            format!("an ensemble of {ensemble_size} MLPs (two hidden layers of 200)")
        },
        flag = if int8 { " --int8" } else { "" },
        int8_note = if int8 {
            "With `--int8`, each cell starts with OSWM / its int8 copy (`oswm quantize`), \
             then the rest as above.\n\n"
        } else {
            ""
        },
    );
    let mut figures = String::from(
        "\nFigures, one per environment: the MSE (log scale) of each strategy, from left to \
         right random, repeat, expert, p-expert, mixture; blue OSWM, red least squares, green \
         the MLP ensemble.\n",
    );
    for env in envs {
        let exp = expert(env, experts, expert_steps, seed)?;
        let mut real = ActionRepeat {
            inner: crate::protocol::make(env)?,
            k: crate::protocol::action_repeat(env),
        };
        let expert_return = evaluate(&exp, &mut real, 100, &mut Rng::new(seed, &[0xE7A1]))?;
        let mut rng = Rng::new(seed, &[0x9A0C5]);
        let tests = test_set(env, &exp, 500, 5000, &mut rng)?;
        let mut cells = Vec::new();
        let mut curves: [Vec<(f64, f64)>; 3] = Default::default();
        for (k, (name, strategy)) in STRATEGIES.into_iter().enumerate() {
            let mut e = crate::protocol::make(env)?;
            let ctx = collect_context(e.as_mut(), strategy, Some(&exp), 1000, (50, 0), &mut rng)?;
            let label = format!("{env} {name}: ");
            let tuned = file.for_context(&ctx, finetune, &label)?;
            let m = tuned.as_ref().unwrap_or(model);
            let (o, l, e) = proxy_losses(m, &ctx, &tests, ensemble_size, seed)?;
            crate::errln!(
                "{env} {name}: OSWM {o:.3e}, least squares {l:.3e}, MLP ensemble {e:.3e}"
            );
            if let Some(m8) = &int8_model {
                let ctx8 = Context::encode(m8, &ctx)?;
                let ys = next_state_stats(&m8.config, &ctx);
                let mut p = oswm_predictor(m8, &ctx8);
                let o8 = one_step_mse(&ys, m8.config.reward_feature(), &tests, &mut *p)?;
                crate::errln!(
                    "{env} {name}: int8 {o8:.3e} ({:+.2} %)",
                    100.0 * (o8 / o - 1.0)
                );
                growth.push((format!("{env} {name}"), o8 / o));
                cells.push(format!("{o:.2e} / {o8:.2e} / {l:.2e} / {}", cell(e)));
            } else {
                cells.push(format!("{o:.2e} / {l:.2e} / {}", cell(e)));
            }
            for (curve, v) in curves.iter_mut().zip([o, l, e]) {
                curve.push((k as f64, v));
            }
        }
        let png = out.join(format!("proxy_loss_{env}.png"));
        let names = ["OSWM", "least squares", "MLP ensemble"];
        let series: Vec<Series> = curves
            .iter()
            .zip(PALETTE)
            .zip(names)
            .map(|((points, color), name)| Series {
                name,
                points,
                color,
            })
            .collect();
        let title = format!("{env}: one-step error by context strategy");
        let labels = Labels {
            title: &title,
            x: "strategy: 0 random, 1 repeat, 2 expert, 3 p-expert, 4 mixture",
            y: "normalised MSE on the test set (log)",
        };
        line_chart(&labels, &series, true, &png).map_err(|e| crate::Error::io(&png, e))?;
        figures.push_str(&format!("\n![{env}](proxy_loss_{env}.png)\n"));
        let paper = crate::protocol::of(env)
            .map(|p| p.paper_table3)
            .map_or("-".into(), |v| {
                v.iter()
                    .map(|x| {
                        if x.is_nan() {
                            "NaN".into()
                        } else {
                            format!("{x}")
                        }
                    })
                    .collect::<Vec<_>>()
                    .join(", ")
            });
        let _ = writeln!(
            table,
            "| {env} | {expert_return:.1} | {} | {paper} |",
            cells.join(" | ")
        );
    }
    if let Some((worst, r)) = growth.iter().max_by(|a, b| a.1.total_cmp(&b.1)) {
        let mean = growth.iter().map(|g| g.1).sum::<f64>() / growth.len() as f64;
        let _ = writeln!(
            table,
            "\nint8 / f32 one-step error over the {} cells: mean {mean:.4}, worst {r:.4} ({worst}).",
            growth.len()
        );
    }
    if let Some(f) = finetune {
        let _ = writeln!(
            table,
            "\nOSWM here is fine-tuned on each context first (at most {} steps or {} s, lr \
             {:e}, pull {}, trainable: {}).",
            f.steps,
            f.seconds,
            f.lr,
            f.l2_to_start,
            f.trainable.name()
        );
    }
    let md = out.join("proxy_loss.md");
    crate::files::write_atomic(&md, format!("{table}{figures}").as_bytes())?;
    Ok(table)
}
