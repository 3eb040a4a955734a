//! Table 1 of the paper: for each environment, PPO trained only inside OSWM, PPO on the
//! real environment, and random actions; the best checkpoint (evaluated every
//! `eval_every` steps on 10 real episodes) tested on 100 real episodes, and the last
//! checkpoint on the same episodes (for PPO on the real environment too: how much of a
//! late fall is PPO's own, not the model's); mean ± std over seeds; learning curves
//! (mean, best and worst seed) like the paper's Fig. 2.

use super::mean_std;
use crate::plan::{plan, PlanObjective, PlanRun};
use crate::solve::{
    action_repeat, solve, solve_in_mlp_ensemble, train_and_test, Protocol, SolveOptions,
    SolveResult, WorldModel, ENSEMBLE_MEMBERS,
};
use crate::world_model::{random_action, Strategy};
use crate::Result;
use oswm_env::{ActionRepeat, Env};
use oswm_plot::{line_chart, Labels, Series, PALETTE};
use oswm_rng::Rng;
use std::fmt::Write as _;
use std::path::Path;

/// Mean real return of uniformly random actions over `episodes` episodes.
pub fn random_return(name: &str, episodes: usize, seed: u64) -> Result<f64> {
    let mut env = ActionRepeat {
        inner: crate::protocol::make(name)?,
        k: action_repeat(name),
    };
    let mut rng = Rng::new(seed, &[0x4A4D]);
    let space = env.action_space();
    let mut total = 0.0;
    for _ in 0..episodes {
        env.reset(&mut rng);
        loop {
            let s = env.step(&random_action(&space, &mut rng))?;
            total += s.reward;
            if s.terminated || s.truncated {
                break;
            }
        }
    }
    Ok(total / episodes as f64)
}

/// Options of the experiment.
#[derive(Debug, Clone)]
pub struct Table1Options {
    /// Also PPO inside the MLP ensemble fitted on each context (the MLP-ensemble-PPO
    /// column; "-" without it).
    pub mlp_ensemble: bool,
    /// Environments.
    pub envs: Vec<String>,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Steps, rollout length, evaluation and context collection.
    pub protocol: Protocol,
    /// Fine-tune the model on each run's context first (OSWM-PPO becomes fine-tuned
    /// OSWM-PPO; the markdown says so).
    pub finetune: Option<oswm_train::finetune::FinetuneOptions>,
    /// Penalise or end imagined steps where a context ensemble disagrees (the markdown
    /// says so).
    pub uncertainty: Option<crate::world_model::UncertaintyOptions>,
    /// Also model-predictive control on the real environment (the OSWM-MPC columns, and
    /// MLP-ensemble-MPC with `mlp_ensemble`); "-" without it.
    pub mpc: Option<MpcOptions>,
}

/// The MPC columns' test episodes; the planner is `oswm plan`'s per-environment default
/// ([`crate::protocol::plan_defaults`]), planning for the model's own reward and, where
/// one is written for the environment, for the known cost.
#[derive(Debug, Clone, Copy)]
pub struct MpcOptions {
    /// Real test episodes per seed (MPC plans at every real step, so fewer than PPO's
    /// 100).
    pub episodes: usize,
    /// Whether each environment's plan-default baseline for the objective
    /// ([`crate::protocol::PlanDefaults::setup_for`]) replaces the model's, as `oswm plan`
    /// does with no `--baseline` (false where the command line names one). A row's
    /// fine-tuning applies where the run fine-tunes with no options of its own.
    pub plan_baselines: bool,
}

/// The learning curves of `runs` under `title`.
fn curves_png(title: &str, runs: &[SolveResult], path: &Path) -> std::io::Result<()> {
    if runs.is_empty() || runs[0].curve.is_empty() {
        return Ok(());
    }
    let len = runs.iter().map(|r| r.curve.len()).min().unwrap_or(0);
    let at = |i: usize| runs[0].curve[i].0 as f64;
    let mean: Vec<(f64, f64)> = (0..len)
        .map(|i| {
            (
                at(i),
                runs.iter().map(|r| r.curve[i].1).sum::<f64>() / runs.len() as f64,
            )
        })
        .collect();
    let finals: Vec<f64> = runs.iter().map(|r| r.test_return).collect();
    let best = (0..runs.len())
        .max_by(|&a, &b| finals[a].total_cmp(&finals[b]))
        .unwrap_or(0);
    let worst = (0..runs.len())
        .min_by(|&a, &b| finals[a].total_cmp(&finals[b]))
        .unwrap_or(0);
    let pts = |k: usize| -> Vec<(f64, f64)> {
        runs[k].curve[..len]
            .iter()
            .map(|(s, r)| (*s as f64, *r))
            .collect()
    };
    let (b, w) = (pts(best), pts(worst));
    line_chart(
        &Labels {
            title,
            x: "PPO steps inside OSWM",
            y: "real return (10 evaluation episodes)",
        },
        &[
            Series {
                name: "mean over seeds",
                points: &mean,
                color: PALETTE[0],
            },
            Series {
                name: "best seed",
                points: &b,
                color: PALETTE[3],
            },
            Series {
                name: "worst seed",
                points: &w,
                color: PALETTE[2],
            },
        ],
        false,
        path,
    )
}

/// Runs the experiment into `out` (`table1.md`, `table1_{env}.png`); returns the table.
pub fn run(
    model: &crate::model_file::ModelFile,
    opts: &Table1Options,
    out: &Path,
) -> Result<String> {
    std::fs::create_dir_all(out).map_err(|e| crate::Error::io(out, e))?;
    let mut table = String::from(
        "| env | OSWM-PPO | OSWM-PPO, last checkpoint | MLP-ensemble-PPO (fit) | OSWM-MPC, model's reward | OSWM-MPC, known cost | MLP-ensemble-MPC | PPO (real env) | PPO (real env), last checkpoint | random | paper OSWM-PPO | paper PPO | paper random |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for name in &opts.envs {
        crate::protocol::make(name)?;
        let mut oswm_runs = Vec::new();
        let mut real_runs = Vec::new();
        let mut randoms = Vec::new();
        let (mut mlp_runs, mut fits) = (Vec::new(), Vec::new());
        // Per seed: the mean real return over the MPC test episodes, and ms per step;
        // OSWM planning for its own reward, for the known cost, the MLP ensemble for the
        // environment's default objective.
        let (mut mpc_oswm, mut mpc_known, mut mpc_mlp) = (Vec::new(), Vec::new(), Vec::new());
        let plan_defaults = crate::protocol::plan_defaults(name);
        let has_known_cost = crate::plan::KnownCost::new(name).is_some();
        for &seed in &opts.seeds {
            let so = SolveOptions {
                env: name.clone(),
                seed,
                protocol: opts.protocol,
                strategy: Strategy::Random,
                context_starts: false,
                finetune: opts.finetune,
                uncertainty: opts.uncertainty,
            };
            oswm_runs.push(solve(model, &so, None)?);
            if opts.mlp_ensemble {
                let (mlp, fit_s) = solve_in_mlp_ensemble(&SolveOptions {
                    finetune: None,
                    uncertainty: None,
                    ..so.clone()
                })?;
                mlp_runs.push(mlp.test_return);
                fits.push(fit_s);
            }
            let mut real = ActionRepeat {
                inner: crate::protocol::make(name)?,
                k: action_repeat(name),
            };
            real_runs.push(train_and_test(
                &mut real,
                name,
                &so,
                &format!("PPO {name} seed {seed}"),
            )?);
            randoms.push(random_return(name, 100, seed)?);
            if let Some(mpc) = &opts.mpc {
                let run = |world_model: WorldModel, finetune, objective| PlanRun {
                    env: name.clone(),
                    config: oswm_infer::plan::PlanConfig {
                        method: plan_defaults.method,
                        horizon: plan_defaults.horizon,
                        population: plan_defaults.population,
                        iterations: plan_defaults.iterations,
                        ..Default::default()
                    },
                    episodes: mpc.episodes,
                    seed,
                    finetune,
                    objective,
                    world_model,
                    correction: plan_defaults.correction,
                    grow_context: None,
                    baseline: plan_defaults
                        .setup_for(objective)
                        .baseline
                        .filter(|_| mpc.plan_baselines),
                };
                let oswm = |objective| {
                    // The row's fine-tuning where the run asks for none, as `oswm plan`.
                    let setup = plan_defaults.setup_for(objective);
                    let finetune = opts.finetune.or_else(|| setup.finetune_options(seed));
                    plan(Some(model), &run(WorldModel::Oswm, finetune, objective))
                        .map(|r| (mean_std(&r.returns).0, r.ms_per_step))
                };
                mpc_oswm.push(oswm(PlanObjective::Model)?);
                if has_known_cost {
                    mpc_known.push(oswm(PlanObjective::Known)?);
                }
                if opts.mlp_ensemble {
                    let r = plan(
                        None,
                        &run(WorldModel::MlpEnsemble, None, plan_defaults.objective),
                    )?;
                    mpc_mlp.push((mean_std(&r.returns).0, r.ms_per_step));
                }
            }
            crate::errln!(
                "{name} seed {seed}: OSWM-PPO {:.2} (best at step {}; the last checkpoint {:.2}), PPO {:.2} (best at step {}; the last checkpoint {:.2}), random {:.2}",
                oswm_runs[oswm_runs.len() - 1].test_return,
                oswm_runs[oswm_runs.len() - 1].best_step,
                oswm_runs[oswm_runs.len() - 1].last_test_return,
                real_runs[real_runs.len() - 1].test_return,
                real_runs[real_runs.len() - 1].best_step,
                real_runs[real_runs.len() - 1].last_test_return,
                randoms[randoms.len() - 1]
            );
        }
        let cell = |v: &[f64]| {
            let (m, s) = mean_std(v);
            format!("{m:.1} ± {s:.1}")
        };
        let o: Vec<f64> = oswm_runs.iter().map(|r| r.test_return).collect();
        let o_last: Vec<f64> = oswm_runs.iter().map(|r| r.last_test_return).collect();
        let p: Vec<f64> = real_runs.iter().map(|r| r.test_return).collect();
        let p_last: Vec<f64> = real_runs.iter().map(|r| r.last_test_return).collect();
        let paper = crate::protocol::of(name).map(|p| p.paper_table1);
        let pc = |i: usize| {
            paper.map_or("-".to_string(), |v| {
                format!("{:.1} ± {:.1}", v[i].0, v[i].1)
            })
        };
        let mpc_cell = |runs: &[(f64, f64)]| {
            if runs.is_empty() {
                return "-".to_string();
            }
            let returns: Vec<f64> = runs.iter().map(|r| r.0).collect();
            let ms: Vec<f64> = runs.iter().map(|r| r.1).collect();
            format!("{} ({:.0} ms/step)", cell(&returns), mean_std(&ms).0)
        };
        let _ = writeln!(
            table,
            "| {name} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            cell(&o),
            cell(&o_last),
            if opts.mlp_ensemble {
                format!("{} ({:.0} s)", cell(&mlp_runs), mean_std(&fits).0)
            } else {
                "-".to_string()
            },
            mpc_cell(&mpc_oswm),
            mpc_cell(&mpc_known),
            mpc_cell(&mpc_mlp),
            cell(&p),
            cell(&p_last),
            cell(&randoms),
            pc(0),
            pc(1),
            pc(2)
        );
        let png = out.join(format!("table1_{name}.png"));
        // The title says which model PPO trained in, and with which options.
        let mut title = format!(
            "{name}: PPO trained inside {}OSWM",
            if opts.finetune.is_some() {
                "fine-tuned "
            } else {
                ""
            }
        );
        if let Some(u) = &opts.uncertainty {
            let _ = write!(
                title,
                " (penalty {}, max spread {}{}{})",
                u.penalty,
                u.max_spread,
                if u.range_margin.is_finite() {
                    format!(", range margin {}", u.range_margin)
                } else {
                    String::new()
                },
                // Short: the chart's title is one line of about 90 characters.
                u.halt_penalty
                    .map_or(String::new(), |k| format!(", halt {k}"))
            );
        }
        curves_png(&title, &oswm_runs, &png).map_err(|e| crate::Error::io(&png, e))?;
        crate::errln!(
            "{name}: OSWM-PPO {} | PPO {} | random {}",
            cell(&o),
            cell(&p),
            cell(&randoms)
        );
    }
    if let Some(f) = &opts.finetune {
        let _ = writeln!(
            table,
            "\nOSWM-PPO here is fine-tuned OSWM: the model was fine-tuned on each run's \
             context first (at most {} steps or {} s, lr {:e}, pull towards the pretrained \
             weights {}, trainable: {}).",
            f.steps,
            f.seconds,
            f.lr,
            f.l2_to_start,
            f.trainable.name()
        );
    }
    if let Some(u) = &opts.uncertainty {
        let _ = writeln!(
            table,
            "\nOSWM-PPO here trains with a context ensemble of {} bootstrap members: reward \
             minus {} x spread, episodes {} where the spread exceeds {}{}.",
            u.members,
            u.penalty,
            u.halt_penalty.map_or("truncated".to_string(), |k| format!(
                "terminated with {k} more taken off the reward (MOReL's halt)"
            )),
            u.max_spread,
            if u.range_margin.is_finite() {
                format!(
                    " or a state leaves the context's range by more than {} of its stds",
                    u.range_margin
                )
            } else {
                String::new()
            }
        );
    }
    if opts.protocol.anneal_lr {
        let _ = writeln!(
            table,
            "\nPPO here (inside the world models and on the real environment) decays its \
             learning rate linearly to 0 over the run (`--anneal-lr`); the paper's is constant."
        );
    }
    if opts.mlp_ensemble {
        let _ = writeln!(
            table,
            "\nMLP-ensemble-PPO: PPO under the same protocol inside {ENSEMBLE_MEMBERS} MLPs (two \
         hidden layers of 200, delta targets, inputs and targets standardised) fitted on the \
         same 1,000 context transitions; in brackets the mean fitting time on this machine."
        );
    }
    if let Some(mpc) = &opts.mpc {
        let mut settings = String::new();
        for name in &opts.envs {
            let d = crate::protocol::plan_defaults(name);
            let _ = write!(
                settings,
                "{}{name} H={} P={} I={}",
                if settings.is_empty() { "" } else { ", " },
                d.horizon,
                d.population,
                d.iterations
            );
        }
        let _ = writeln!(
            table,
            "\nOSWM-MPC / MLP-ensemble-MPC: `oswm plan` in that world model (CEM with each \
             environment's defaults: {settings}) from its own context of 1,000 random \
             transitions, planning for the model's predicted reward, or for the cost written \
             from the environment's definition (\"known cost\": {}; \"-\" elsewhere); the MLP \
             ensemble for the known cost where there is one. Mean ± std over seeds of the \
             mean real return over {} episodes per seed, and the milliseconds per control step.",
            crate::plan::KnownCost::ENVS,
            mpc.episodes
        );
    }
    let md = out.join("table1.md");
    crate::files::write_atomic(&md, table.as_bytes())?;
    Ok(table)
}
