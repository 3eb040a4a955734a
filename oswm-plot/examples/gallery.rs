//! Draws one chart of each kind into a folder, to look at:
//! `cargo run -p oswm-plot --example gallery -- OUT_DIR`.

use oswm_plot::{heatmaps, histogram, line_chart, Labels, Series, PALETTE};
use std::path::PathBuf;

fn main() -> std::io::Result<()> {
    let out = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "gallery".into()));
    std::fs::create_dir_all(&out)?;
    let a: Vec<(f64, f64)> = (1..200)
        .map(|i| (i as f64 * 50.0, 1.0 / (i as f64).sqrt()))
        .collect();
    let b: Vec<(f64, f64)> = (1..200)
        .map(|i| (i as f64 * 50.0, 0.6 / (i as f64).powf(0.4)))
        .collect();
    let labels = Labels {
        title: "Training loss (prior batches)",
        x: "training step",
        y: "loss (normalised MSE)",
    };
    let series = [
        Series {
            name: "training",
            points: &a,
            color: PALETTE[0],
        },
        Series {
            name: "validation",
            points: &b,
            color: PALETTE[1],
        },
    ];
    line_chart(&labels, &series, true, &out.join("line_log.png"))?;
    line_chart(&labels, &series, false, &out.join("line.png"))?;
    let values: Vec<f32> = (0..2000)
        .map(|i| ((i as f32 * 0.37).sin() * 3.0).powi(3))
        .collect();
    let h = Labels {
        title: "Prior dataset 0: state dim 1 (nn)",
        x: "raw value of the state dimension",
        y: "transitions",
    };
    histogram(&h, &values, (40, PALETTE[2]), &out.join("histogram.png"))?;
    let grid = |s: f64| {
        (0..8)
            .map(|r| {
                (0..8)
                    .map(|c| {
                        if r == 3 && c == 4 {
                            f64::NAN
                        } else {
                            s * (r as f64 - c as f64)
                        }
                    })
                    .collect()
            })
            .collect::<Vec<Vec<f64>>>()
    };
    let m = Labels {
        title: "GridWorld: reward by cell and action",
        x: "each map: x from 0 (left) to 7, y from 7 (top) to 0; grey: no reward computed",
        y: "reward of the step",
    };
    heatmaps(
        &m,
        &[("real, up", grid(1.0)), ("OSWM, up", grid(0.8))],
        &out.join("heatmaps.png"),
    )
}
