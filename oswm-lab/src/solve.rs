//! `oswm solve ENV`: the paper's loop for one environment and seed. Collect 1,000 random
//! transitions of the real environment as context, train PPO only inside OSWM, evaluate
//! on the real environment every `--eval-every` steps over 10 deterministic episodes, and
//! test the best checkpoint and the last one on 100 real episodes.

use crate::model_file::ModelFile;
use crate::world_model::{collect_context, OswmEnv, Starts, Strategy, UncertaintyOptions};
use crate::Result;
use oswm_env::{ActionRepeat, Env};
use oswm_infer::{Context, ContextEnsemble, Resample, Target, Transitions};
use oswm_rl::ppo::{evaluate, Policy, Ppo, PpoConfig};
use oswm_rng::Rng;
use oswm_train::finetune::FinetuneOptions;
use std::io::{IsTerminal, Write};

/// The paper's protocol, shared by `solve` and `table1`.
#[derive(Debug, Clone, Copy)]
pub struct Protocol {
    /// PPO steps inside the world model (default: 50k, MountainCar 200k).
    pub steps: Option<usize>,
    /// PPO rollout length (the reference used 128).
    pub n_steps: usize,
    /// Steps between evaluations on the real environment.
    pub eval_every: usize,
    /// Steps the real environment runs past each context episode's end before its reset
    /// (default: [`crate::protocol::past_end`]).
    pub past_end: Option<usize>,
    /// Context transitions (the paper: 1,000).
    pub context: usize,
    /// PPO's learning rate decays linearly to 0 over the run ([`PpoConfig::anneal_lr`]),
    /// inside the world model and on the real environment alike; the paper's is constant.
    pub anneal_lr: bool,
}

/// Options of one run.
#[derive(Debug, Clone)]
pub struct SolveOptions {
    /// Environment name.
    pub env: String,
    /// Seed of context, PPO and evaluation.
    pub seed: u64,
    /// Steps, rollout length, evaluation and context collection.
    pub protocol: Protocol,
    /// Context strategy.
    pub strategy: Strategy,
    /// Episodes start from context episode starts instead of real resets.
    pub context_starts: bool,
    /// Fine-tune the model on the context first (its seed is replaced by the run's).
    pub finetune: Option<FinetuneOptions>,
    /// Penalise or end imagined steps where a context ensemble disagrees.
    pub uncertainty: Option<UncertaintyOptions>,
}

/// The outcome of one run.
#[derive(Debug, Clone)]
pub struct SolveResult {
    /// Mean real return of the best checkpoint over 100 test episodes.
    pub test_return: f64,
    /// Mean real return of the last checkpoint (the policy of the last evaluation) over
    /// the same 100 test episodes: how much of the best survives the rest of the run
    /// (PPO inside a model learns its errors late in a run).
    pub last_test_return: f64,
    /// Its evaluation return (10 episodes).
    pub best_eval: f64,
    /// Step of the best checkpoint.
    pub best_step: usize,
    /// (step, evaluation return) at every evaluation.
    pub curve: Vec<(usize, f64)>,
    /// The best checkpoint.
    pub best_policy: Option<Policy>,
}

pub use crate::protocol::action_repeat;

/// Trains PPO with `policy_env` as the training environment, evaluating on the real one.
pub fn train_and_test(
    train_env: &mut dyn Env,
    name: &str,
    opts: &SolveOptions,
    label: &str,
) -> Result<SolveResult> {
    let k = action_repeat(name);
    let mut eval_env = ActionRepeat {
        inner: crate::protocol::make(name)?,
        k,
    };
    let steps = opts
        .protocol
        .steps
        .unwrap_or(crate::protocol::ppo_steps(name));
    let eval_every = opts.protocol.eval_every;
    let cfg = PpoConfig {
        n_steps: opts.protocol.n_steps,
        seed: opts.seed,
        anneal_lr: opts.protocol.anneal_lr,
        ..PpoConfig::default()
    };
    let mut ppo = Ppo::new(train_env, cfg);
    let mut eval_rng = Rng::new(opts.seed, &[0xE7A1]);
    let mut best: Option<(f64, usize, Policy)> = None;
    let mut last: Option<Policy> = None;
    let mut curve = Vec::new();
    let mut failure = None;
    let tty = std::io::stderr().is_terminal();
    ppo.learn(train_env, steps, |policy, t| {
        if t % eval_every != 0 || failure.is_some() {
            return;
        }
        match evaluate(policy, &mut eval_env, 10, &mut eval_rng) {
            Ok(r) => {
                curve.push((t, r));
                if best.as_ref().is_none_or(|b| r > b.0) {
                    best = Some((r, t, policy.clone()));
                }
                last = Some(policy.clone());
                let b = best.as_ref().map_or(f64::NAN, |b| b.0);
                let line = format!("{label} step {t}/{steps}: eval {r:.1}, best {b:.1}");
                if tty {
                    crate::err!("\r{line}   ");
                    let _ = std::io::stderr().flush();
                } else if t % (eval_every * 50) == 0 {
                    crate::errln!("{line}");
                }
            }
            Err(e) => failure = Some(e),
        }
    })?;
    if tty {
        crate::errln!();
    }
    if let Some(e) = failure {
        return Err(crate::Error::env(label, e));
    }
    let (best_eval, best_step, policy) = best
        .ok_or_else(|| crate::Error::invalid("no evaluation ran: --steps is below --eval-every"))?;
    let test_return = evaluate(
        &policy,
        &mut eval_env,
        100,
        &mut Rng::new(opts.seed, &[0x7E57]),
    )?;
    let last = last.as_ref().unwrap_or(&policy);
    let last_test_return = evaluate(
        last,
        &mut eval_env,
        100,
        &mut Rng::new(opts.seed, &[0x7E57]),
    )?;
    Ok(SolveResult {
        test_return,
        last_test_return,
        best_eval,
        best_step,
        curve,
        best_policy: Some(policy),
    })
}

/// The random stream a run's context is collected with, for `seed` (so that another tool
/// can collect the very context `solve` and `table1` use).
pub fn context_stream(seed: u64) -> Rng {
    Rng::new(seed, &[0xC0_47E7])
}

/// OSWM-PPO for one environment and seed.
/// The run's context: `protocol.context` transitions of the real environment with the run's strategy,
/// episodes cut at 50 steps and run `past_end` steps past their end.
fn context_of(opts: &SolveOptions, expert: Option<&Policy>) -> Result<Transitions> {
    let mut real = crate::protocol::make(&opts.env)?;
    let mut rng = context_stream(opts.seed);
    let past_end = opts
        .protocol
        .past_end
        .unwrap_or(crate::protocol::past_end(&opts.env));
    collect_context(
        real.as_mut(),
        opts.strategy,
        expert,
        opts.protocol.context,
        (50, past_end),
        &mut rng,
    )
}

/// Members of the MLP ensemble world model (PETS and MBPO use 5 to 7).
pub const ENSEMBLE_MEMBERS: usize = 5;

/// PPO inside the MLP ensemble fitted on the run's context (the same context as
/// [`solve`]'s for the same options): the world model a practitioner would fit instead.
/// Returns the result and the seconds the fit took.
pub fn solve_in_mlp_ensemble(opts: &SolveOptions) -> Result<(SolveResult, f64)> {
    let tr = context_of(opts, None)?;
    let started = std::time::Instant::now();
    let ensemble = crate::baselines::Ensemble::fit(&tr, ENSEMBLE_MEMBERS, opts.seed, Target::Delta);
    let fit_s = started.elapsed().as_secs_f64();
    crate::errln!(
        "{} seed {}: {ENSEMBLE_MEMBERS}-MLP ensemble (delta targets) fitted on {} transitions in {fit_s:.1} s",
        opts.env,
        opts.seed,
        tr.len()
    );
    let mut train_env = ActionRepeat {
        inner: crate::ensemble_env::EnsembleEnv::new(ensemble, &opts.env)?,
        k: action_repeat(&opts.env),
    };
    let label = format!("MLP-ensemble-PPO {} seed {}", opts.env, opts.seed);
    Ok((
        train_and_test(&mut train_env, &opts.env, opts, &label)?,
        fit_s,
    ))
}

pub fn solve(
    file: &ModelFile,
    opts: &SolveOptions,
    expert: Option<&Policy>,
) -> Result<SolveResult> {
    let tr = context_of(opts, expert)?;
    let finetune = opts.finetune.map(|f| FinetuneOptions {
        seed: opts.seed,
        ..f
    });
    let label = format!("{} seed {}: ", opts.env, opts.seed);
    let tuned = file.for_context(&tr, finetune.as_ref(), &label)?;
    let model = tuned.as_ref().unwrap_or(&file.model);
    let ctx = Context::encode(model, &tr)?;
    let starts = if opts.context_starts {
        Starts::Context
    } else {
        Starts::RealResets
    };
    let ensemble = match opts.uncertainty {
        Some(u) => Some(ContextEnsemble::encode(
            model,
            &tr,
            u.members,
            Resample::Bootstrap,
            &mut Rng::new(opts.seed, &[0xE45E]),
        )?),
        None => None,
    };
    let mut wm = OswmEnv::new(model, &ctx, &opts.env, starts)?;
    if let (Some(e), Some(u)) = (&ensemble, opts.uncertainty) {
        wm = wm.with_uncertainty(e, u);
    }
    let mut train_env = ActionRepeat {
        inner: wm,
        k: action_repeat(&opts.env),
    };
    let r = train_and_test(
        &mut train_env,
        &opts.env,
        opts,
        &format!("OSWM-PPO {} seed {}", opts.env, opts.seed),
    )?;
    crate::progress::context_baseline(&label, model, &ctx);
    Ok(r)
}

/// Which world model PPO trains inside.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WorldModel {
    /// OSWM given the context (the paper).
    Oswm,
    /// The MLP ensemble fitted on the context.
    MlpEnsemble,
    /// The environment itself (planning only: the planner's ceiling; PPO in it is PPO on
    /// the real environment).
    TrueDynamics,
}

impl WorldModel {
    /// `OSWM` or `the MLP ensemble`, for output lines.
    pub fn name(self) -> &'static str {
        match self {
            WorldModel::Oswm => "OSWM",
            WorldModel::MlpEnsemble => "the MLP ensemble",
            WorldModel::TrueDynamics => "the true dynamics",
        }
    }
}
