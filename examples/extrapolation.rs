//! What a model predicts outside its context: CartPole-v0 with the paper's context (1,000
//! random-action transitions, the very contexts of `oswm solve --seed S` and of Table 1's
//! seeds 0 to 2), the cart placed beyond the positions the context saw, and
//! the one-step change of position and velocity the model predicts beside the real
//! environment's (whose dynamics do not depend on the position at all).
//! `cargo run --release --example extrapolation [-- MODEL]`
use oswm_env::Env;
use oswm_infer::{Context, Model, Workspace};
use oswm_infer::{Predictions, Queries};
use oswm_lab::solve::context_stream;
use oswm_lab::world_model::paper_context;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "models/default/model.safetensors".into());
    let model = Model::from_safetensors(&std::fs::read(&path)?)?;
    let mut real = oswm_env::make("CartPole-v0")?;
    println!("{path}, CartPole-v0, push right (action 1), from v = theta = omega = 0");
    for seed in 0..3 {
        let tr = paper_context("CartPole-v0", 1000, &mut context_stream(seed))?;
        let ctx = Context::encode(&model, &tr)?;
        let (lo, hi) = ctx.state_range(0).ok_or("no position dimension")?;
        println!("context seed {seed}: cart positions {lo:.2} to {hi:.2} m");
        println!("  x (m)   model dx   real dx   model dv   real dv   (m, m/s)");
        let mut ws = Workspace::with_capacity(&model, &ctx, 1);
        for x in [-2.0f32, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0] {
            let s = [x, 0.0, 0.0, 0.0];
            let (mut ns, mut r) = ([0.0f32; 4], [0.0f32]);
            ws.predict(
                &model,
                &ctx,
                Queries::new(&s, &[1.0]),
                Predictions::new(&mut ns, &mut r),
            )?;
            real.set_state(&s.map(f64::from), 0)?;
            let step = real.step(&[1.0])?;
            println!(
                "  {x:>5.1}   {:>8.4}  {:>8.4}   {:>8.3}  {:>8.3}",
                ns[0] - x,
                step.observation[0] - x,
                ns[1],
                step.observation[1]
            );
        }
    }
    Ok(())
}
