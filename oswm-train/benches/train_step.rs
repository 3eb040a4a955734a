//! Seconds per training step (prior batch, forward, backward, clip, AdamW) at eval
//! position 800 of 1001, batch 8, for the paper's model and the shipped default, with f32
//! products and with the fastest bf16 path this CPU has, in one run.
//! PyTorch 2.15 on the project's 2-core AMX machine took 4.6 s f32 (fused attention) and
//! 1.66 s with bf16 autocast at the paper's size, 1.07 s and 0.77 s at the default's
//! (the brief); those are the printed baselines, since PyTorch is not installed here, and
//! they hold only for that machine.
//!
//! `cargo bench -p oswm-train --bench train_step [-- WORD...]`: with words, only the
//! lines whose configuration (`paper`, `default`) or path (`f32`, `bf16`) is among them.
//! With `--no-default-features` the build holds no AVX-512 code, so an AVX-512 machine
//! times what an AVX2-only one runs (`tools/experiments/bench/avx2_emulation.sh`).

use oswm_matmul::MatmulPath;
use oswm_optim::{clip_grad_norm, AdamState};
use oswm_train::network::Network;
use oswm_train::params::{init_params, Init};
use oswm_train::prior::sample_batch;
use oswm_train::train::{batch_loss, retain_freed_memory, Gradients, TrainConfig};
use std::time::Instant;

fn main() {
    retain_freed_memory();
    let threads = rayon::current_num_threads();
    println!(
        "{} ({threads} threads); f32 and element-wise code: {}; bf16 path: {}",
        oswm_matmul::cpu_name(),
        oswm_matmul::vector_isa(),
        MatmulPath::fastest_bf16().map_or("none", |p| p.describe())
    );
    let words: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let wanted = |w: &str| words.is_empty() || words.iter().any(|x| x == w);
    if wanted("matmul") {
        matmul_rates();
        if words.iter().all(|w| w == "matmul") && !words.is_empty() {
            return;
        }
    }
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs");
    for (name, file, pytorch) in [
        ("paper", "paper.toml", [4.6, 1.66]),
        ("default", "default.toml", [1.07, 0.77]),
    ] {
        let cfg =
            TrainConfig::from_toml(&std::fs::read_to_string(format!("{root}/{file}")).unwrap())
                .unwrap();
        let mut f32_time = None;
        let paths = [Some(MatmulPath::F32), MatmulPath::fastest_bf16()];
        for (path, pytorch) in paths.into_iter().zip(pytorch) {
            let Some(path) = path else { continue };
            let kind = if path.is_bf16() { "bf16" } else { "f32" };
            if !wanted(name) && words.iter().any(|w| w == "paper" || w == "default")
                || !wanted(kind) && words.iter().any(|w| w == "f32" || w == "bf16")
            {
                continue;
            }
            let mut net = Network::new(cfg.model.to_config(&cfg.prior).unwrap());
            net.matmul = path;
            let (median, min) = step_seconds(&net, &cfg, if name == "paper" { 5 } else { 9 });
            let vs_f32 = f32_time.map_or(String::new(), |t: f64| {
                format!(", {:.2}x our f32", t / median)
            });
            f32_time.get_or_insert(median);
            // The brief's PyTorch figures ran AVX-512 code on the AMX Xeon: no baseline
            // where none runs here (an AVX2 build, or an AVX2-only CPU such as the EPYC).
            let baseline = if oswm_matmul::avx512_copies_run() {
                format!("PyTorch {pytorch} s: {:.2}x its speed", pytorch / median)
            } else {
                "no PyTorch baseline for AVX2 code: tools/experiments/bench/avx2_emulation.sh"
                    .into()
            };
            println!(
                "train step {name:<8} {:<18} {} params, batch {} x {}: median {median:.2} s, min {min:.2} s ({baseline}{vs_f32})",
                path.describe(),
                net.n_params,
                cfg.batch_size,
                cfg.prior.seq_len,
            );
        }
    }
}

/// GFLOP/s of one thread's products on the default model's shapes, on every path here.
fn matmul_rates() {
    use oswm_matmul::View;
    // (what, m, n, k, A transposed, B transposed)
    let shapes = [
        ("in-projection  1001x768x256", 1001, 768, 256, false, true),
        ("weight grad     768x256x1001", 768, 256, 1001, true, false),
        ("scores          128x800x64", 128, 800, 64, false, true),
        ("probs x V       128x64x800", 128, 64, 800, false, false),
    ];
    let data: Vec<f32> = (0..1024 * 1024)
        .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0)
        .collect();
    for (what, m, n, k, at, bt) in shapes {
        let mut line = format!("matmul {what}:");
        // C on a cache line, as the trainer's buffers are (`oswm_matmul::Aligned`).
        let mut c_buf = oswm_matmul::Aligned::<f32>::default();
        let c = c_buf.zeroed(m * n);
        for path in MatmulPath::ALL
            .into_iter()
            .filter(|p| p.available() && *p != MatmulPath::Bf16Portable)
        {
            let a = View {
                data: &data,
                ld: if at { m } else { k },
                t: at,
            };
            let b = View {
                data: &data,
                ld: if bt { k } else { n },
                t: bt,
            };
            let reps = 20;
            let t = Instant::now();
            for _ in 0..reps {
                path.matmul(c, n, a, b, [m, n, k], false);
            }
            let gflops = 2.0 * (m * n * k * reps) as f64 / t.elapsed().as_secs_f64() / 1e9;
            line.push_str(&format!(" {} {gflops:.0} GFLOP/s;", path.describe()));
        }
        println!("{line}");
    }
}

/// Median and minimum seconds of `reps` steps after one warm-up step, at eval position
/// 800 (the minimum is the figure least disturbed by other work on a shared machine).
fn step_seconds(net: &Network, cfg: &TrainConfig, reps: usize) -> (f64, f64) {
    let mut params = init_params(net, Init::Reference, 0);
    let mut adam = AdamState::new(net.n_params);
    let mut grad = Gradients::default();
    let pos = 800.min(cfg.prior.seq_len - 2);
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
        batch_loss(net, &params, &batch, pos, Some(&mut grad));
        clip_grad_norm(&mut grad.total, cfg.clip_norm);
        cfg.adamw()
            .update(&mut params, &grad.total, &mut adam, cfg.lr);
        if step > 0 {
            times.push(t.elapsed().as_secs_f64());
        }
    }
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], times[0])
}
