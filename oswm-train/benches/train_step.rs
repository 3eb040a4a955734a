//! Seconds per training step (prior batch, forward, backward, clip, AdamW) at eval
//! position 800 of 1001, batch 8, for the paper's model and the shipped default.
//! PyTorch 2.15 on the project's 2-core machine took 4.6 s (paper, fused attention) and
//! 1.07 s (the default's sizes) per step (the brief); those are the printed baselines,
//! since PyTorch is not installed here.
//!
//! `cargo bench -p oswm-train --bench train_step`

use oswm_train::network::Network;
use oswm_train::optim::{clip_grad_norm, AdamState};
use oswm_train::params::{init_params, Init};
use oswm_train::prior::sample_batch;
use oswm_train::train::{batch_loss, retain_freed_memory, Gradients, TrainConfig};
use std::time::Instant;

fn main() {
    retain_freed_memory();
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs");
    for (name, file, pytorch) in [
        ("paper", "paper.toml", 4.6),
        ("default", "default.toml", 1.07),
    ] {
        let cfg =
            TrainConfig::from_toml(&std::fs::read_to_string(format!("{root}/{file}")).unwrap())
                .unwrap();
        let net = Network::new(cfg.model.to_config(&cfg.prior).unwrap());
        let mut params = init_params(&net, Init::Reference, 0);
        let mut adam = AdamState::new(net.n_params);
        let mut grad = Gradients::default();
        let pos = 800.min(cfg.prior.seq_len - 2);
        let reps = if name == "paper" { 3 } else { 5 };
        let mut times = Vec::new();
        for step in 0..=reps {
            let t = Instant::now();
            let batch = sample_batch(
                &cfg.prior,
                net.config.target,
                0,
                &[step as u64],
                cfg.batch_size,
            );
            batch_loss(&net, &params, &batch, pos, Some(&mut grad));
            clip_grad_norm(&mut grad.total, cfg.clip_norm);
            cfg.adamw()
                .update(&mut params, &grad.total, &mut adam, cfg.lr);
            if step > 0 {
                times.push(t.elapsed().as_secs_f64());
            }
        }
        times.sort_by(f64::total_cmp);
        let median = times[times.len() / 2];
        println!(
            "train step {name:<8} {} params, batch {} x {}, eval pos {pos}: {median:.2} s (PyTorch {pytorch} s: {:.2}x its speed)",
            net.n_params,
            cfg.batch_size,
            cfg.prior.seq_len,
            pytorch / median
        );
    }
}
