//! OSWM's environment with the context ensemble's options (MOPO's penalty, the spread
//! threshold, the context's range, MOReL's halt): each option changes exactly the step
//! it says it changes.

use oswm_env::Env;
use oswm_infer::{Context, ContextEnsemble, Model, Resample};
use oswm_lab::world_model::{random_transitions, OswmEnv, Starts, UncertaintyOptions};

struct Setup {
    model: Model,
    ctx: Context,
    ens: ContextEnsemble,
}

fn setup() -> Setup {
    setup_with("tiny.safetensors")
}

fn setup_with(model: &str) -> Setup {
    let bytes = std::fs::read(format!(
        "{}/fixtures/{model}",
        concat!(env!("CARGO_MANIFEST_DIR"), "/..")
    ))
    .unwrap();
    let model = Model::from_safetensors(&bytes).unwrap();
    let mut rng = oswm_rng::Rng::new(5, &[]);
    let mut real = oswm_env::make("Pendulum-v1").unwrap();
    let tr = random_transitions(real.as_mut(), 120, &mut rng).unwrap();
    let ctx = Context::encode(&model, &tr).unwrap();
    let ens = ContextEnsemble::encode(&model, &tr, 4, Resample::Bootstrap, &mut rng).unwrap();
    Setup { model, ctx, ens }
}

/// One imagined step from a fixed state (`None`: no options at all).
fn step(s: &Setup, options: Option<UncertaintyOptions>) -> oswm_env::Step {
    step_from(s, options, &[0.6, -0.8, 1.5])
}

fn step_from(s: &Setup, options: Option<UncertaintyOptions>, state: &[f64]) -> oswm_env::Step {
    let mut env = OswmEnv::new(&s.model, &s.ctx, "Pendulum-v1", Starts::RealResets).unwrap();
    if let Some(o) = options {
        env = env.with_uncertainty(&s.ens, o);
    }
    env.reset(&mut oswm_rng::Rng::new(1, &[]));
    env.set_state(state, 0).unwrap();
    env.step(&[1.2]).unwrap()
}

fn options(penalty: f64, max_spread: f64, halt_penalty: Option<f64>) -> UncertaintyOptions {
    UncertaintyOptions {
        members: 4,
        penalty,
        max_spread,
        range_margin: f64::INFINITY,
        halt_penalty,
    }
}

#[test]
fn the_penalty_is_linear_in_lambda_and_leaves_the_state_alone() {
    let s = setup();
    let plain = step(&s, None);
    let r = |lambda| step(&s, Some(options(lambda, f64::INFINITY, None)));
    let (r0, r2, r4) = (r(0.0), r(2.0), r(4.0));
    assert_eq!(r0.reward, plain.reward, "λ = 0 is the plain step");
    assert_eq!(r2.observation, plain.observation);
    let spread2 = r0.reward - r2.reward;
    assert!(
        spread2 > 0.0,
        "bootstrap members disagree somewhere: {spread2}"
    );
    let spread4 = r0.reward - r4.reward;
    assert!(
        (spread4 - 2.0 * spread2).abs() <= 1e-9 * spread4.abs().max(1.0),
        "{spread4} vs 2 x {spread2}"
    );
    assert!(!r4.terminated && !r4.truncated);
}

#[test]
fn crossing_the_threshold_truncates_or_halts_with_the_penalty() {
    let s = setup();
    let plain = step(&s, None);
    assert!(!plain.terminated && !plain.truncated);
    // A threshold no spread reaches changes nothing.
    let wide = step(&s, Some(options(0.0, 1e9, Some(5.0))));
    assert!(!wide.terminated && !wide.truncated);
    assert_eq!(wide.reward, plain.reward);
    // One every spread crosses: truncated by default, so PPO bootstraps through it ...
    let cut = step(&s, Some(options(0.0, 1e-12, None)));
    assert!(cut.truncated && !cut.terminated);
    assert_eq!(cut.reward, plain.reward);
    // ... or, with κ, MOReL's halt: a termination that costs κ.
    let halt = step(&s, Some(options(0.0, 1e-12, Some(5.0))));
    assert!(halt.terminated && !halt.truncated);
    assert_eq!(halt.reward, plain.reward - 5.0);
    assert_eq!(halt.observation, plain.observation);
}

#[test]
fn leaving_the_contexts_range_ends_the_episode() {
    // A delta model adds a change of a few context stds to the state, so from an angular
    // velocity of 40 rad/s (Pendulum-v1 never passes 8, so neither does its context) the
    // next state lies far outside the context's range.
    let s = setup_with("tiny-delta.safetensors");
    let far = [0.6, -0.8, 40.0];
    let plain = step_from(&s, None, &far);
    assert!(plain.observation[2] > 20.0, "{:?}", plain.observation);
    let margin = |m, halt| UncertaintyOptions {
        range_margin: m,
        ..options(0.0, f64::INFINITY, halt)
    };
    let cut = step_from(&s, Some(margin(1.0, None)), &far);
    assert!(cut.truncated && !cut.terminated);
    assert_eq!(cut.reward, plain.reward);
    let halt = step_from(&s, Some(margin(1.0, Some(2.0))), &far);
    assert!(halt.terminated && !halt.truncated);
    assert_eq!(halt.reward, plain.reward - 2.0);
    // A margin wider than the state's distance changes nothing.
    let wide = step_from(&s, Some(margin(1e6, Some(2.0))), &far);
    assert!(!wide.terminated && !wide.truncated);
}
