//! oswm-infer in a fixed-rate control loop: model-predictive control of Pendulum-v1 at its
//! own rate (dt = 0.05 s, 20 Hz) with the engine's `no_std` planner.
//!
//! Setup (allocates): a context of 1,000 random transitions of the real pendulum, encoded
//! once; a planner (Pendulum-v1's planner and horizon from the protocol table, 64
//! sequences, 2 refits: fewer than `oswm plan`'s 100 x 3, for the period) whose dynamics are the
//! model with a workspace sized for the population. Then one episode of 200 control steps:
//! at each tick the controller plans from the measured state, applies the first action,
//! and waits for the next tick. A counting allocator checks that planning allocates
//! nothing after setup; the example prints the median and worst-case control-step time
//! over the episode and how many ticks it overran.
//!
//! `cargo run --release --example control_loop -- [MODEL]` (default: the shipped default
//! model; `models/small/model.safetensors` is the control-loop model).

use oswm_env::Env;
use oswm_infer::plan::{ContextDynamics, PlanActions, PlanConfig, Planner};
use oswm_infer::{Context, Model, NeverTerminates};
use oswm_lab::plan::KnownCost;
use oswm_lab::world_model::paper_context;
use oswm_rng::Rng;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// Counts every allocation of the process.
struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call forwards to the system allocator unchanged; the counter only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded as received.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded as received.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded as received.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Pendulum-v1's control period (gymnasium's `dt`), s.
const PERIOD: Duration = Duration::from_millis(50);
/// Control steps of one episode (Pendulum-v1's limit).
const STEPS: usize = 200;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "models/default/model.safetensors".into());
    let model = Model::from_safetensors(&std::fs::read(&path)?)?;
    let context = paper_context("Pendulum-v1", 1000, &mut Rng::new(0, &[1]))?;
    let ctx = Context::encode(&model, &context)?;
    let defaults = oswm_lab::protocol::plan_defaults("Pendulum-v1");
    let config = PlanConfig {
        method: defaults.method,
        horizon: defaults.horizon,
        population: 64,
        iterations: 2,
        ..PlanConfig::default()
    };
    let mut dynamics = ContextDynamics::new(&model, &ctx, config.population)?;
    let actions = PlanActions::Box {
        low: vec![-2.0],
        high: vec![2.0],
    };
    let mut planner = Planner::new(&dynamics, actions, config)?;
    let mut cost = KnownCost::new("Pendulum-v1").ok_or("no known cost for Pendulum-v1")?;
    let mut plan_rng = Rng::new(0, &[2]);
    let mut real = oswm_env::make("Pendulum-v1")?;
    let mut state = real.reset(&mut Rng::new(0, &[3]));
    // One plan before the clock starts: the warm start's first fill is setup too.
    planner.plan(
        &mut dynamics,
        &state,
        &mut NeverTerminates,
        &mut cost,
        &mut plan_rng,
    )?;

    let mut step_times = Vec::with_capacity(STEPS);
    let (mut ret, mut overruns, mut planner_allocations) = (0.0, 0, 0);
    let mut action = [0.0f32];
    let mut tick = Instant::now();
    for _ in 0..STEPS {
        let started = Instant::now();
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        let planned = planner.plan(
            &mut dynamics,
            &state,
            &mut NeverTerminates,
            &mut cost,
            &mut plan_rng,
        )?;
        action[0] = planned[0];
        planner_allocations += ALLOCATIONS.load(Ordering::Relaxed) - before;
        step_times.push(started.elapsed());
        // The plant: the real pendulum advances one period under the action.
        let s = real.step(&action)?;
        ret += s.reward;
        state.copy_from_slice(&s.observation);
        tick += PERIOD;
        match tick.checked_duration_since(Instant::now()) {
            Some(wait) => std::thread::sleep(wait),
            None => {
                overruns += 1;
                tick = Instant::now();
            }
        }
        if s.terminated || s.truncated {
            break;
        }
    }
    step_times.sort();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    println!(
        "{path}: Pendulum-v1 at {} Hz, {} control steps, real return {ret:.1}",
        1000 / PERIOD.as_millis(),
        step_times.len()
    );
    println!(
        "control step (plan): median {:.1} ms, worst {:.1} ms, {overruns} ticks overrun the {} ms period",
        ms(step_times[step_times.len() / 2]),
        ms(*step_times.last().ok_or("no step ran")?),
        PERIOD.as_millis()
    );
    println!("allocations while planning, after setup: {planner_allocations}");
    if planner_allocations != 0 {
        return Err("the planner allocated inside the control loop".into());
    }
    Ok(())
}
