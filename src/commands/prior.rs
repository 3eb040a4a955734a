//! `oswm prior sample` and `oswm prior histograms`.

use oswm_files::{safetensors_bytes, write_atomic};
use oswm_infer::Target;
use oswm_plot as plot;
use oswm_rng::Rng;
use oswm_train::prior::{sample_batch, sample_dataset, PriorConfig};
use safetensors::Dtype;
use std::path::{Path, PathBuf};

#[derive(Debug, clap::Subcommand)]
pub enum PriorCommand {
    /// Write one training batch (normalised, time-shuffled x and y) as safetensors.
    Sample {
        /// Prior configuration (TOML); the BO-tuned default if absent.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Seed of the batch.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Sequences in the batch.
        #[arg(long, default_value_t = 8)]
        batch: usize,
        /// What the state slots of `y` hold: `next_state` or `delta` (`s' - s`).
        #[arg(long, default_value = "next_state")]
        target: String,
        /// Output file.
        #[arg(long)]
        out: PathBuf,
    },
    /// Draw PNG histograms of the raw state dimensions and rewards of sampled datasets.
    Histograms {
        /// Prior configuration (TOML); the BO-tuned default if absent.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Seed of the first dataset.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Datasets to draw.
        #[arg(long, default_value_t = 4)]
        datasets: usize,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
}

fn config(path: Option<&Path>) -> Result<PriorConfig, String> {
    match path {
        None => Ok(PriorConfig::default()),
        Some(p) => {
            let text = String::from_utf8(super::read(p)?)
                .map_err(|_| format!("{}: not UTF-8", p.display()))?;
            PriorConfig::from_toml(&text).map_err(|e| format!("{}: {e}", p.display()))
        }
    }
}

pub fn run(cmd: PriorCommand) -> Result<(), String> {
    match cmd {
        PriorCommand::Sample {
            config: c,
            seed,
            batch,
            target,
            out,
        } => {
            let cfg = config(c.as_deref())?;
            if batch == 0 {
                return Err("--batch must be positive".into());
            }
            let target = Target::from_name(&target).ok_or_else(|| {
                format!("--target: unknown target `{target}` (next_state or delta)")
            })?;
            let b = sample_batch(&cfg, target, seed, &[], batch);
            let shape = vec![b.size, b.seq_len, b.features];
            let bytes = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
            let tensors = vec![
                ("x".to_string(), Dtype::F32, shape.clone(), bytes(&b.x)),
                ("y".to_string(), Dtype::F32, shape, bytes(&b.y)),
            ];
            let meta = vec![
                (
                    "oswm.prior_config".to_string(),
                    toml::to_string(&cfg).map_err(|e| e.to_string())?,
                ),
                ("oswm.seed".to_string(), seed.to_string()),
                ("oswm.target".to_string(), target.name().to_string()),
            ];
            write_atomic(&out, &safetensors_bytes(&tensors, &meta))
                .map_err(|e| format!("{}: {e}", out.display()))?;
            crate::outln!(
                "wrote {} sequences of {} transitions to {}",
                b.size,
                b.seq_len,
                out.display()
            )?;
            Ok(())
        }
        PriorCommand::Histograms {
            config: c,
            seed,
            datasets,
            out,
        } => {
            let cfg = config(c.as_deref())?;
            std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
            let f = cfg.max_state_dims + cfg.max_action_dims;
            let mut written = 0;
            for i in 0..datasets {
                let mut rng = Rng::new(seed, &[i as u64]);
                let d = sample_dataset(&cfg, &mut rng);
                for (dim, &slot) in d.state_slots.iter().enumerate() {
                    let values: Vec<f32> = (0..cfg.seq_len).map(|t| d.x[t * f + slot]).collect();
                    let kind = if dim < 2 * d.momentum_pairs {
                        "momentum"
                    } else {
                        "nn"
                    };
                    let path = out.join(format!("dataset{i}_state{dim}_{kind}.png"));
                    let title = format!("Prior dataset {i}: state dim {dim} ({kind})");
                    let labels = plot::Labels {
                        title: &title,
                        x: "raw value of the state dimension",
                        y: "transitions",
                    };
                    let color = plot::PALETTE[dim % plot::PALETTE.len()];
                    plot::histogram(&labels, &values, (40, color), &path)
                        .map_err(|e| format!("{}: {e}", path.display()))?;
                    written += 1;
                }
                let rewards: Vec<f32> = (0..cfg.seq_len).map(|t| d.y[t * f + f - 1]).collect();
                let path = out.join(format!("dataset{i}_reward.png"));
                let title = format!("Prior dataset {i}: rewards");
                let labels = plot::Labels {
                    title: &title,
                    x: "raw reward",
                    y: "transitions",
                };
                plot::histogram(&labels, &rewards, (40, plot::PALETTE[5]), &path)
                    .map_err(|e| format!("{}: {e}", path.display()))?;
                written += 1;
            }
            crate::outln!("wrote {written} histograms to {}", out.display())?;
            Ok(())
        }
    }
}
