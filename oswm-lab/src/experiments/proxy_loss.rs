//! The paper's Table 3: the proxy loss of each context strategy. For each environment a
//! test set of 1,500 transitions (500 each at 0, 50 and 100 % random actions from an
//! expert, each 500 drawn from 5,000), then for each strategy a context of 1,000
//! transitions and the mean squared error of the one-step predictions in the context's
//! normalised target space (next-state dims and reward, z-scored with the context's
//! statistics). Beside OSWM, two models fitted to the same context: least squares on
//! `[s, a, 1]` and an ensemble of 5 MLPs ([`crate::baselines::Ensemble`]).

use super::evaluation::{
    ensemble_predictor, expert, least_squares, least_squares_predictor, next_state_stats,
    one_step_mse, oswm_predictor, test_set,
};
use crate::world_model::{collect_context, Strategy};
use crate::Result;
use oswm_env::ActionRepeat;
use oswm_infer::{Context, Model, Target, Transitions};
use oswm_plot::{line_chart, Labels, Series, PALETTE};
use oswm_rl::ppo::evaluate;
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

/// A table cell: `-` where nothing was measured (no ensemble fitted, `--ensemble 0`).
fn cell(v: f64) -> String {
    if v.is_nan() {
        "-".into()
    } else {
        format!("{v:.2e}")
    }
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
