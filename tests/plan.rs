//! The planners: with an objective that ignores the model they must find its optimum
//! (so the search itself is tested, whatever the fixture model predicts), stay in the
//! action box, be deterministic per seed, refuse bad settings, and allocate nothing
//! once set up.

use oswm::csv;
use oswm_infer::plan::{Method, Objective, PlanActions, PlanConfig, Planner};
use oswm_infer::{ActionSpace, Context, Error, Model, NeverTerminates, Transitions};
use std::path::Path;

fn fixture(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

fn model() -> Model {
    Model::from_safetensors(&std::fs::read(fixture("tiny.safetensors")).unwrap()).unwrap()
}

fn context(model: &Model, space: ActionSpace) -> Context {
    let t = csv::read(&fixture("context.csv")).unwrap();
    let mut tr = Transitions::new(3, space).unwrap();
    for (i, r) in t.rows.iter().enumerate() {
        let a = match space {
            ActionSpace::Discrete { n } => (i % n) as f32,
            ActionSpace::Continuous { .. } => r[3],
        };
        tr.push(&r[0..3], &[a], &r[4..7], r[7], i % 16 == 0)
            .unwrap();
    }
    Context::encode(model, &tr).unwrap()
}

/// Rewards actions near `target` at every step, whatever the state.
struct Target(f32);
impl Objective for Target {
    fn reward(&mut self, _: &[f32], a: &[f32], _: &[f32], _: f32) -> f32 {
        -(a[0] - self.0) * (a[0] - self.0)
    }
}

fn config(method: Method) -> PlanConfig {
    PlanConfig {
        method,
        horizon: 4,
        population: 64,
        iterations: 10,
        temperature: 0.2,
        ..PlanConfig::default()
    }
}

#[test]
fn cem_and_mppi_find_the_objectives_optimum_within_the_box() {
    let m = model();
    let ctx = context(&m, ActionSpace::Continuous { dims: 1 });
    for method in [Method::Cem, Method::Mppi] {
        let boxed = PlanActions::Box {
            low: vec![-2.0],
            high: vec![2.0],
        };
        let mut p = Planner::new(&m, &ctx, boxed, config(method)).unwrap();
        let mut rng = oswm_rng::Rng::new(5, &[]);
        let s = [0.1, 0.2, 0.3];
        let a = p
            .plan(
                &m,
                &ctx,
                &s,
                &mut NeverTerminates,
                &mut Target(0.7),
                &mut rng,
            )
            .unwrap()[0];
        assert!((a - 0.7).abs() < 0.1, "{method:?}: {a}");
        // An optimum outside the box ends at its edge (MPPI's weighted mean of clamped
        // samples stays a little inside it).
        let edge = if method == Method::Cem { 1.8 } else { 1.5 };
        p.reset();
        let a = p
            .plan(
                &m,
                &ctx,
                &s,
                &mut NeverTerminates,
                &mut Target(5.0),
                &mut rng,
            )
            .unwrap()[0];
        assert!((edge..=2.0).contains(&a), "{method:?}: {a}");
    }
}

#[test]
fn the_categorical_planner_picks_the_best_action() {
    let m = model();
    let ctx = context(&m, ActionSpace::Discrete { n: 4 });
    for method in [Method::Cem, Method::Mppi] {
        let mut p = Planner::new(&m, &ctx, PlanActions::Discrete(4), config(method)).unwrap();
        let mut rng = oswm_rng::Rng::new(6, &[]);
        let a = p
            .plan(
                &m,
                &ctx,
                &[0.0, 0.0, 0.0],
                &mut NeverTerminates,
                &mut Target(2.0),
                &mut rng,
            )
            .unwrap()[0];
        assert_eq!(a, 2.0, "{method:?}");
    }
}

#[test]
fn planning_is_deterministic_and_terminated_rollouts_earn_nothing_more() {
    let m = model();
    let ctx = context(&m, ActionSpace::Continuous { dims: 1 });
    let boxed = PlanActions::Box {
        low: vec![-1.0],
        high: vec![1.0],
    };
    let run = |seed: u64| {
        let mut p = Planner::new(&m, &ctx, boxed.clone(), config(Method::Cem)).unwrap();
        let mut rng = oswm_rng::Rng::new(seed, &[]);
        let mut out = Vec::new();
        for _ in 0..3 {
            let a = p
                .plan(
                    &m,
                    &ctx,
                    &[0.1, 0.0, 0.0],
                    &mut NeverTerminates,
                    &mut Target(0.3),
                    &mut rng,
                )
                .unwrap()[0];
            out.push(a);
        }
        out
    };
    assert_eq!(run(1), run(1));
    // Every rollout terminates after its first step: only the first action counts, and
    // the planner still finds it.
    let mut p = Planner::new(&m, &ctx, boxed, config(Method::Cem)).unwrap();
    let mut rng = oswm_rng::Rng::new(2, &[]);
    let mut ends = |_: &[f32], _: usize| true;
    let a = p
        .plan(
            &m,
            &ctx,
            &[0.1, 0.0, 0.0],
            &mut ends,
            &mut Target(-0.4),
            &mut rng,
        )
        .unwrap()[0];
    assert!((a + 0.4).abs() < 0.1, "{a}");
}

#[test]
fn bad_settings_and_mismatched_action_spaces_are_refused() {
    let m = model();
    let ctx = context(&m, ActionSpace::Continuous { dims: 1 });
    let boxed = || PlanActions::Box {
        low: vec![-1.0],
        high: vec![1.0],
    };
    let base = config(Method::Cem);
    for bad in [
        PlanConfig { horizon: 0, ..base },
        PlanConfig {
            population: 1,
            ..base
        },
        PlanConfig {
            iterations: 0,
            ..base
        },
        PlanConfig {
            elite_fraction: 0.0,
            ..base
        },
        PlanConfig {
            temperature: f32::NAN,
            ..base
        },
        PlanConfig {
            discount: 1.5,
            ..base
        },
    ] {
        assert!(matches!(
            Planner::new(&m, &ctx, boxed(), bad),
            Err(Error::BadPlan(_))
        ));
    }
    for actions in [
        PlanActions::Discrete(2),
        PlanActions::Box {
            low: vec![1.0],
            high: vec![-1.0],
        },
        PlanActions::Box {
            low: vec![-1.0, -1.0],
            high: vec![1.0, 1.0],
        },
    ] {
        assert!(Planner::new(&m, &ctx, actions, base).is_err());
    }
}
