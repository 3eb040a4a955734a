//! The paper's per-environment protocol in one table: every command and experiment reads
//! its settings and the paper's numbers from here.

use crate::plan::PlanObjective;
use oswm_infer::plan::Method;
use oswm_infer::BaselineMode;
use oswm_train::finetune::FinetuneOptions;

/// One environment's row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvProtocol {
    /// The environment's name, as `oswm_env::make` takes it.
    pub name: &'static str,
    /// Real steps per agent action (the paper repeats MountainCar-v0's actions 5 times).
    pub action_repeat: usize,
    /// PPO steps, inside the world model or on the real environment, unless overridden.
    pub ppo_steps: usize,
    /// Steps the reference's context collection keeps stepping after an episode ends
    /// (terminated, truncated or cut) before it resets: CartPole-v0's `steps_after_done`
    /// of 4, whose context then holds states beyond the termination thresholds with
    /// gymnasium's reward of 0 there; 0 elsewhere.
    pub past_end: usize,
    /// The paper's Table 1 (docs/design.md §8): OSWM-PPO, PPO, random as (mean, std).
    pub paper_table1: [(f64, f64); 3],
    /// The paper's Table 3 (raw MSE, so comparable only in ranking): random, repeat,
    /// expert, p-expert, mixture context strategies; NaN where the paper has none.
    pub paper_table3: [f64; 5],
    /// `oswm plan`'s settings for this environment when it is given none.
    pub plan: PlanDefaults,
}

/// The planner's per-environment defaults (the engine's other settings at
/// [`oswm_infer::plan::PlanConfig`]'s defaults), chosen on planning seeds 100 and 101
/// that no reported figure uses (`tools/experiments/planning/select-defaults.sh`,
/// `select-variants.sh planner` and `select-baseline.sh`; `results/planning/selection*/`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanDefaults {
    /// CEM or MPPI: CEM unless the other won on the planning seeds by the written rule
    /// (`tools/experiments/planning/summarise-planner.py`).
    pub method: Method,
    /// Steps of each imagined rollout (agent actions).
    pub horizon: usize,
    /// Action sequences per iteration.
    pub population: usize,
    /// Refits per control step.
    pub iterations: usize,
    /// What the plan maximises: the known cost where one is written for the
    /// environment ([`crate::plan::KnownCost`]), else the model's reward.
    pub objective: PlanObjective,
    /// How the model is set up for a plan of the known cost ([`crate::plan::KnownCost`];
    /// chosen on the same planning seeds with the default model,
    /// `tools/experiments/planning/select-baseline.sh` and `select-variants.sh finetune`,
    /// `results/planning/selection-baseline/` and `selection-finetune-known/`).
    pub known: ModelSetup,
    /// The same for a plan of the model's own reward (`--objective model`), chosen apart
    /// (`OBJECTIVE=model` to the same scripts, `results/planning/selection-baseline-model/`
    /// and `selection-finetune-model/`): a reward that is a function of the state
    /// (CartPole-v0's 1 inside the termination limits, 0 past them) is shaped by its fit
    /// off the context, where the planner looks, not by its one-step error on it.
    pub model_reward: ModelSetup,
    /// Offset-free MPC's gain: every predicted step is shifted by this share of the
    /// model's error on the last real transition ([`oswm_infer::plan::Corrected`]); 0
    /// plans in the model as it is (chosen with the default model on the same seeds,
    /// `tools/experiments/planning/select-variants.sh options`).
    pub correction: f32,
}

/// How the model is set up before a plan of one objective.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModelSetup {
    /// The closed-form baseline the plan's context is encoded with; None keeps the
    /// model's `oswm.baseline` (a `--baseline` flag overrides it).
    pub baseline: Option<BaselineMode>,
    /// Fine-tune the model on the context first for this many AdamW steps, with
    /// [`row_finetune`]'s options (`--no-finetune` turns it off, `--finetune`'s flags
    /// replace the options); None plans in the model as it is.
    pub finetune: Option<u64>,
}

/// The fine-tuning steps of most rows that fine-tune: the engine's default
/// (`FinetuneOptions::default().steps`).
pub const ROW_FINETUNE_STEPS: u64 = 300;

/// A setup that keeps the model's baseline and does not fine-tune.
pub const MODEL_AS_IT_IS: ModelSetup = ModelSetup {
    baseline: None,
    finetune: None,
};

/// The fine-tuning of a row that fine-tunes for `steps` AdamW steps: the engine's other
/// defaults with no wall-clock limit, so that a row's plan is the same on any machine and
/// under any load.
pub fn row_finetune(seed: u64, steps: u64) -> FinetuneOptions {
    FinetuneOptions {
        steps,
        seconds: f64::INFINITY,
        seed,
        ..FinetuneOptions::default()
    }
}

impl ModelSetup {
    /// The fine-tuning this setup asks for: [`row_finetune`]'s where it fine-tunes.
    pub fn finetune_options(&self, seed: u64) -> Option<FinetuneOptions> {
        self.finetune.map(|steps| row_finetune(seed, steps))
    }
}

impl PlanDefaults {
    /// The setup of a plan for `objective`.
    pub fn setup_for(&self, objective: PlanObjective) -> ModelSetup {
        match objective {
            PlanObjective::Known => self.known,
            PlanObjective::Model => self.model_reward,
        }
    }
}

/// The defaults of an environment outside the table: the engine's planner defaults and
/// the model's reward.
pub const PLAN_DEFAULTS: PlanDefaults = PlanDefaults {
    method: Method::Cem,
    horizon: 15,
    population: 100,
    iterations: 3,
    objective: PlanObjective::Model,
    known: MODEL_AS_IT_IS,
    model_reward: MODEL_AS_IT_IS,
    correction: 0.0,
};

/// The six environments of the paper, in its order.
pub const PROTOCOLS: [EnvProtocol; 6] = [
    EnvProtocol {
        name: "GridWorld",
        action_repeat: 1,
        ppo_steps: 50_000,
        past_end: 0,
        paper_table1: [(5.2, 0.0), (5.2, 0.0), (-14.2, 0.3)],
        paper_table3: [0.468, 0.413, f64::NAN, 0.218, 0.203],
        plan: PlanDefaults {
            horizon: 10,
            objective: PlanObjective::Known,
            // The model's reward fine-tuned, 5.2 on each of planning seeds 100-105
            // against -4.1 (one seed at -23.9): `selection-finetune-model/`.
            model_reward: ModelSetup {
                baseline: None,
                finetune: Some(ROW_FINETUNE_STEPS),
            },
            ..PLAN_DEFAULTS
        },
    },
    EnvProtocol {
        name: "CartPole-v0",
        action_repeat: 1,
        ppo_steps: 50_000,
        past_end: 4,
        paper_table1: [(196.5, 4.2), (200.0, 0.0), (21.3, 3.9)],
        paper_table3: [0.0048, 0.0054, 0.0138, 0.00079, 0.00186],
        plan: PlanDefaults {
            horizon: 10,
            objective: PlanObjective::Known,
            // 200.0 on both planning seeds for the model's reward, where auto got 128.5,
            // linear 96.5 and none 92.5: the quadratic fit is what bends the reward down
            // towards the termination limits.
            model_reward: ModelSetup {
                baseline: Some(BaselineMode::Quadratic),
                finetune: None,
            },
            ..PLAN_DEFAULTS
        },
    },
    EnvProtocol {
        name: "SimpleEnv",
        action_repeat: 1,
        ppo_steps: 50_000,
        past_end: 0,
        paper_table1: [(-4.7, 5.2), (-0.8, 0.1), (-256.2, 16.6)],
        paper_table3: [0.38, 0.701, 9.614, 0.103, 0.139],
        plan: PlanDefaults {
            horizon: 1,
            // Fine-tuned, both objectives, on planning seeds 100-105: the known cost
            // -0.05 against -0.12 (returns as the lines round them, to 0.1), the model's
            // reward -3.9 against -5.3: `selection-finetune-*/`.
            known: ModelSetup {
                baseline: Some(BaselineMode::Quadratic),
                finetune: Some(ROW_FINETUNE_STEPS),
            },
            model_reward: ModelSetup {
                baseline: Some(BaselineMode::Quadratic),
                finetune: Some(ROW_FINETUNE_STEPS),
            },
            // -0.1 on both planning seeds, against -1.1 / -1.4 uncorrected: the model's
            // error near the origin is a steady offset, which one real step measures.
            correction: 1.0,
            objective: PlanObjective::Known,
            ..PLAN_DEFAULTS
        },
    },
    EnvProtocol {
        name: "MountainCar-v0",
        action_repeat: 5,
        ppo_steps: 200_000,
        past_end: 0,
        paper_table1: [(-200.0, 0.0), (-110.5, 2.1), (-200.0, 0.0)],
        paper_table3: [0.00065, 0.00025, 5e-05, 1.19e-05, 8.5e-06],
        plan: PlanDefaults {
            horizon: 10,
            objective: PlanObjective::Known,
            ..PLAN_DEFAULTS
        },
    },
    EnvProtocol {
        name: "Pendulum-v1",
        action_repeat: 1,
        ppo_steps: 50_000,
        past_end: 0,
        paper_table1: [(-1185.4, 31.2), (-268.9, 22.2), (-1230.3, 8.6)],
        paper_table3: [0.025, 0.03173, 0.0779, 0.0578, 0.018],
        plan: PlanDefaults {
            // MPPI by 0.7 of the return over CEM on planning seeds 100-101 (-120.8
            // against -121.5), and by 64 over 100-109 with the small model (-193.2
            // against -257.7, most of it one seed): `selection-planner-cost/`.
            method: Method::Mppi,
            horizon: 10,
            // Fine-tuned: -238.3 against -281.3 on planning seeds 100-105, all of it seed
            // 104 (-240.3 against -493.7; the other five within 5): `selection-finetune-known/`.
            known: ModelSetup {
                baseline: None,
                finetune: Some(ROW_FINETUNE_STEPS),
            },
            objective: PlanObjective::Known,
            ..PLAN_DEFAULTS
        },
    },
    EnvProtocol {
        name: "Reacher-v4",
        action_repeat: 1,
        ppo_steps: 50_000,
        past_end: 0,
        paper_table1: [(-10.2, 0.9), (-4.6, 0.3), (-42.8, 0.3)],
        paper_table3: [0.312, 0.552, 1.456, 0.347, 0.322],
        plan: PlanDefaults {
            horizon: 25,
            population: 200,
            // Linear by 0.1 over none on planning seeds 100-105 at P=200 (-7.9 against
            // -8.0; auto -9.4, one seed at -21.1): `selection-baseline-reacher/`; then
            // fine-tuned under it, -6.6 against -7.9 on the same seeds, better on five of
            // six: `selection-finetune-known/`; then for 1,000 steps, -6.2 against -6.6,
            // better on four of six: `selection-finetune-steps-known/`.
            known: ModelSetup {
                baseline: Some(BaselineMode::Linear),
                finetune: Some(1000),
            },
            // The model's reward fine-tuned under the model's auto: -7.6 against -9.0 on
            // the same seeds, better on five of six: `selection-finetune-model/`.
            model_reward: ModelSetup {
                baseline: None,
                finetune: Some(ROW_FINETUNE_STEPS),
            },
            objective: PlanObjective::Known,
            ..PLAN_DEFAULTS
        },
    },
];

/// The row of `env`, if it is one of the paper's.
pub fn of(env: &str) -> Option<&'static EnvProtocol> {
    PROTOCOLS.iter().find(|p| p.name == env)
}

/// Real steps per agent action for `env` (1 for an environment outside the table).
pub fn action_repeat(env: &str) -> usize {
    of(env).map_or(1, |p| p.action_repeat)
}

/// Default PPO steps for `env` (50,000 outside the table).
pub fn ppo_steps(env: &str) -> usize {
    of(env).map_or(50_000, |p| p.ppo_steps)
}

/// Steps past an episode's end in context collection for `env` (0 outside the table).
pub fn past_end(env: &str) -> usize {
    of(env).map_or(0, |p| p.past_end)
}

/// `oswm plan`'s defaults for `env` ([`PLAN_DEFAULTS`] outside the table).
pub fn plan_defaults(env: &str) -> PlanDefaults {
    of(env).map_or(PLAN_DEFAULTS, |p| p.plan)
}

/// The real environment `name`, an unknown name being an error that says it.
pub fn make(name: &str) -> crate::Result<Box<dyn oswm_env::Env>> {
    oswm_env::make(name).map_err(|e| crate::Error::env(name, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_row_is_an_environment_and_the_names_are_unique() {
        for (i, p) in PROTOCOLS.iter().enumerate() {
            assert!(oswm_env::make(p.name).is_ok(), "{}", p.name);
            assert!(
                PROTOCOLS[..i].iter().all(|q| q.name != p.name),
                "{}",
                p.name
            );
        }
        assert_eq!(action_repeat("MountainCar-v0"), 5);
        assert_eq!(past_end("CartPole-v0"), 4);
        assert_eq!(ppo_steps("Nope"), 50_000);
    }

    #[test]
    fn every_planning_default_is_a_valid_plan_with_an_objective_the_environment_has() {
        for p in PROTOCOLS {
            let d = p.plan;
            let config = oswm_infer::plan::PlanConfig {
                method: d.method,
                horizon: d.horizon,
                population: d.population,
                iterations: d.iterations,
                ..Default::default()
            };
            assert!(config.validate().is_ok(), "{}", p.name);
            assert!((0.0..=1.0).contains(&d.correction), "{}", p.name);
            let known = crate::plan::KnownCost::new(p.name).is_some();
            // The known cost wherever one is written: the model's reward is the
            // fall-back, not a choice against it.
            assert_eq!(d.objective == PlanObjective::Known, known, "{}", p.name);
            // A row's fine-tuning is a valid fine-tuning.
            for setup in [d.known, d.model_reward] {
                if let Some(o) = setup.finetune_options(7) {
                    assert!(o.steps > 0 && o.seconds.is_infinite(), "{}", p.name);
                }
            }
        }
        assert_eq!(plan_defaults("Nope"), PLAN_DEFAULTS);
        // Most rows fine-tune for the engine's own step count.
        assert_eq!(ROW_FINETUNE_STEPS, FinetuneOptions::default().steps);
    }
}
