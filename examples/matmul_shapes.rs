//! Profiling aid: the engine's product alone on the shapes of a paper-size and of a
//! default-model step at 64 query rows (weights hot in cache, unlike in the step), f32 and f16, each rate beside
//! gemm's 1024^3 peak as `oswm bench` measures it.
//! `cargo run --release --example matmul_shapes`
use oswm_infer::matmul::{matmul, Out, Packed, Rows};
use oswm_lab::bench::{beside_peak, PeakProbe};

/// Query rows (a planner's batch).
const ROWS: usize = 64;

fn main() {
    // (inner dimension, columns, what the step uses the product for)
    let shapes = [
        (512, 512, "q / out projection"),
        (512, 1024, "linear1"),
        (1024, 512, "linear2"),
        (128, 1000, "q k^T (a head)"),
        (1000, 128, "scores v (a head)"),
        (256, 256, "default q / out"),
        (256, 512, "default linear1"),
        (512, 256, "default linear2"),
        (64, 1000, "default q k^T"),
        (1000, 64, "default scores v"),
    ];
    let mut probe = PeakProbe::new();
    for f16 in [false, true] {
        for (k, n, name) in shapes {
            let w: Vec<f32> = (0..k * n).map(|i| ((i % 17) as f32 - 8.0) * 0.01).collect();
            let p = Packed::new(k, n, &w, f16);
            let x: Vec<f32> = (0..ROWS * k)
                .map(|i| ((i % 11) as f32 - 5.0) * 0.1)
                .collect();
            let mut y = vec![0.0f32; ROWS * n];
            // Twenty products a round, so that one round lasts about as long as the probe's.
            let reps = 20;
            let flops = (2 * ROWS * k * n * reps) as f64;
            let (rate, share) = beside_peak(&mut probe, 7, flops, || {
                for _ in 0..reps {
                    matmul(
                        Rows::new(&x, k, ROWS),
                        p.view(),
                        None,
                        Out::write(&mut y, n),
                    );
                }
            });
            println!(
                "{} {name:>18}  k {k:>5}  n {n:>5}: {:>5.1} GFLOP/s = {:>3.0} % of the peak beside it",
                if f16 { "f16" } else { "f32" },
                rate / 1e9,
                100.0 * share
            );
        }
    }
}
