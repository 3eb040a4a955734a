//! The planners: with an objective that ignores the model they must find its optimum
//! (so the search itself is tested, whatever the fixture model predicts), stay in the
//! action box, be deterministic per seed, refuse bad settings, and allocate nothing
//! once set up.

use oswm_infer::plan::{
    ContextDynamics, Dynamics, Method, Objective, PlanActions, PlanConfig, Planner,
};
use oswm_infer::{ActionSpace, Context, Error, Model, NeverTerminates, Transitions};
use oswm_infer::{Predictions, Queries};
use oswm_lab::csv;
use oswm_lab::plan::KnownCost;
use oswm_lab::true_dynamics::TrueDynamics;
use std::path::Path;

fn fixture(name: &str) -> std::path::PathBuf {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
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
        let mut p = Planner::new(
            &ContextDynamics::new(&m, &ctx, 64).unwrap(),
            boxed,
            config(method),
        )
        .unwrap();
        let mut rng = oswm_rng::Rng::new(5, &[]);
        let s = [0.1, 0.2, 0.3];
        let a = p
            .plan(
                &mut ContextDynamics::new(&m, &ctx, 64).unwrap(),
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
                &mut ContextDynamics::new(&m, &ctx, 64).unwrap(),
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
        let mut p = Planner::new(
            &ContextDynamics::new(&m, &ctx, 64).unwrap(),
            PlanActions::Discrete(4),
            config(method),
        )
        .unwrap();
        let mut rng = oswm_rng::Rng::new(6, &[]);
        let a = p
            .plan(
                &mut ContextDynamics::new(&m, &ctx, 64).unwrap(),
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
        let mut p = Planner::new(
            &ContextDynamics::new(&m, &ctx, 64).unwrap(),
            boxed.clone(),
            config(Method::Cem),
        )
        .unwrap();
        let mut rng = oswm_rng::Rng::new(seed, &[]);
        let mut out = Vec::new();
        for _ in 0..3 {
            let a = p
                .plan(
                    &mut ContextDynamics::new(&m, &ctx, 64).unwrap(),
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
    let mut p = Planner::new(
        &ContextDynamics::new(&m, &ctx, 64).unwrap(),
        boxed,
        config(Method::Cem),
    )
    .unwrap();
    let mut rng = oswm_rng::Rng::new(2, &[]);
    let mut ends = |_: &[f32], _: usize| true;
    let a = p
        .plan(
            &mut ContextDynamics::new(&m, &ctx, 64).unwrap(),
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
        PlanConfig {
            keep_elites: 1.0,
            ..base
        },
        PlanConfig {
            momentum: -0.1,
            ..base
        },
        PlanConfig {
            noise_correlation: f32::NAN,
            ..base
        },
    ] {
        assert!(matches!(
            Planner::new(&ContextDynamics::new(&m, &ctx, 64).unwrap(), boxed(), bad),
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
        assert!(Planner::new(&ContextDynamics::new(&m, &ctx, 64).unwrap(), actions, base).is_err());
    }
}

/// A known system, no model: `s' = s + a + bias` in one dimension, reward `-(s')^2` (a
/// bias of 0 is the real system; another, a model of it with a constant error).
struct Integrator(f32);

impl Dynamics for Integrator {
    fn state_dims(&self) -> usize {
        1
    }
    fn action_space(&self) -> ActionSpace {
        ActionSpace::Continuous { dims: 1 }
    }
    fn step_batch(
        &mut self,
        Queries { states, actions }: Queries<'_>,
        Predictions {
            next_states: next,
            rewards,
        }: Predictions<'_>,
    ) -> Result<(), Error> {
        for i in 0..states.len() {
            next[i] = states[i] + actions[i] + self.0;
            rewards[i] = -next[i] * next[i];
        }
        Ok(())
    }
}

#[test]
fn the_planner_drives_a_known_system_to_its_optimum_and_refuses_other_dynamics() {
    let boxed = PlanActions::Box {
        low: vec![-0.5],
        high: vec![0.5],
    };
    let mut p = Planner::new(&Integrator(0.0), boxed, config(Method::Cem)).unwrap();
    let mut rng = oswm_rng::Rng::new(3, &[]);
    let mut s = 1.7f32;
    for _ in 0..8 {
        let a = p
            .plan(
                &mut Integrator(0.0),
                &[s],
                &mut NeverTerminates,
                &mut oswm_infer::plan::PredictedReward,
                &mut rng,
            )
            .unwrap()[0];
        s += a;
    }
    // From 1.7 with steps of at most 0.5: at 0 after four steps, kept there.
    assert!(s.abs() < 0.05, "ended at {s}");
    let m = model();
    let ctx = context(&m, ActionSpace::Continuous { dims: 1 });
    let err = p
        .plan(
            &mut ContextDynamics::new(&m, &ctx, 64).unwrap(),
            &[s],
            &mut NeverTerminates,
            &mut oswm_infer::plan::PredictedReward,
            &mut rng,
        )
        .unwrap_err();
    assert!(matches!(err, Error::BadPlan(_)), "{err}");
}

/// The best return a planner finds from `s` in `Integrator` with `iterations` refits, the
/// sampling seeded alike for every count (so the first iterations draw the same samples).
fn planned_return(keep_elites: f32, iterations: usize, seed: u64) -> f32 {
    let boxed = PlanActions::Box {
        low: vec![-0.5],
        high: vec![0.5],
    };
    let config = PlanConfig {
        horizon: 6,
        population: 12,
        iterations,
        keep_elites,
        // Six elites: their mean (member 0 of the next sample) is not the best of them.
        elite_fraction: 0.5,
        ..PlanConfig::default()
    };
    let mut p = Planner::new(&Integrator(0.0), boxed, config).unwrap();
    let mut rng = oswm_rng::Rng::new(seed, &[]);
    let mut reward = oswm_infer::plan::PredictedReward;
    p.plan(
        &mut Integrator(0.0),
        &[1.7],
        &mut NeverTerminates,
        &mut reward,
        &mut rng,
    )
    .unwrap();
    p.planned_return()
}

#[test]
fn kept_elites_make_the_best_return_monotone_in_the_iterations() {
    // Deterministic dynamics: a kept sequence earns again what it earned, so the best
    // return can only rise from one iteration to the next. Without keeping (only the mean
    // carries over) it falls on some seeds, so the property is the option's.
    let mut fell_without = 0;
    for seed in 0..20 {
        let kept: Vec<f32> = (1..=8).map(|i| planned_return(0.25, i, seed)).collect();
        assert!(
            kept.windows(2).all(|w| w[1] >= w[0]),
            "seed {seed}: {kept:?}"
        );
        let plain: Vec<f32> = (1..=8).map(|i| planned_return(0.0, i, seed)).collect();
        fell_without += plain.windows(2).any(|w| w[1] < w[0]) as usize;
    }
    assert!(
        fell_without > 0,
        "without kept elites the best return never fell"
    );
}

#[test]
fn momentum_and_correlated_noise_still_find_the_optimum() {
    let boxed = PlanActions::Box {
        low: vec![-0.5],
        high: vec![0.5],
    };
    let config = PlanConfig {
        keep_elites: 0.2,
        momentum: 0.3,
        noise_correlation: 0.7,
        ..config(Method::Cem)
    };
    let mut p = Planner::new(&Integrator(0.0), boxed, config).unwrap();
    let mut rng = oswm_rng::Rng::new(3, &[]);
    let mut s = 1.7f32;
    for _ in 0..8 {
        let plan = p.plan(
            &mut Integrator(0.0),
            &[s],
            &mut NeverTerminates,
            &mut oswm_infer::plan::PredictedReward,
            &mut rng,
        );
        s += plan.unwrap()[0];
    }
    assert!(s.abs() < 0.05, "ended at {s}");
}

#[test]
fn cem_swings_the_pendulum_up_in_its_true_dynamics() {
    // The planner, not the model: with exact dynamics and reward, MPC swings Pendulum-v1
    // up from rest at 2 rad off upright and holds it (random actions average about -1230,
    // the paper's PPO -269). From rest hanging down (3 rad) this horizon of 1.5 s is too short.
    let config = PlanConfig {
        horizon: 30,
        population: 200,
        iterations: 5,
        ..PlanConfig::default()
    };
    let ret = pendulum_episode(2.0, config, &mut oswm_infer::plan::PredictedReward);
    println!(
        "Pendulum-v1 in its true dynamics, CEM H=30 P=200 I=5 from rest at 2 rad: return {ret:.1}"
    );
    assert!(ret > -400.0, "return {ret}");
}

#[test]
fn the_energy_cost_drives_mountain_car_to_its_goal_in_its_true_dynamics() {
    // gymnasium's -1 a step is flat over a 15-step horizon that cannot reach the goal;
    // the known cost's energy term is what lets a short plan pump the car up. Without it
    // (the predicted reward) the same planner stays at -200.
    let run = |known: bool| {
        let mut dynamics = TrueDynamics::new("MountainCar-v0").unwrap();
        let config = PlanConfig {
            horizon: 15,
            population: 64,
            iterations: 3,
            ..PlanConfig::default()
        };
        let mut planner = Planner::new(&dynamics, PlanActions::Discrete(3), config).unwrap();
        let mut real = oswm_env::make("MountainCar-v0").unwrap();
        let mut rng = oswm_rng::Rng::new(5, &[]);
        let mut obs = real.reset(&mut rng);
        let judge = oswm_env::make("MountainCar-v0").unwrap();
        let mut term = |s: &[f32], _: usize| judge.terminates(s);
        let mut cost = KnownCost::MountainCar;
        let mut ret = 0.0;
        loop {
            let plan = if known {
                planner.plan(&mut dynamics, &obs, &mut term, &mut cost, &mut rng)
            } else {
                let mut predicted = oswm_infer::plan::PredictedReward;
                planner.plan(&mut dynamics, &obs, &mut term, &mut predicted, &mut rng)
            };
            let a = plan.unwrap().to_vec();
            let step = real.step(&a).unwrap();
            ret += step.reward;
            obs = step.observation.to_vec();
            if step.terminated || step.truncated {
                break ret;
            }
        }
    };
    let (known, predicted) = (run(true), run(false));
    println!("MountainCar-v0 in its true dynamics, categorical CEM H=15 P=64 I=3: known cost {known:.1}, its own reward {predicted:.1}");
    assert!(known > -200.0, "the energy cost reaches the goal: {known}");
    assert_eq!(predicted, -200.0);
}

#[test]
fn the_energy_cost_swings_the_pendulum_up_from_hanging_down_in_its_true_dynamics() {
    // The planner's defaults (H=15 P=100 I=3), from rest hanging down (3.1 rad off
    // upright): gymnasium's quadratic cost is flat over 15 steps there and the plan never
    // pumps (about -1,500, every step near the worst); the known cost's energy term
    // makes the same planner swing up and hold the pendulum.
    let known = pendulum_episode(3.1, PlanConfig::default(), &mut KnownCost::Pendulum);
    let plain = pendulum_episode(3.1, PlanConfig::default(), &mut GymnasiumPendulumReward);
    println!(
        "Pendulum-v1 in its true dynamics from hanging down, CEM H=15 P=100 I=3: known cost {known:.1}, gymnasium's cost alone {plain:.1}"
    );
    assert!(known > -450.0, "known cost: {known}");
    assert!(plain < -1000.0, "gymnasium's cost: {plain}");
}

/// The real return of one Pendulum-v1 episode of MPC in its true dynamics, from rest at
/// `start` rad off upright, maximising `objective` (the true reward is the predicted one).
fn pendulum_episode(
    start: f64,
    config: PlanConfig,
    objective: &mut impl oswm_infer::plan::Objective,
) -> f64 {
    let mut dynamics = TrueDynamics::new("Pendulum-v1").unwrap();
    let boxed = PlanActions::Box {
        low: vec![-2.0],
        high: vec![2.0],
    };
    let mut planner = Planner::new(&dynamics, boxed, config).unwrap();
    let mut real = oswm_env::make("Pendulum-v1").unwrap();
    real.set_state(&[start, 0.0], 0).unwrap();
    let obs = real.observation();
    let mut rng = oswm_rng::Rng::new(7, &[]);
    let mut episode = Episode {
        planner: &mut planner,
        dynamics: &mut dynamics,
        real: real.as_mut(),
    };
    episode.run(obs, objective, &mut rng)
}

/// MPC on a real environment with the true dynamics planned in.
struct Episode<'a> {
    planner: &'a mut Planner,
    dynamics: &'a mut TrueDynamics,
    real: &'a mut dyn oswm_env::Env,
}

impl Episode<'_> {
    /// The real return from `obs` to the episode's end.
    fn run(
        &mut self,
        mut obs: Vec<f32>,
        objective: &mut impl oswm_infer::plan::Objective,
        rng: &mut oswm_rng::Rng,
    ) -> f64 {
        let mut ret = 0.0;
        loop {
            let a = self
                .planner
                .plan(self.dynamics, &obs, &mut NeverTerminates, objective, rng)
                .unwrap()
                .to_vec();
            let step = self.real.step(&a).unwrap();
            ret += step.reward;
            obs = step.observation.to_vec();
            if step.truncated || step.terminated {
                return ret;
            }
        }
    }
}

/// Pendulum-v1's reward as gymnasium computes it, from the next observation.
struct GymnasiumPendulumReward;

impl oswm_infer::plan::Objective for GymnasiumPendulumReward {
    fn reward(&mut self, _: &[f32], a: &[f32], next: &[f32], _: f32) -> f32 {
        let theta = next[1].atan2(next[0]);
        -(theta * theta + 0.1 * next[2] * next[2] + 0.001 * a[0] * a[0])
    }
}

#[test]
fn a_longer_horizon_reaches_reachers_target_better_in_its_true_dynamics() {
    // The planner's ceiling on Reacher-v4 with a perfect model, on the same five
    // episodes: its defaults (H=15 P=100 I=3) average about -7.5 (random actions -43, the
    // paper's PPO -4.6). Reacher's control cost |u|^2 is paid at once and the distance it
    // buys later, so 15 steps (0.3 s) see too little of the gain: a horizon of 25 with 10
    // % of the population kept and noise correlated 0.5 gets about -4.8 at the same
    // population, so what OSWM-MPC loses below that is the model's.
    let mean_return = |config: PlanConfig| {
        let mut dynamics = TrueDynamics::new("Reacher-v4").unwrap();
        let boxed = PlanActions::Box {
            low: vec![-1.0; 2],
            high: vec![1.0; 2],
        };
        let mut planner = Planner::new(&dynamics, boxed, config).unwrap();
        let mut real = oswm_env::make("Reacher-v4").unwrap();
        let (mut episodes, mut rng) = (oswm_rng::Rng::new(3, &[]), oswm_rng::Rng::new(4, &[]));
        let mut total = 0.0;
        for _ in 0..5 {
            let obs = real.reset(&mut episodes);
            planner.reset();
            let mut episode = Episode {
                planner: &mut planner,
                dynamics: &mut dynamics,
                real: real.as_mut(),
            };
            total += episode.run(obs, &mut KnownCost::Reacher, &mut rng);
        }
        total / 5.0
    };
    let defaults = mean_return(PlanConfig::default());
    let longer = mean_return(PlanConfig {
        horizon: 25,
        keep_elites: 0.1,
        noise_correlation: 0.5,
        ..PlanConfig::default()
    });
    println!("Reacher-v4 in its true dynamics, mean return over 5 episodes: CEM H=15 P=100 I=3 {defaults:.2}, H=25 with kept elites and correlated noise {longer:.2}");
    assert!(defaults > -8.0, "defaults {defaults}");
    assert!(
        longer > -5.5 && longer > defaults + 0.5,
        "H=25 {longer}, defaults {defaults}"
    );
}

#[test]
fn the_correction_removes_a_constant_model_error_after_one_real_transition() {
    use oswm_infer::plan::Corrected;
    // The real system is `Integrator(0.0)`; the model `Integrator(0.3)` is off by 0.3 a
    // step. One observed real transition gives the offset: at gain 1 every later
    // prediction is the real one, at gain 0.5 half the error is left, at gain 0 the model
    // is untouched.
    let predict = |c: &mut Corrected<Integrator>, s: &[f32], a: &[f32]| {
        let (mut next, mut r) = (vec![0.0; s.len()], vec![0.0; s.len()]);
        c.step_batch(Queries::new(s, a), Predictions::new(&mut next, &mut r))
            .unwrap();
        (next, r)
    };
    for (gain, left) in [(1.0f32, 0.0f32), (0.5, 0.15), (0.0, 0.3)] {
        let mut c = Corrected::new(Integrator(0.3), gain).unwrap();
        let (real_next, real_reward) = (0.5f32 + 0.2, -(0.7f32 * 0.7));
        c.observe(&[0.5], &[0.2], &[real_next], real_reward)
            .unwrap();
        let (s, a) = ([1.0f32, -2.0, 0.25], [0.1f32, 0.4, -0.3]);
        let (next, r) = predict(&mut c, &s, &a);
        for i in 0..3 {
            let real = s[i] + a[i];
            assert!(
                (next[i] - (real + left)).abs() < 1e-6,
                "gain {gain}: {next:?}"
            );
            // The reward's offset is the reward's error on the observed transition.
            let model_reward = -(real + 0.3) * (real + 0.3);
            let observed_error = real_reward + (0.7f32 + 0.3) * (0.7 + 0.3);
            assert!((r[i] - (model_reward + gain * observed_error)).abs() < 1e-5);
        }
        c.reset();
        let (next, _) = predict(&mut c, &s, &a);
        assert!(
            (next[0] - (s[0] + a[0] + 0.3)).abs() < 1e-6,
            "reset: {next:?}"
        );
    }
    assert!(matches!(
        Corrected::new(Integrator(0.0), 1.5),
        Err(Error::BadPlan(_))
    ));
    let mut c = Corrected::new(Integrator(0.0), 1.0).unwrap();
    assert!(c.observe(&[0.0, 1.0], &[0.0], &[0.0], 0.0).is_err());
}

#[test]
fn a_growing_context_takes_in_the_controllers_transitions_every_k_of_them() {
    use oswm_lab::plan::GrowingContext;
    let m = model();
    let t = csv::read(&fixture("context.csv")).unwrap();
    let mut tr = Transitions::new(3, ActionSpace::Continuous { dims: 1 }).unwrap();
    for (i, r) in t.rows.iter().enumerate() {
        tr.push(&r[0..3], &r[3..4], &r[4..7], r[7], i % 16 == 0)
            .unwrap();
    }
    let n = tr.len();
    let mut g = GrowingContext::new(&m, tr, 4, 3).unwrap();
    let query = |g: &mut GrowingContext| {
        let (mut next, mut r) = ([0.0f32; 3], [0.0f32]);
        g.step_batch(
            Queries::new(&[0.2, -0.1, 0.4], &[0.3]),
            Predictions::new(&mut next, &mut r),
        )
        .unwrap();
        (next, r)
    };
    let before = query(&mut g);
    // A short real trajectory: s0 -> s1 -> s2, then a new episode at s3.
    let s = [
        [0.2f32, -0.1, 0.4],
        [0.25, -0.05, 0.35],
        [0.3, 0.0, 0.3],
        [-1.0, 1.0, 0.0],
    ];
    g.observe(&s[0], &[0.3], &s[1], -0.2).unwrap();
    g.observe(&s[1], &[0.3], &s[2], -0.25).unwrap();
    // Two of three: gathered, not yet encoded.
    assert_eq!((g.transitions().len(), g.context().len()), (n + 2, n));
    assert_eq!(query(&mut g), before);
    g.observe(&s[3], &[0.1], &s[0], 0.5).unwrap();
    assert_eq!((g.transitions().len(), g.context().len()), (n + 3, n + 3));
    assert_ne!(
        query(&mut g),
        before,
        "the grown context predicts as the old one did"
    );
    // The first observed transition and the jump to s3 start episodes; s1 -> s2 does not.
    let starts = g.transitions().episode_starts();
    assert!(starts.contains(&n) && !starts.contains(&(n + 1)) && starts.contains(&(n + 2)));
    assert!(GrowingContext::new(&m, g.transitions().clone(), 4, 0).is_err());
}

#[test]
fn the_planning_bench_counts_every_query_of_a_plan() {
    // A CEM plan asks `iterations` batched rollouts of the population over the
    // horizon: the bench counts the rows it asks, all of them for a continuous action
    // (Pendulum-v1: nothing terminates), fewer for a discrete one (CartPole-v0's
    // sequences share their rollouts' common prefixes).
    let m = model();
    for env in oswm_lab::bench::PLANNING_ENVS {
        let config = PlanConfig {
            method: Method::Cem,
            horizon: 4,
            population: 6,
            iterations: 2,
            ..PlanConfig::default()
        };
        let r = oswm_lab::bench::planning_report(&m, env, config, 2).unwrap();
        let every = 4.0 * 6.0 * 2.0;
        if env == "Pendulum-v1" {
            assert_eq!(r.queries_per_step, every, "{env}");
        } else {
            // At most 2 rows at the first step, 4 at the second: fewer than all.
            assert!(r.queries_per_step < every, "{env}: {}", r.queries_per_step);
        }
        assert!(r.step_s > 0.0 && r.worst_s >= r.step_s, "{env}: {r:?}");
        assert!(
            r.queries_per_s.is_finite() && r.queries_per_s > 0.0,
            "{env}"
        );
        assert!(r.peak_share.is_finite() && r.peak_share > 0.0, "{env}");
    }
}

#[test]
fn the_written_gridworld_and_simple_env_costs_are_the_environments_own_rewards() {
    // Every cell and move of GridWorld, and random SimpleEnv steps (the clip at ±30
    // included): the cost of the observed next state equals the reward the environment
    // paid for that step.
    let mut rng = oswm_rng::Rng::new(7, &[]);
    let mut grid = oswm_env::make("GridWorld").unwrap();
    let mut cost = KnownCost::new("GridWorld").unwrap();
    for x in 1..oswm_env::GRID_SIZE - 1 {
        for y in 1..oswm_env::GRID_SIZE - 1 {
            for a in 0..4 {
                grid.set_state(&[x as f64, y as f64], 0).unwrap();
                let s = [x as f32, y as f32];
                let step = grid.step(&[a as f32]).unwrap();
                let r = cost.reward(&s, &[a as f32], &step.observation, 0.0);
                assert!(
                    (r as f64 - step.reward).abs() < 1e-6,
                    "({x}, {y}) move {a}: {r} vs {}",
                    step.reward
                );
            }
        }
    }
    let mut simple = oswm_env::make("SimpleEnv").unwrap();
    let mut cost = KnownCost::new("SimpleEnv").unwrap();
    for i in 0..200 {
        let s = rng.range(-30.0, 30.0);
        let a = rng.range_f32(-12.0, 12.0);
        simple.set_state(&[s], i % 20).unwrap();
        let step = simple.step(&[a]).unwrap();
        let r = cost.reward(&[s as f32], &[a], &step.observation, 0.0);
        assert!(
            (r as f64 - step.reward).abs() < 1e-5,
            "s {s} a {a}: {r} vs {}",
            step.reward
        );
    }
}

#[test]
fn the_known_costs_plan_gridworld_and_simple_env_to_their_optima_in_their_true_dynamics() {
    // GridWorld: five moves right from any start row (return 5.2, the optimum). SimpleEnv:
    // its reward is the next state's alone and one action reaches the origin, so a
    // one-step plan lands within the planner's noise of it every step.
    let run = |env: &str, horizon: usize, seed: u64| {
        let mut dynamics = TrueDynamics::new(env).unwrap();
        let real = oswm_env::make(env).unwrap();
        let actions = oswm_lab::plan::plan_actions(real.action_space());
        let config = PlanConfig {
            horizon,
            ..PlanConfig::default()
        };
        let mut planner = Planner::new(&dynamics, actions, config).unwrap();
        let mut real = real;
        let judge = oswm_env::make(env).unwrap();
        let mut term = |s: &[f32], _: usize| judge.terminates(s);
        let mut cost = KnownCost::new(env).unwrap();
        let mut rng = oswm_rng::Rng::new(seed, &[]);
        let mut obs = real.reset(&mut rng);
        let mut ret = 0.0;
        loop {
            let a = planner
                .plan(&mut dynamics, &obs, &mut term, &mut cost, &mut rng)
                .unwrap()
                .to_vec();
            let step = real.step(&a).unwrap();
            ret += step.reward;
            obs = step.observation.to_vec();
            if step.terminated || step.truncated {
                break ret;
            }
        }
    };
    for seed in 0..3 {
        let grid = run("GridWorld", 10, seed);
        assert!((grid - 5.2).abs() < 1e-9, "GridWorld seed {seed}: {grid}");
        let simple = run("SimpleEnv", 1, seed);
        assert!(simple > -1.0, "SimpleEnv seed {seed}: {simple}");
    }
}
