//! Time to sample one training batch of the prior (8 x 1001 transitions), on all cores
//! and on one. The reference's Python prior took 3.06 s for this batch on the project's
//! 2-core machine (382 us a transition, measured when the project started), which is the baseline the
//! ratio is printed against; the reference itself cannot run here.
//!
//! `cargo bench -p oswm-train --bench prior`

use oswm_infer::Target;
use oswm_train::prior::{sample_batch, PriorConfig};
use std::time::Instant;

const REFERENCE_SECONDS: f64 = 3.06;

fn median_seconds(mut f: impl FnMut(), reps: usize) -> f64 {
    f();
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[reps / 2]
}

fn main() {
    for (name, cfg) in [
        ("default (BO-tuned)", PriorConfig::default()),
        ("NN only", PriorConfig::nn_only()),
    ] {
        let mut seed = 0;
        let all = median_seconds(
            || {
                seed += 1;
                std::hint::black_box(sample_batch(&cfg, Target::NextState, seed, &[0], 8));
            },
            21,
        );
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let one = pool.install(|| {
            median_seconds(
                || {
                    seed += 1;
                    std::hint::black_box(sample_batch(&cfg, Target::NextState, seed, &[0], 8));
                },
                11,
            )
        });
        let per = one / (8.0 * cfg.seq_len as f64) * 1e6;
        println!(
            "prior {name:<20} batch 8 x {}: {:.2} ms on {} threads ({:.0}x the reference's 3.06 s), {:.2} ms on 1 thread ({per:.2} us a transition, {:.0}x)",
            cfg.seq_len,
            all * 1e3,
            rayon::current_num_threads(),
            REFERENCE_SECONDS / all,
            one * 1e3,
            REFERENCE_SECONDS / one
        );
    }
}
