//! `oswm prior sample` and `oswm prior histograms`.

use super::args::TargetArg;
use crate::error::Result;
use oswm_infer::Target;
use oswm_lab::prior;
use std::path::PathBuf;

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
        /// What the state slots of `y` hold.
        #[arg(long, value_enum, default_value_t = TargetArg::NextState)]
        target: TargetArg,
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

pub fn run(cmd: PriorCommand) -> Result<()> {
    match cmd {
        PriorCommand::Sample {
            config,
            seed,
            batch,
            target,
            out,
        } => {
            let cfg = prior::config(config.as_deref())?;
            let target: Target = target.into();
            let (size, seq_len) = prior::write_sample(&cfg, (target, seed, batch), &out)?;
            crate::outln!(
                "wrote {size} sequences of {seq_len} transitions to {}",
                out.display()
            )
        }
        PriorCommand::Histograms {
            config,
            seed,
            datasets,
            out,
        } => {
            let cfg = prior::config(config.as_deref())?;
            let written = prior::histograms(&cfg, seed, datasets, &out)?;
            crate::outln!("wrote {written} histograms to {}", out.display())
        }
    }
}
