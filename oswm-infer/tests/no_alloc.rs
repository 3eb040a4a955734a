//! After its first call, the query path allocates nothing: a counting global allocator
//! watches batch predictions, context-ensemble predictions, plans and simulator steps.

use oswm_infer::plan::Dynamics;
use oswm_infer::{
    ActionSpace, Context, ContextEnsemble, EnsemblePrediction, EnsembleWorkspace, Model,
    NeverTerminates, Resample, Simulator, SimulatorOptions, Transitions, Workspace,
};
use oswm_infer::{Predictions, Queries};
use std::alloc::{GlobalAlloc, Layout, System};

struct Counting;

thread_local! {
    /// Whether this thread's allocations count: only a test's own thread is watched
    /// (the test harness allocates on its threads now and then, which is not the step path).
    static WATCHED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    /// This thread's watched allocations, so tests running side by side count apart.
    static COUNT: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

fn count() {
    if WATCHED.with(|w| w.get()) {
        COUNT.with(|c| c.set(c.get() + 1));
    }
}

/// Allocations counted on this thread so far.
fn allocations() -> usize {
    COUNT.with(|c| c.get())
}

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn queries_and_steps_allocate_nothing_after_the_first_call() {
    // The test's thread is watched; every other thread (the harness's) is not.
    WATCHED.with(|w| w.set(true));
    // Next-state and delta-target models take the same step path; the int8 copy takes
    // the int8 kernels and the f16 cache.
    for file in [
        "tiny.safetensors",
        "tiny-delta.safetensors",
        "tiny-int8.safetensors",
    ] {
        for baseline in oswm_infer::BaselineMode::ALL {
            check_no_alloc(file, baseline);
        }
    }
}

/// Queries and simulator steps of `file`'s model against a context encoded with
/// `baseline` (whose terms' scratch the workspace holds).
fn check_no_alloc(file: &str, baseline: oswm_infer::BaselineMode) {
    let path = format!(
        "{}/fixtures/{file}",
        concat!(env!("CARGO_MANIFEST_DIR"), "/..")
    );
    let bytes = std::fs::read(path).unwrap();
    let model = Model::from_safetensors(&bytes).unwrap();
    let mut tr = Transitions::new(2, ActionSpace::Continuous { dims: 1 }).unwrap();
    for i in 0..50 {
        let s = [i as f32 * 0.1, (i as f32).sin()];
        tr.push(
            &s,
            &[(i % 3) as f32 - 1.0],
            &[s[0] + 0.1, s[1] * 0.5],
            -s[0],
            i % 10 == 0,
        )
        .unwrap();
    }
    let ctx = Context::encode_with(&model, &tr, baseline).unwrap();
    let mut ws = Workspace::new();
    let states = [0.1f32, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8];
    let actions = [0.5f32, -0.5, 1.0, 0.0];
    let (mut ns, mut r) = ([0.0f32; 8], [0.0f32; 4]);
    ws.predict(
        &model,
        &ctx,
        Queries::new(&states, &actions),
        Predictions::new(&mut ns, &mut r),
    )
    .unwrap();
    let mut sim = Simulator::new(
        &model,
        &ctx,
        NeverTerminates,
        SimulatorOptions {
            max_steps: 1000,
            round_states: false,
        },
    )
    .unwrap();
    sim.reset(&[0.0, 0.0]).unwrap();
    let mut rng = oswm_rng::Rng::new(2, &[]);
    let ens = ContextEnsemble::encode(&model, &tr, 3, Resample::Bootstrap, &mut rng).unwrap();
    let mut ews = EnsembleWorkspace::with_capacity(&model, &ens, 4);
    let (mut ens_ns, mut ens_std, mut ens_r, mut ens_rstd) =
        ([0.0f32; 8], [0.0f32; 8], [0.0f32; 4], [0.0f32; 4]);

    let plan_config = oswm_infer::plan::PlanConfig {
        horizon: 3,
        population: 8,
        iterations: 2,
        keep_elites: 0.25,
        momentum: 0.1,
        noise_correlation: 0.5,
        ..Default::default()
    };
    let boxed = oswm_infer::plan::PlanActions::Box {
        low: vec![-1.0],
        high: vec![1.0],
    };
    // Planned in corrected by the last real transition, as `oswm plan --correction`.
    let mut dynamics = oswm_infer::plan::Corrected::new(
        oswm_infer::plan::ContextDynamics::new(&model, &ctx, 8).unwrap(),
        0.5,
    )
    .unwrap();
    let mut planner = oswm_infer::plan::Planner::new(&dynamics, boxed, plan_config).unwrap();
    let mut plan_rng = oswm_rng::Rng::new(4, &[]);
    let mut objective = oswm_infer::plan::PredictedReward;
    planner
        .plan(
            &mut dynamics,
            &[0.1, 0.2],
            &mut NeverTerminates,
            &mut objective,
            &mut plan_rng,
        )
        .unwrap();

    let before = allocations();
    for k in 0..100 {
        let b = 1 + k % 4;
        ws.predict(
            &model,
            &ctx,
            Queries::new(&states[..2 * b], &actions[..b]),
            Predictions::new(&mut ns[..2 * b], &mut r[..b]),
        )
        .unwrap();
        let mut p = EnsemblePrediction {
            next_states: &mut ens_ns[..2 * b],
            next_state_std: &mut ens_std[..2 * b],
            rewards: &mut ens_r[..b],
            reward_std: &mut ens_rstd[..b],
        };
        ews.predict(
            &model,
            &ens,
            Queries::new(&states[..2 * b], &actions[..b]),
            &mut p,
        )
        .unwrap();
        let a = planner
            .plan(
                &mut dynamics,
                &[0.1, 0.2],
                &mut NeverTerminates,
                &mut objective,
                &mut plan_rng,
            )
            .unwrap()[0];
        assert!((-1.0..=1.0).contains(&a));
        dynamics
            .observe(&[0.1, 0.2], &[a], &[0.15, 0.25], 0.5)
            .unwrap();
        let step = sim.step(&[0.3]).unwrap();
        assert!(step.reward.is_finite() && !step.terminated);
    }
    let after = allocations();
    assert_eq!(
        after - before,
        0,
        "{file} ({baseline:?}): the step path allocated {} times",
        after - before
    );
    assert!(before > 0, "the counter counts");
}
