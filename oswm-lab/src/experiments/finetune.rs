//! `oswm experiment finetune` and `oswm experiment context-size`: one-step error against
//! context size for plain OSWM, OSWM fine-tuned on its context (`finetune` only), least
//! squares and the 5-MLP ensemble (next-state and delta targets), all given the same
//! random-action transitions, as a table and one plot per environment. Errors are normalised
//! MSE in the context's next-state space ([`super::evaluation::next_state_stats`]) on a
//! test set of 500 further random-action transitions; each row also gives the fitting
//! times, and the held-out loss of the fine-tuning before and after, where overfitting
//! would show.

use super::evaluation::{
    ensemble_predictor, least_squares, least_squares_predictor, next_state_stats,
    one_step_mse_per_term, oswm_predictor,
};
use crate::baselines::Ensemble;
use crate::model_file::ModelFile;
use crate::world_model::random_transitions;
use crate::Result;
use oswm_infer::{Context, Model, Target};
use oswm_rng::Rng;
use oswm_train::finetune::FinetuneOptions;
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

/// What to run.
#[derive(Debug, Clone)]
pub struct FinetuneExperiment {
    /// Environments.
    pub envs: Vec<String>,
    /// Context sizes (transitions).
    pub sizes: Vec<usize>,
    /// Seed of contexts, test sets, fits and fine-tuning.
    pub seed: u64,
    /// How to fine-tune; None (`context-size`) leaves the fine-tuned column out.
    pub finetune: Option<FinetuneOptions>,
    /// MLP ensemble members (0 skips the ensembles).
    pub ensemble: usize,
}

fn fmt(v: f64) -> String {
    if v.is_nan() {
        "-".into()
    } else {
        format!("{v:.3e}")
    }
}

/// One basis's name where every output has it, else each output's, comma-separated.
fn bases_name(bases: &[oswm_infer::Basis]) -> String {
    match bases.first() {
        Some(b) if bases.iter().all(|x| x == b) => b.name().to_string(),
        _ => bases.iter().map(|b| b.name()).collect::<Vec<_>>().join(","),
    }
}

/// The mean of per-term errors: the one-step error of the main table.
fn mean(terms: &[f64]) -> f64 {
    terms.iter().sum::<f64>() / terms.len().max(1) as f64
}

/// The CPU's model name (Linux) and the engine's kernel path, for the timing columns.
fn cpu_name() -> String {
    format!(
        "{} ({:?} kernels)",
        oswm_matmul::cpu_name(),
        oswm_infer::cpu::detected()
    )
}

/// The one-step errors of one environment against context size, as a plot.
fn curves_png(name: &str, curves: &[(&str, Vec<(f64, f64)>)], path: &Path) -> Result<()> {
    use oswm_plot::{line_chart, Labels, Series, PALETTE};
    let series: Vec<Series> = curves
        .iter()
        .zip(PALETTE)
        .filter(|((_, pts), _)| pts.iter().any(|p| p.1.is_finite()))
        .map(|((n, pts), color)| Series {
            name: n,
            points: pts,
            color,
        })
        .collect();
    let title = format!("{name}: one-step error against context size");
    let labels = Labels {
        title: &title,
        x: "context transitions (random actions)",
        y: "normalised MSE, 500 test transitions (log)",
    };
    line_chart(&labels, &series, true, path).map_err(|e| crate::Error::io(path, e))
}

/// Runs the experiment into `out` (`finetune.md`, or `context_size.md` without
/// fine-tuning, and a PNG per environment); returns the table.
pub fn run(file: &ModelFile, opts: &FinetuneExperiment, out: &Path) -> Result<String> {
    std::fs::create_dir_all(out).map_err(|e| crate::Error::io(out, e))?;
    let prefix = if opts.finetune.is_some() {
        "finetune"
    } else {
        "context_size"
    };
    let how = match &opts.finetune {
        Some(f) => format!(
            "Fine-tuning: at most {} steps or {} s, lr {:e}, pull towards the pretrained \
             weights {}, trainable: {}, {} splits a step, {:.0} % held out.",
            f.steps,
            f.seconds,
            f.lr,
            f.l2_to_start,
            f.trainable.name(),
            f.splits_per_step,
            100.0 * f.holdout_fraction,
        ),
        None => "No fine-tuning (its columns are -).".to_string(),
    };
    let mut table = format!(
        "One-step normalised MSE on 500 random-action test transitions; contexts of random \
         actions, episodes cut at 50 steps; seed {}. {how} Times in seconds on {}.\n\n\
         | env | context | OSWM | fine-tuned OSWM | least squares | MLP ensemble (next state) \
         | MLP ensemble (delta) | fine-tune s (steps) | held-out loss before -> after | \
         ensemble fit s | OSWM's baseline (for auto: the linear and quadratic terms; each \
         held-out block's rows fitted and errors of none / linear / quadratic, averaged over the \
         outputs) |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
        opts.seed,
        cpu_name()
    );
    // Rows of the per-term table: one a model, environment and context size.
    let mut per_term = String::from(
        "\nThe same errors per term: each next-state dimension in the environment's order \
         (s'1, s'2, ..), then the reward (r), so the columns differ between environments.\n\n\
         | env | context | model | s'1 / s'2 / .. / r |\n|---|---|---|---|\n",
    );
    let rf = file.model.config.reward_feature();
    // Under `auto`, what it chose by: each held-out block's error per output and basis,
    // and the candidate mixture's (`auto_scores.csv`), so that a rule can be judged
    // again from the file without encoding anything.
    let mut auto_scores = String::from(AUTO_SCORES_HEADER);
    for name in &opts.envs {
        let mut env = crate::protocol::make(name)?;
        let mut rng = Rng::new(opts.seed, &[0x7E57]);
        let test = random_transitions(env.as_mut(), 500, &mut rng)?;
        let tests = [test];
        let mut curves: Vec<(&str, Vec<(f64, f64)>)> = [
            "OSWM",
            "fine-tuned OSWM",
            "least squares",
            "MLP ensemble (next state)",
            "MLP ensemble (delta)",
        ]
        .iter()
        .map(|n| (*n, Vec::new()))
        .collect();
        for &n in &opts.sizes {
            let mut rng = Rng::new(opts.seed, &[0xC0_47E7, n as u64]);
            let tr = random_transitions(env.as_mut(), n, &mut rng)?;
            let ys = next_state_stats(&file.model.config, &tr);
            // The basis the OSWM column used, and for `auto` the cross-validated errors it
            // chose by.
            let (bases, scores) = match file.model.config.baseline.fixed() {
                Some(b) => (vec![b; tr.state_dims() + 1], String::new()),
                None => {
                    let sc = Context::basis_scores(&file.model, &tr)?;
                    write_auto_scores(&mut auto_scores, name, n, &sc);
                    let folds: Vec<String> = sc
                        .folds
                        .iter()
                        .map(|f| {
                            let e: Vec<String> = f.mean().iter().map(|v| fmt(*v)).collect();
                            format!("{}: {}", f.rows, e.join(" / "))
                        })
                        .collect();
                    let t = sc.terms;
                    let how = format!(" (terms {} / {}; {})", t[1], t[2], folds.join("; "));
                    (sc.choice(), how)
                }
            };
            let terms_of_basis = |m: &Model| -> Result<Vec<f64>> {
                let ctx = Context::encode_bases(m, &tr, &bases)?;
                let mut p = oswm_predictor(m, &ctx);
                one_step_mse_per_term(&ys, rf, &tests, &mut *p)
            };
            let plain_terms = terms_of_basis(&file.model)?;
            let plain = mean(&plain_terms);
            let label = format!("{name} n={n}: ");
            let (tuned_mse, report) = match &opts.finetune {
                Some(f) => {
                    let (bytes, report) = file.finetuned_bytes(&tr, f, &label)?;
                    let tuned = Model::from_safetensors(&bytes)?;
                    (mean(&terms_of_basis(&tuned)?), Some(report))
                }
                None => (f64::NAN, None),
            };
            let w = least_squares(&tr);
            let mut p = least_squares_predictor(&w);
            let ls_terms = one_step_mse_per_term(&ys, rf, &tests, &mut *p)?;
            let ls = mean(&ls_terms);
            let (mut mlp, mut fit_s) = ([f64::NAN; 2], f64::NAN);
            let mut mlp_delta_terms = vec![f64::NAN; plain_terms.len()];
            if opts.ensemble > 0 {
                let t0 = Instant::now();
                for (k, target) in [Target::NextState, Target::Delta].into_iter().enumerate() {
                    let e = Ensemble::fit(&tr, opts.ensemble, opts.seed, target);
                    if k == 0 {
                        fit_s = t0.elapsed().as_secs_f64();
                    }
                    let mut p = ensemble_predictor(&e);
                    let terms = one_step_mse_per_term(&ys, rf, &tests, &mut *p)?;
                    mlp[k] = mean(&terms);
                    if target == Target::Delta {
                        mlp_delta_terms = terms;
                    }
                }
            }
            for (curve, v) in curves
                .iter_mut()
                .zip([plain, tuned_mse, ls, mlp[0], mlp[1]])
            {
                curve.1.push((n as f64, v));
            }
            let tuning = match &report {
                Some(report) => {
                    let held = |step: u64| {
                        report
                            .history
                            .iter()
                            .find(|r| r.step == step)
                            .and_then(|r| r.holdout_loss)
                            .map_or("-".to_string(), |v| format!("{v:.4}"))
                    };
                    format!(
                        "{:.1} ({}) | {} -> {} (step {})",
                        report.seconds,
                        report.steps,
                        held(0),
                        held(report.best_step),
                        report.best_step
                    )
                }
                None => "- | -".to_string(),
            };
            // No ensemble fitted (`--ensemble 0`): no fitting time either.
            let fit = if fit_s.is_nan() {
                "-".to_string()
            } else {
                format!("{fit_s:.1}")
            };
            let row = format!(
                "| {name} | {n} | {} | {} | {} | {} | {} | {tuning} | {fit} | {}{scores} |",
                fmt(plain),
                fmt(tuned_mse),
                fmt(ls),
                fmt(mlp[0]),
                fmt(mlp[1]),
                bases_name(&bases),
            );
            crate::errln!("{row}");
            let _ = writeln!(table, "{row}");
            for (model, terms) in [
                ("OSWM", &plain_terms),
                ("least squares", &ls_terms),
                ("MLP ensemble (delta)", &mlp_delta_terms),
            ] {
                if terms.iter().all(|v| v.is_nan()) {
                    continue; // no ensemble fitted (`--ensemble 0`)
                }
                let cells: Vec<String> = terms.iter().map(|v| fmt(*v)).collect();
                let _ = writeln!(
                    per_term,
                    "| {name} | {n} | {model} | {} |",
                    cells.join(" / ")
                );
            }
        }
        let png = out.join(format!("{prefix}_{name}.png"));
        curves_png(name, &curves, &png)?;
        let _ = writeln!(table, "\n![{name}]({prefix}_{name}.png)\n");
    }
    table.push_str(&per_term);
    let _ = writeln!(
        table,
        "\nCommand: `oswm experiment {} --baseline {} --envs {} --sizes {} --seed {}`.",
        prefix.replace('_', "-"),
        file.model.config.baseline.name(),
        opts.envs.join(","),
        opts.sizes
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
            .join(","),
        opts.seed
    );
    if file.model.config.baseline.fixed().is_none() {
        let csv = out.join("auto_scores.csv");
        crate::files::write_atomic(&csv, auto_scores.as_bytes())?;
    }
    let md = out.join(format!("{prefix}.md"));
    crate::files::write_atomic(&md, table.as_bytes())?;
    Ok(table)
}

/// `auto_scores.csv`'s columns: the environment, the context's transitions, the held-out
/// block (from 0) and the rows fitted without it, the output (the state dimensions from
/// 0, then the reward: `r`), each basis's error on the block in units of the output's
/// variance over the context, and the candidate mixture's error on the block (the
/// geometric mean over the outputs, the same on each of the block's lines; empty where
/// the per-output choice is one basis for every output).
const AUTO_SCORES_HEADER: &str = "env,context,block,rows,output,none,linear,quadratic,mixture\n";

/// Appends `scores`' lines for `env` at `n` transitions to `csv`.
fn write_auto_scores(csv: &mut String, env: &str, n: usize, scores: &oswm_infer::BasisScores) {
    let outputs = scores.outputs;
    for (k, fold) in scores.folds.iter().enumerate() {
        let mixture = scores
            .mixture
            .as_ref()
            .map_or(String::new(), |(_, e)| format!("{:e}", e[k]));
        for (j, e) in fold.errors.iter().enumerate() {
            let output = if j + 1 == outputs {
                "r".to_string()
            } else {
                j.to_string()
            };
            let _ = writeln!(
                csv,
                "{env},{n},{k},{},{output},{:e},{:e},{:e},{mixture}",
                fold.rows, e[0], e[1], e[2]
            );
        }
    }
}
