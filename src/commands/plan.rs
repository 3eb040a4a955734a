//! `oswm plan ENV`: model-predictive control on the real environment with OSWM as the
//! model. A context of 1,000 random transitions as in the paper (optionally fine-tuned
//! on), then at every real step a CEM or MPPI plan in the model, of which the first
//! action is taken.

use crate::finetune::ModelFile;
use crate::world_model::{collect_context, reference_past_end, Strategy};
use oswm_env::Space;
use oswm_infer::plan::{PlanActions, PlanConfig, Planner, PredictedReward};
use oswm_infer::Context;
use oswm_train::finetune::FinetuneOptions;
use oswm_train::rng::Rng;
use std::time::Instant;

/// One `oswm plan` run.
#[derive(Debug, Clone)]
pub struct PlanRun {
    /// Environment name.
    pub env: String,
    /// The planner.
    pub config: PlanConfig,
    /// Real episodes.
    pub episodes: usize,
    /// Seed of the context, the planner and the episodes.
    pub seed: u64,
    /// Fine-tune the model on the context first.
    pub finetune: Option<FinetuneOptions>,
}

/// What a run measured.
#[derive(Debug, Clone)]
pub struct PlanResult {
    /// Real return of every episode.
    pub returns: Vec<f64>,
    /// Mean wall time of one control step (one plan), in milliseconds.
    pub ms_per_step: f64,
}

/// Runs MPC on the real environment.
pub fn plan(file: &ModelFile, run: &PlanRun) -> Result<PlanResult, String> {
    let mut real = oswm_env::make(&run.env).map_err(|e| format!("{}: {e}", run.env))?;
    let mut rng = Rng::new(run.seed, &[0xC0_47E7]);
    let tr = collect_context(
        real.as_mut(),
        Strategy::Random,
        None,
        1000,
        (50, reference_past_end(&run.env)),
        &mut rng,
    )?;
    let label = format!("{} seed {}: ", run.env, run.seed);
    let finetune = run.finetune.map(|f| FinetuneOptions {
        seed: run.seed,
        ..f
    });
    let tuned = file.for_context(&tr, finetune.as_ref(), &label)?;
    let model = tuned.as_ref().unwrap_or(&file.model);
    let ctx = Context::encode(model, &tr).map_err(|e| e.to_string())?;
    let actions = match real.action_space() {
        Space::Discrete(n) => PlanActions::Discrete(n),
        Space::Box { low, high } => PlanActions::Box { low, high },
    };
    let mut planner = Planner::new(model, &ctx, actions, run.config).map_err(|e| e.to_string())?;
    let judge = oswm_env::make(&run.env).map_err(|e| e.to_string())?;
    let mut term = |s: &[f32], _: usize| judge.terminates(s);
    let mut plan_rng = Rng::new(run.seed, &[0x91A4]);
    let mut episode_rng = Rng::new(run.seed, &[0x7E57]);
    let (mut returns, mut steps, mut seconds) = (Vec::new(), 0usize, 0.0f64);
    for ep in 0..run.episodes {
        let mut obs = real.reset(&mut episode_rng);
        planner.reset();
        let mut ret = 0.0;
        loop {
            let t = Instant::now();
            let a = planner
                .plan(
                    model,
                    &ctx,
                    &obs,
                    &mut term,
                    &mut PredictedReward,
                    &mut plan_rng,
                )
                .map_err(|e| e.to_string())?
                .to_vec();
            seconds += t.elapsed().as_secs_f64();
            steps += 1;
            let s = real.step(&a).map_err(|e| e.to_string())?;
            ret += s.reward;
            if s.terminated || s.truncated {
                break;
            }
            obs = s.observation;
        }
        crate::errln!("{label}episode {ep}: return {ret:.1}");
        returns.push(ret);
    }
    Ok(PlanResult {
        returns,
        ms_per_step: 1e3 * seconds / steps.max(1) as f64,
    })
}
