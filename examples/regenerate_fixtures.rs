//! Regenerates `fixtures/`: a tiny model with every tensor random and non-zero (f32, with
//! f16 and int8 copies), the same weights as a delta-target model, a context and queries
//! from a small damped system, and the predictions that oswm-train's own forward computes for them.
//!
//! `cargo run --release --example regenerate_fixtures -- fixtures`

use oswm_files::write_atomic;
use oswm_infer::config::{Activation, BranchConfig, ModelConfig, Target};
use oswm_infer::{ActionSpace, Transitions};
use oswm_rng::Rng;
use oswm_train::export::{to_safetensors, ExportDtype};
use oswm_train::network::Network;
use oswm_train::params::{init_params, Init};
use std::path::PathBuf;

/// The fixture model: paper slot counts, tiny widths.
fn tiny(target: Target) -> ModelConfig {
    ModelConfig {
        max_state_dims: 11,
        max_action_dims: 3,
        emsize: 16,
        nhead: 2,
        nlayers: 2,
        nhid: 24,
        layer_norm_eps: 1e-5,
        encoder: BranchConfig {
            width: 12,
            depth: 2,
            activation: Activation::Gelu,
            bias: true,
            residual: true,
        },
        decoder: BranchConfig {
            width: 8,
            depth: 2,
            activation: Activation::Sigmoid,
            bias: false,
            residual: true,
        },
        target,
        baseline: oswm_infer::BaselineMode::None,
    }
}

/// A damped oscillator with a pushed third dim: state (x, v, z), action one force.
fn system(s: &[f32], a: f32) -> (Vec<f32>, f32) {
    let (x, v, z) = (s[0], s[1], s[2]);
    let v2 = 0.95 * v - 0.1 * x + 0.05 * a;
    let x2 = x + 0.1 * v2;
    let z2 = 0.8 * z + 0.2 * a * a;
    (vec![x2, v2, z2], -(x2 * x2) - 0.01 * a * a)
}

fn main() {
    let dir = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "fixtures".into()));
    std::fs::create_dir_all(&dir).unwrap();
    let net = Network::new(tiny(Target::NextState));
    let params = init_params(&net, Init::NonZero, 2024);
    // Same tensors, other target: the parameter layout does not depend on it.
    let delta = Network::new(tiny(Target::Delta));
    write_atomic(
        &dir.join("tiny.safetensors"),
        &to_safetensors(&net, &params, ExportDtype::F32),
    )
    .unwrap();
    write_atomic(
        &dir.join("tiny-f16.safetensors"),
        &to_safetensors(&net, &params, ExportDtype::F16),
    )
    .unwrap();
    write_atomic(
        &dir.join("tiny-int8.safetensors"),
        &to_safetensors(&net, &params, ExportDtype::Int8),
    )
    .unwrap();
    write_atomic(
        &dir.join("tiny-delta.safetensors"),
        &to_safetensors(&delta, &params, ExportDtype::F32),
    )
    .unwrap();

    let mut rng = Rng::new(77, &[]);
    let mut tr = Transitions::new(3, ActionSpace::Continuous { dims: 1 }).unwrap();
    let mut ctx = String::from("s0,s1,s2,a0,ns0,ns1,ns2,r\n");
    let mut s = vec![0.0f32; 3];
    for i in 0..64 {
        let start = i % 16 == 0;
        if start {
            s = (0..3).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        }
        let a = rng.range_f32(-2.0, 2.0);
        let (ns, r) = system(&s, a);
        tr.push(&s, &[a], &ns, r, start).unwrap();
        ctx.push_str(&format!(
            "{},{},{},{},{},{},{},{}\n",
            s[0], s[1], s[2], a, ns[0], ns[1], ns[2], r
        ));
        s = ns;
    }
    let mut queries = String::from("s0,s1,s2,a0\n");
    let (mut qs, mut qa) = (Vec::new(), Vec::new());
    for _ in 0..12 {
        let q: Vec<f32> = (0..3).map(|_| rng.range_f32(-1.5, 1.5)).collect();
        let a = rng.range_f32(-2.0, 2.0);
        queries.push_str(&format!("{},{},{},{}\n", q[0], q[1], q[2], a));
        qs.extend(q);
        qa.push(a);
    }
    // With the closed-form baseline (linear) too: the trainer's forward with its fit.
    let linear = Network::new(ModelConfig {
        baseline: oswm_infer::BaselineMode::Linear,
        ..tiny(Target::NextState)
    });
    for (net, file) in [
        (&net, "expected.csv"),
        (&delta, "expected-delta.csv"),
        (&linear, "expected-linear.csv"),
    ] {
        let (ns, r) = net.predict_raw(&params, &tr, &qs, &qa);
        let mut expected = String::from("ns0,ns1,ns2,r\n");
        for i in 0..12 {
            expected.push_str(&format!(
                "{},{},{},{}\n",
                ns[3 * i],
                ns[3 * i + 1],
                ns[3 * i + 2],
                r[i]
            ));
        }
        write_atomic(&dir.join(file), expected.as_bytes()).unwrap();
    }
    write_atomic(&dir.join("context.csv"), ctx.as_bytes()).unwrap();
    write_atomic(&dir.join("queries.csv"), queries.as_bytes()).unwrap();
    // The context encoded by the engine, for the freestanding run (`freestanding/`).
    let engine =
        oswm_infer::Model::from_safetensors(&to_safetensors(&net, &params, ExportDtype::F32))
            .unwrap();
    let encoded = oswm_infer::Context::encode(&engine, &tr).unwrap();
    write_atomic(&dir.join("tiny-context.snapshot"), &encoded.to_snapshot()).unwrap();
    // The context encoded with the linear baseline, which the freestanding run checks
    // against expected-linear.csv.
    let encoded =
        oswm_infer::Context::encode_with(&engine, &tr, oswm_infer::BaselineMode::Linear).unwrap();
    write_atomic(
        &dir.join("tiny-context-linear.snapshot"),
        &encoded.to_snapshot(),
    )
    .unwrap();
    println!("wrote {}", dir.display());
}
