//! Looking at the prior from outside the trainer: one training batch written as
//! safetensors (`oswm prior sample`), and histograms of the raw state dimensions and
//! rewards of sampled datasets (`oswm prior histograms`).

use crate::{Error, Result};
use oswm_files::safetensors_bytes;
use oswm_infer::Target;
use oswm_plot as plot;
use oswm_rng::Rng;
use oswm_train::prior::{sample_batch, sample_dataset, PriorConfig};
use safetensors::Dtype;
use std::path::Path;

/// Reads a prior configuration (TOML); the BO-tuned default when `path` is `None`.
pub fn config(path: Option<&Path>) -> Result<PriorConfig> {
    match path {
        None => Ok(PriorConfig::default()),
        Some(p) => {
            let text = String::from_utf8(crate::files::read(p)?)
                .map_err(|_| Error::Malformed(format!("{}: not UTF-8", p.display())))?;
            PriorConfig::from_toml(&text)
                .map_err(|e| Error::Malformed(format!("{}: {e}", p.display())))
        }
    }
}

/// Writes `batch` sequences of the prior (normalised, time-shuffled `x` and `y`, both
/// [batch, seq_len, features] f32) to `out`, atomically; returns (sequences, sequence
/// length).
pub fn write_sample(
    cfg: &PriorConfig,
    (target, seed, batch): (Target, u64, usize),
    out: &Path,
) -> Result<(usize, usize)> {
    if batch == 0 {
        return Err(Error::invalid("--batch must be positive"));
    }
    crate::allocation::check(&crate::allocation::Job::PriorSample { prior: cfg, batch })?;
    let b = sample_batch(cfg, target, seed, &[], batch);
    let shape = vec![b.size, b.seq_len, b.features];
    let bytes = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let tensors = vec![
        ("x".to_string(), Dtype::F32, shape.clone(), bytes(&b.x)),
        ("y".to_string(), Dtype::F32, shape, bytes(&b.y)),
    ];
    let prior_config = toml::to_string(cfg)
        .map_err(|e| Error::invalid(format!("the prior configuration: {e}")))?;
    let meta = vec![
        ("oswm.prior_config".to_string(), prior_config),
        ("oswm.seed".to_string(), seed.to_string()),
        ("oswm.target".to_string(), target.name().to_string()),
    ];
    crate::files::write_atomic(out, &safetensors_bytes(&tensors, &meta))?;
    Ok((b.size, b.seq_len))
}

/// Draws one PNG histogram per raw state dimension and one of the rewards for each of
/// `datasets` datasets (seeds `seed`, `seed` + stream 1, ...) into `out`; returns how many.
pub fn histograms(cfg: &PriorConfig, seed: u64, datasets: usize, out: &Path) -> Result<usize> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let f = cfg.max_state_dims + cfg.max_action_dims;
    let mut written = 0;
    let mut draw = |labels: &plot::Labels, values: &[f32], color, path: &Path| {
        plot::histogram(labels, values, (40, color), path).map_err(|e| Error::io(path, e))?;
        written += 1;
        Ok::<(), Error>(())
    };
    for i in 0..datasets {
        let mut rng = Rng::new(seed, &[i as u64]);
        let d = sample_dataset(cfg, &mut rng);
        for (dim, &slot) in d.state_slots.iter().enumerate() {
            let values: Vec<f32> = (0..cfg.seq_len).map(|t| d.x[t * f + slot]).collect();
            let kind = if dim < d.momentum_dims {
                "momentum"
            } else {
                "nn"
            };
            let title = format!("Prior dataset {i}: state dim {dim} ({kind})");
            let labels = plot::Labels {
                title: &title,
                x: "raw value of the state dimension",
                y: "transitions",
            };
            let color = plot::PALETTE[dim % plot::PALETTE.len()];
            draw(
                &labels,
                &values,
                color,
                &out.join(format!("dataset{i}_state{dim}_{kind}.png")),
            )?;
        }
        let rewards: Vec<f32> = (0..cfg.seq_len).map(|t| d.y[t * f + f - 1]).collect();
        let title = format!("Prior dataset {i}: rewards");
        let labels = plot::Labels {
            title: &title,
            x: "raw reward",
            y: "transitions",
        };
        draw(
            &labels,
            &rewards,
            plot::PALETTE[5],
            &out.join(format!("dataset{i}_reward.png")),
        )?;
    }
    Ok(written)
}
