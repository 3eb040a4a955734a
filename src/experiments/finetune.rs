//! `oswm experiment finetune`: one-step error against context size for plain OSWM,
//! OSWM fine-tuned on its context, least squares and the 5-MLP ensemble (next-state and
//! delta targets), all given the same random-action transitions. Errors are normalised
//! MSE in the context's next-state space ([`super::proxy_loss::next_state_stats`]) on a
//! test set of 500 further random-action transitions; each row also gives the fitting
//! times, and the held-out loss of the fine-tuning before and after, where overfitting
//! would show.

use super::proxy_loss::{
    ensemble_predictor, least_squares, least_squares_predictor, next_state_stats, one_step_mse,
    oswm_predictor,
};
use crate::baselines::Ensemble;
use crate::finetune::ModelFile;
use crate::world_model::{collect_context, Strategy};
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
    /// How to fine-tune.
    pub finetune: FinetuneOptions,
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

/// The CPU's model name (Linux) and the engine's kernel path, for the timing columns.
fn cpu_name() -> String {
    let name = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|n| n.trim().to_string())
        })
        .unwrap_or_else(|| "an unnamed CPU".into());
    format!("{name} ({:?} kernels)", oswm_infer::cpu::detected())
}

/// Runs the experiment into `out` (`finetune.md`); returns the table.
pub fn run(file: &ModelFile, opts: &FinetuneExperiment, out: &Path) -> Result<String, String> {
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let f = &opts.finetune;
    let mut table = format!(
        "One-step normalised MSE on 500 random-action test transitions; contexts of random \
         actions, episodes cut at 50 steps; seed {}. Fine-tuning: at most {} steps or {} s, \
         lr {:e}, pull towards the pretrained weights {}, trainable: {}, {} splits a step, \
         {:.0} % held out. Times in seconds on {}.\n\n\
         | env | context | OSWM | fine-tuned OSWM | least squares | MLP ensemble (next state) \
         | MLP ensemble (delta) | fine-tune s (steps) | held-out loss before -> after | \
         ensemble fit s |\n|---|---|---|---|---|---|---|---|---|---|\n",
        opts.seed,
        f.steps,
        f.seconds,
        f.lr,
        f.l2_to_start,
        f.trainable.name(),
        f.splits_per_step,
        100.0 * f.holdout_fraction,
        cpu_name()
    );
    let rf = file.model.config.reward_feature();
    for name in &opts.envs {
        let mut env = oswm_env::make(name).map_err(|e| format!("{name}: {e}"))?;
        let mut rng = Rng::new(opts.seed, &[0x7E57]);
        let test = collect_context(env.as_mut(), Strategy::Random, None, 500, (50, 0), &mut rng)?;
        let tests = [test];
        for &n in &opts.sizes {
            let mut rng = Rng::new(opts.seed, &[0xC0_47E7, n as u64]);
            let tr = collect_context(env.as_mut(), Strategy::Random, None, n, (50, 0), &mut rng)?;
            let ys = next_state_stats(&file.model.config, &tr);
            let mse_of = |m: &Model| -> Result<f64, String> {
                let ctx = Context::encode(m, &tr).map_err(|e| e.to_string())?;
                let mut p = oswm_predictor(m, &ctx);
                one_step_mse(&ys, rf, &tests, &mut *p)
            };
            let plain = mse_of(&file.model)?;
            let label = format!("{name} n={n}: ");
            let (bytes, report) = file.finetuned_bytes(&tr, f, &label)?;
            let tuned = Model::from_safetensors(&bytes).map_err(|e| e.to_string())?;
            let tuned_mse = mse_of(&tuned)?;
            let w = least_squares(&tr);
            let mut p = least_squares_predictor(&w);
            let ls = one_step_mse(&ys, rf, &tests, &mut *p)?;
            let (mut mlp, mut fit_s) = ([f64::NAN; 2], f64::NAN);
            if opts.ensemble > 0 {
                let t0 = Instant::now();
                for (k, target) in [Target::NextState, Target::Delta].into_iter().enumerate() {
                    let e = Ensemble::fit(&tr, opts.ensemble, opts.seed, target);
                    if k == 0 {
                        fit_s = t0.elapsed().as_secs_f64();
                    }
                    let mut p = ensemble_predictor(&e);
                    mlp[k] = one_step_mse(&ys, rf, &tests, &mut *p)?;
                }
            }
            let held = |step: u64| {
                report
                    .history
                    .iter()
                    .find(|r| r.step == step)
                    .and_then(|r| r.holdout_loss)
                    .map_or("-".to_string(), |v| format!("{v:.4}"))
            };
            let row = format!(
                "| {name} | {n} | {} | {} | {} | {} | {} | {:.1} ({}) | {} -> {} (step {}) | {:.1} |",
                fmt(plain),
                fmt(tuned_mse),
                fmt(ls),
                fmt(mlp[0]),
                fmt(mlp[1]),
                report.seconds,
                report.steps,
                held(0),
                held(report.best_step),
                report.best_step,
                fit_s
            );
            crate::errln!("{row}");
            let _ = writeln!(table, "{row}");
        }
    }
    let _ = writeln!(
        table,
        "\nCommand: `oswm experiment finetune --envs {} --sizes {} --seed {}`.",
        opts.envs.join(","),
        opts.sizes
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
            .join(","),
        opts.seed
    );
    let md = out.join("finetune.md");
    oswm_train::export::write_atomic(&md, table.as_bytes())
        .map_err(|e| format!("{}: {e}", md.display()))?;
    Ok(table)
}
