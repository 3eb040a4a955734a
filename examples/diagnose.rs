//! One-step prediction error of a model on an environment (normalised by the context's
//! target std), random-action transitions. `cargo run --release --example diagnose -- MODEL ENV`
use oswm_infer::{Context, Model, Workspace};
use oswm_infer::{Predictions, Queries};
use oswm_lab::world_model::{collect_context, Strategy};
use oswm_rng::Rng;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let model = Model::from_safetensors(&std::fs::read(&args[1]).unwrap()).unwrap();
    let mut env = oswm_env::make(&args[2]).unwrap();
    let mut rng = Rng::new(0, &[]);
    let ctx_tr = collect_context(
        env.as_mut(),
        Strategy::Random,
        None,
        1000,
        (50, oswm_lab::protocol::past_end(&args[2])),
        &mut rng,
    )
    .unwrap();
    let test =
        collect_context(env.as_mut(), Strategy::Random, None, 500, (50, 0), &mut rng).unwrap();
    let ctx = Context::encode(&model, &ctx_tr).unwrap();
    let ds = test.state_dims();
    let mut ws = Workspace::new();
    let mut err = vec![0.0f64; ds + 1];
    let mut base = vec![0.0f64; ds + 1];
    for i in 0..test.len() {
        let (mut ns, mut r) = (vec![0.0; ds], [0.0]);
        ws.predict(
            &model,
            &ctx,
            Queries::new(test.state(i), test.action(i)),
            Predictions::new(&mut ns, &mut r),
        )
        .unwrap();
        for j in 0..ds {
            let sd = ctx.y_stats().std[j].max(1e-12) as f64;
            err[j] += ((ns[j] - test.next_state(i)[j]) as f64 / sd).powi(2);
            // Baseline: predict s' = s.
            base[j] += ((test.state(i)[j] - test.next_state(i)[j]) as f64 / sd).powi(2);
        }
        let sd = ctx.y_stats().std[13].max(1e-12) as f64;
        err[ds] += ((r[0] - test.reward(i)) as f64 / sd).powi(2);
        base[ds] += ((ctx.y_stats().mean[13] - test.reward(i)) as f64 / sd).powi(2);
    }
    let n = test.len() as f64;
    println!(
        "normalised MSE per dim (last = reward): {:?}",
        err.iter().map(|e| e / n).collect::<Vec<_>>()
    );
    println!(
        "baseline s'=s / mean reward:            {:?}",
        base.iter().map(|e| e / n).collect::<Vec<_>>()
    );
}
