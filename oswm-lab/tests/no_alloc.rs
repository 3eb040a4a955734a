//! `OswmEnv::step` (the world model as an environment, with and without the ensemble's
//! uncertainty) allocates nothing after its first call: the heap counter of
//! `oswm_lab::memory` counts this thread's allocations around it.

use oswm_env::Env;
use oswm_infer::{Context, ContextEnsemble, Model, Resample};
use oswm_lab::memory::{allocations_of, PeakAlloc};
use oswm_lab::world_model::{random_transitions, OswmEnv, Starts, UncertaintyOptions};

#[global_allocator]
static GLOBAL: PeakAlloc = PeakAlloc;

#[test]
fn oswm_env_step_allocates_nothing_after_the_first_call() {
    // Set up unwatched: the context, the model, the ensemble and the environments.
    let bytes = std::fs::read(format!(
        "{}/fixtures/tiny.safetensors",
        concat!(env!("CARGO_MANIFEST_DIR"), "/..")
    ))
    .unwrap();
    let model = Model::from_safetensors(&bytes).unwrap();
    let mut rng = oswm_rng::Rng::new(3, &[]);
    let mut real = oswm_env::make("Pendulum-v1").unwrap();
    let tr = random_transitions(real.as_mut(), 120, &mut rng).unwrap();
    let ctx = Context::encode(&model, &tr).unwrap();
    let ens = ContextEnsemble::encode(&model, &tr, 3, Resample::Bootstrap, &mut rng).unwrap();
    let options = UncertaintyOptions {
        members: 3,
        penalty: 0.5,
        max_spread: 1e9,
        range_margin: 1e9,
        halt_penalty: None,
    };
    for uncertain in [false, true] {
        let mut env = OswmEnv::new(&model, &ctx, "Pendulum-v1", Starts::RealResets).unwrap();
        if uncertain {
            env = env.with_uncertainty(&ens, options);
        }
        env.reset(&mut rng);
        env.step(&[0.5]).unwrap();
        let ((), count) = allocations_of(|| {
            for k in 0..150 {
                let s = env.step(&[(k % 5) as f32 * 0.4 - 0.8]).unwrap();
                assert!(s.reward.is_finite() && s.observation.len() == 3 && !s.truncated);
            }
        });
        assert_eq!(count, 0, "uncertainty {uncertain}: OswmEnv::step allocated");
    }
    // The counter sees an allocation of this thread.
    let (v, count) = allocations_of(|| std::hint::black_box(vec![1u8; 8]));
    assert!(count >= 1 && v.len() == 8);
}
