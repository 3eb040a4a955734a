//! oswm-infer inside a control loop: model-predictive control with the engine's planner.
//!
//! A real system (here SimpleEnv of the paper: `s' = clip(s + a, -30, 30)`, `r = -|s'|`)
//! gives 200 random transitions as the context. Then, at every control step, a CEM plan
//! over a 5-step horizon (64 sequences, 3 refits, each horizon step one batched query)
//! picks the action, warm-started from the previous plan. No allocation happens inside
//! the loop.
//!
//! `cargo run --release --example control_loop -- [MODEL]` (default: the fixture model,
//! whose random weights make a poor controller; pass a trained model to see it work).

use oswm_infer::plan::{
    ContextDynamics, Method, PlanActions, PlanConfig, Planner, PredictedReward,
};
use oswm_infer::{ActionSpace, Context, Model, NeverTerminates, Transitions};

fn real_step(s: f32, a: f32) -> (f32, f32) {
    let next = (s + a).clamp(-30.0, 30.0);
    (next, -next.abs())
}

/// A small deterministic generator, so the example needs no dependency.
struct Lcg(u64);

impl Lcg {
    fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        lo + (hi - lo) * ((self.0 >> 40) as f32 / (1u64 << 24) as f32)
    }
}

/// The same generator as the planner's random source.
struct PlanRng(Lcg);

impl rand_core::RngCore for PlanRng {
    fn next_u32(&mut self) -> u32 {
        (self.next_u64() >> 32) as u32
    }
    fn next_u64(&mut self) -> u64 {
        self.0 .0 = self
            .0
             .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 .0
    }
    fn fill_bytes(&mut self, dest: &mut [u8]) {
        for chunk in dest.chunks_mut(8) {
            let v = self.next_u64().to_le_bytes();
            chunk.copy_from_slice(&v[..chunk.len()]);
        }
    }
    fn try_fill_bytes(&mut self, dest: &mut [u8]) -> Result<(), rand_core::Error> {
        self.fill_bytes(dest);
        Ok(())
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "fixtures/tiny.safetensors".into());
    let model = Model::from_safetensors(&std::fs::read(&path)?)?;
    let mut rng = Lcg(7);
    let mut context = Transitions::new(1, ActionSpace::Continuous { dims: 1 })?;
    let mut s = 0.0;
    for t in 0..200 {
        if t % 20 == 0 {
            s = rng.uniform(-5.0, 5.0);
        }
        let a = rng.uniform(-10.0, 10.0);
        let (next, r) = real_step(s, a);
        context.push(&[s], &[a], &[next], r, t % 20 == 0)?;
        s = next;
    }
    let ctx = Context::encode(&model, &context)?;

    let config = PlanConfig {
        method: Method::Cem,
        horizon: 5,
        population: 64,
        iterations: 3,
        ..PlanConfig::default()
    };
    let actions = PlanActions::Box {
        low: vec![-10.0],
        high: vec![10.0],
    };
    // OSWM as the planner's dynamics: the cached context and a workspace for the
    // population, so planning allocates nothing.
    let mut dynamics = ContextDynamics::new(&model, &ctx, config.population)?;
    let mut planner = Planner::new(&dynamics, actions, config)?;
    let mut plan_rng = PlanRng(Lcg(11));
    for episode in 0..3 {
        let mut s = rng.uniform(-5.0, 5.0);
        planner.reset();
        let mut ret = 0.0;
        for _ in 0..20 {
            let a = planner.plan(
                &mut dynamics,
                &[s],
                &mut NeverTerminates,
                &mut PredictedReward,
                &mut plan_rng,
            )?[0];
            let (next, r) = real_step(s, a);
            ret += r;
            s = next;
        }
        println!("episode {episode}: real return {ret:.2} (random actions average about -256)");
    }
    Ok(())
}
