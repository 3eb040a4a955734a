//! oswm-infer inside a control loop: a one-step model-predictive controller.
//!
//! A real system (here SimpleEnv of the paper: `s' = clip(s + a, -30, 30)`, `r = -|s'|`)
//! gives 200 random transitions as the context. Then, at every control step, the
//! controller asks the world model about 16 candidate actions in one batch and applies
//! the one with the best predicted reward. No allocation happens inside the loop.
//!
//! `cargo run --release --example control_loop -- [MODEL]` (default: the fixture model,
//! whose random weights make a poor controller; pass a trained model to see it work).

use oswm_infer::{ActionSpace, Context, Model, Transitions, Workspace};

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

    const CANDIDATES: usize = 16;
    let actions: Vec<f32> = (0..CANDIDATES)
        .map(|i| -10.0 + 20.0 * i as f32 / (CANDIDATES - 1) as f32)
        .collect();
    let mut states = [0.0f32; CANDIDATES];
    let (mut predicted, mut rewards) = ([0.0f32; CANDIDATES], [0.0f32; CANDIDATES]);
    let mut ws = Workspace::with_capacity(&model, &ctx, CANDIDATES);
    for episode in 0..3 {
        let mut s = rng.uniform(-5.0, 5.0);
        let mut ret = 0.0;
        for _ in 0..20 {
            states.iter_mut().for_each(|x| *x = s);
            ws.predict(
                &model,
                &ctx,
                &states,
                &actions,
                &mut predicted,
                &mut rewards,
            )?;
            let best = (0..CANDIDATES)
                .max_by(|&i, &j| rewards[i].total_cmp(&rewards[j]))
                .unwrap_or(0);
            let (next, r) = real_step(s, actions[best]);
            ret += r;
            s = next;
        }
        println!("episode {episode}: real return {ret:.2} (random actions average about -256)");
    }
    Ok(())
}
