//! World-model stepping under criterion: the cached step at batch 1, 8 and 64 and the
//! naive full-recompute step, for the paper's size (random weights) and the shipped model.
//! Before the criterion groups it prints the one-run report of `oswm bench` (ratios to
//! the naive step, to the streaming time and to the matmul peak measured beside each step).
//!
//! `cargo bench --bench stepping`

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use oswm_infer::{config::ModelConfig, predict_naive, Context, Model, Workspace};
use oswm_infer::{Predictions, Queries};
use oswm_lab::bench::{format, measure, transitions, CONTEXT};
use oswm_train::export::{to_safetensors, ExportDtype};
use oswm_train::network::Network;
use oswm_train::params::{init_params, Init};

fn models() -> Vec<(String, Model)> {
    let net = Network::new(ModelConfig::paper());
    let p = init_params(&net, Init::NonZero, 0);
    let mut out = vec![(
        "paper-f32".to_string(),
        Model::from_safetensors(&to_safetensors(&net, &p, ExportDtype::F32)).unwrap(),
    )];
    let shipped = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/models/default/model.safetensors"
    );
    if let Ok(bytes) = std::fs::read(shipped) {
        out.push((
            "default".to_string(),
            Model::from_safetensors(&bytes).unwrap(),
        ));
    }
    out
}

fn stepping(c: &mut Criterion) {
    let models = models();
    for (name, model) in &models {
        print!("{}", format(&measure(name, model, 3)));
    }
    for (name, model) in &models {
        let ctx = Context::encode_with(
            model,
            &transitions(CONTEXT, 1),
            oswm_infer::BaselineMode::None,
        )
        .unwrap();
        let q = transitions(64, 2);
        let states: Vec<f32> = (0..64).flat_map(|i| q.state(i).to_vec()).collect();
        let actions: Vec<f32> = (0..64).flat_map(|i| q.action(i).to_vec()).collect();
        let mut ws = Workspace::with_capacity(model, &ctx, 64);
        let (mut ns, mut r) = (vec![0.0; 256], vec![0.0; 64]);
        let mut g = c.benchmark_group(name.as_str());
        g.sample_size(20);
        for b in [1usize, 8, 64] {
            g.bench_function(format!("cached step, batch {b}"), |bench| {
                bench.iter(|| {
                    ws.predict(
                        model,
                        &ctx,
                        Queries::new(&states[..4 * b], &actions[..b]),
                        Predictions::new(&mut ns[..4 * b], &mut r[..b]),
                    )
                    .unwrap()
                })
            });
        }
        g.sample_size(10);
        g.bench_function("naive step", |bench| {
            bench.iter_batched(
                || (),
                |_| {
                    predict_naive(
                        model,
                        &ctx,
                        Queries::new(&states[..4], &actions[..1]),
                        Predictions::new(&mut ns[..4], &mut r[..1]),
                    )
                    .unwrap()
                },
                BatchSize::PerIteration,
            )
        });
        g.finish();
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(3));
    targets = stepping
}
criterion_main!(benches);
