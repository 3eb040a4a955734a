//! bf16 products against f32 at equal steps: trains `configs/bf16-check.toml` once with
//! f32 matrix products and once with the fastest bf16 path of this CPU (same seed, same
//! batches, same eval positions), and compares the validation losses (always computed in
//! f32) at every evaluation. The check holds when the bf16 run's last validation loss is
//! within 3 % of the f32 run's.
//!
//! `cargo run --release -p oswm-train --example bf16_check [-- --steps N --out DIR]`
//! writes `DIR/loss.csv`, `DIR/loss.png` and `DIR/summary.txt` (default `results/bf16`)
//! and exits 1 if the check fails, 2 on a CPU without bf16 hardware. `--plot-only` draws
//! `loss.png` again from `DIR/loss.csv` without training.

use oswm_matmul::MatmulPath;
use oswm_plot::{line_chart, Labels, Series, PALETTE};
use oswm_train::train::{
    retain_freed_memory, Gradients, HistoryRow, Precision, TrainConfig, Trainer,
};
use std::path::PathBuf;
use std::time::Instant;

const TOLERANCE: f64 = 0.03;

fn main() {
    if let Err(e) = run() {
        eprintln!("bf16_check: {e}");
        std::process::exit(1);
    }
}

/// The validation losses of one run and its seconds per step.
fn train(config: &TrainConfig, precision: Precision) -> Result<(Vec<HistoryRow>, f64), String> {
    let mut config = config.clone();
    config.matmul = precision;
    let mut t = Trainer::new(config).map_err(|e| e.to_string())?;
    eprintln!(
        "training {} steps on {}",
        t.config.steps,
        t.net.matmul.describe()
    );
    let mut grad = Gradients::default();
    let started = Instant::now();
    while t.step < t.config.steps {
        let row = t.train_step(&mut grad).map_err(|e| e.to_string())?;
        if let Some(v) = row.val_loss {
            eprintln!("  step {:>5}  validation {v:.5}", row.step);
        }
    }
    Ok((
        t.history,
        started.elapsed().as_secs_f64() / t.config.steps as f64,
    ))
}

/// `DIR/loss.png`: both validation curves.
fn plot(out: &std::path::Path, v32: &[(f64, f64)], v16: &[(f64, f64)]) -> Result<(), String> {
    let png = out.join("loss.png");
    line_chart(
        &Labels {
            title: "bf16 vs f32 products: validation loss",
            x: "training step",
            y: "validation MSE, normalised (log)",
        },
        &[
            Series {
                name: "f32 products (gemm)",
                points: v32,
                color: PALETTE[0],
            },
            Series {
                name: "bf16 products (lies on the f32 curve)",
                points: v16,
                color: PALETTE[1],
            },
        ],
        true,
        &png,
    )
    .map_err(|e| format!("{}: {e}", png.display()))
}

fn run() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut out = root.join("results/bf16");
    let mut steps = None;
    let mut plot_only = false;
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or_else(|| format!("{a} needs a value"));
        match a.as_str() {
            "--out" => out = PathBuf::from(value()?),
            "--steps" => {
                steps = Some(
                    value()?
                        .parse::<u64>()
                        .map_err(|e| format!("--steps: {e}"))?,
                )
            }
            "--plot-only" => plot_only = true,
            "--bench" => {}
            _ => {
                return Err(format!(
                    "unknown argument `{a}` (--steps N, --out DIR, --plot-only)"
                ))
            }
        }
    }
    if plot_only {
        let csv_path = out.join("loss.csv");
        let text = std::fs::read_to_string(&csv_path)
            .map_err(|e| format!("{}: {e}", csv_path.display()))?;
        let (mut v32, mut v16) = (Vec::new(), Vec::new());
        for line in text.lines().skip(1) {
            let f: Vec<f64> = line
                .split(',')
                .map(|v| v.parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|e| format!("{}: {e}", csv_path.display()))?;
            if f.len() != 4 {
                return Err(format!(
                    "{}: `{line}` is not step,f32,bf16,ratio",
                    csv_path.display()
                ));
            }
            v32.push((f[0], f[1]));
            v16.push((f[0], f[2]));
        }
        return plot(&out, &v32, &v16);
    }
    let Some(bf16) = MatmulPath::fastest_bf16() else {
        eprintln!("bf16_check: this CPU has neither AMX-BF16 nor AVX512-BF16; nothing to compare");
        std::process::exit(2);
    };
    let path = root.join("configs/bf16-check.toml");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut config = TrainConfig::from_toml(&text).map_err(|e| e.to_string())?;
    if let Some(s) = steps {
        if s == 0 {
            return Err("--steps must be positive".into());
        }
        config.steps = s;
        config.eval_every = config.eval_every.min(s);
    }
    retain_freed_memory();
    let (h32, s32) = train(&config, Precision::F32)?;
    let (h16, s16) = train(&config, Precision::Bf16)?;
    let val = |h: &[HistoryRow]| -> Vec<(f64, f64)> {
        h.iter()
            .filter_map(|r| r.val_loss.map(|v| (r.step as f64, v)))
            .collect()
    };
    let (v32, v16) = (val(&h32), val(&h16));
    std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    let mut csv = String::from("step,val_loss_f32,val_loss_bf16,ratio\n");
    for (a, b) in v32.iter().zip(&v16) {
        csv.push_str(&format!(
            "{},{:.6e},{:.6e},{:.5}\n",
            a.0,
            a.1,
            b.1,
            b.1 / a.1
        ));
    }
    let csv_path = out.join("loss.csv");
    oswm_files::write_atomic(&csv_path, csv.as_bytes())
        .map_err(|e| format!("{}: {e}", csv_path.display()))?;
    plot(&out, &v32, &v16)?;
    let (l32, l16) = (v32.last().unwrap().1, v16.last().unwrap().1);
    let ratio = l16 / l32;
    let pass = ratio <= 1.0 + TOLERANCE;
    let summary = format!(
        "{} ({} threads), {} steps of configs/bf16-check.toml\n\
         f32:  validation loss {l32:.5}, {s32:.3} s a step\n\
         {}: validation loss {l16:.5}, {s16:.3} s a step ({:.2}x faster)\n\
         bf16 / f32 = {ratio:.4}: {} (bf16 within {:.0} %)\n",
        oswm_matmul::cpu_name(),
        rayon::current_num_threads(),
        config.steps,
        bf16.describe(),
        s32 / s16,
        if pass { "pass" } else { "FAIL" },
        TOLERANCE * 100.0
    );
    print!("{summary}");
    let sum_path = out.join("summary.txt");
    oswm_files::write_atomic(&sum_path, summary.as_bytes())
        .map_err(|e| format!("{}: {e}", sum_path.display()))?;
    if !pass {
        std::process::exit(1);
    }
    Ok(())
}
