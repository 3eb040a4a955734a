//! What a job will allocate, estimated from its configuration and flags before anything
//! is allocated, and the check every command makes against this machine's memory: a size
//! that cannot fit is a one-line error naming the size and the estimate, never an abort
//! ("memory allocation of ... failed") halfway through.
//!
//! The figures are upper-bound estimates from the same sizes the code allocates with:
//! the engine's [`oswm_infer::budget`] for a model and its contexts, the trainer's
//! [`TrainConfig::memory_estimate`], and the prior batch's `[batch, seq_len, features]`
//! inputs and targets.

use crate::{Error, Result};
use oswm_infer::budget::budget;
use oswm_infer::config::ModelConfig;
use oswm_infer::plan::PlanConfig;
use oswm_infer::WeightDtype;
use oswm_train::prior::PriorConfig;
use oswm_train::train::{gib, TrainConfig};

/// A job whose allocations depend on its configuration or flags.
#[derive(Debug, Clone, Copy)]
pub enum Job<'a> {
    /// A training run of this configuration.
    Train(&'a TrainConfig),
    /// One prior batch of `batch` sequences (`oswm prior sample`), with its file.
    PriorSample {
        /// The prior.
        prior: &'a PriorConfig,
        /// Sequences.
        batch: usize,
    },
    /// Encoding a context of `rows` transitions with a model (`oswm bench
    /// --encode-sizes`, `predict`), and stepping it with batches of `batch`.
    Encode {
        /// The model's configuration.
        model: &'a ModelConfig,
        /// Its weights' storage type.
        dtype: WeightDtype,
        /// Context transitions.
        rows: usize,
        /// Query batch.
        batch: usize,
    },
    /// Fine-tuning a model on a context of `rows` transitions: its parameters with their
    /// gradients and Adam moments, and the activations of one forward over all the rows
    /// kept for the backward pass.
    Finetune {
        /// The model's configuration.
        model: &'a ModelConfig,
        /// Context transitions.
        rows: usize,
    },
    /// Planning in a model: an encoded context of `rows` transitions, a query workspace
    /// for the population and the planner's samples.
    Plan {
        /// The model's configuration.
        model: &'a ModelConfig,
        /// Its weights' storage type.
        dtype: WeightDtype,
        /// Context transitions.
        rows: usize,
        /// The planner.
        plan: &'a PlanConfig,
    },
}

/// An estimate: its total and what makes it up.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Estimate {
    /// Bytes in all.
    pub bytes: u64,
    /// The parts, in words, with their sizes.
    pub parts: String,
}

/// What `job` will allocate at its peak, estimated before anything is.
pub fn estimate(job: &Job) -> Result<Estimate> {
    Ok(match *job {
        Job::Train(config) => {
            let m = config.memory_estimate()?;
            Estimate {
                bytes: m.total(),
                parts: m.parts(),
            }
        }
        Job::PriorSample { prior, batch } => {
            let features = (prior.max_state_dims + prior.max_action_dims) as u64;
            // x and y in f32, then their bytes again in the file being assembled.
            let floats = (batch as u64)
                .saturating_mul(prior.seq_len as u64)
                .saturating_mul(2 * features);
            let bytes = floats.saturating_mul(4 * 2);
            Estimate {
                bytes,
                parts: format!("{batch} sequences of {} transitions", prior.seq_len),
            }
        }
        Job::Encode {
            model,
            dtype,
            rows,
            batch,
        } => {
            let b = budget(model, dtype, rows, batch);
            Estimate {
                bytes: b.encoding_peak() as u64,
                parts: format!("a context of {rows} transitions and its encoding"),
            }
        }
        Job::Finetune { model, rows } => {
            let n = rows as u64;
            let params = (model.parameter_count() as u64).saturating_mul(16);
            let per_layer = (model.nhead as u64)
                .saturating_mul(n.saturating_mul(n))
                .saturating_add(12 * n * (model.emsize + model.nhid) as u64);
            let activations = per_layer.saturating_mul(4 * model.nlayers as u64);
            Estimate {
                bytes: params.saturating_add(activations),
                parts: format!("fine-tuning on a context of {rows} transitions"),
            }
        }
        Job::Plan {
            model,
            dtype,
            rows,
            plan,
        } => {
            let b = budget(model, dtype, rows, plan.population);
            let d = (model.max_state_dims + model.max_action_dims) as u64;
            // The planner's samples, elites, states and actions: a few
            // `[population, horizon, dims]` arrays.
            let planner = 4 * 4 * (plan.population as u64) * (plan.horizon as u64 + 2) * d;
            Estimate {
                bytes: (b.encoding_peak() as u64).saturating_add(planner),
                parts: format!(
                    "a context of {rows} transitions, queries of {} rows, the planner's samples",
                    plan.population
                ),
            }
        }
    })
}

/// This machine's memory in bytes (`MemTotal` of `/proc/meminfo`), or None where it
/// cannot be read.
pub fn machine_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Refuses `job` when its estimate exceeds this machine's memory, naming both.
pub fn check(job: &Job) -> Result<()> {
    check_within(job, machine_memory().unwrap_or(u64::MAX))
}

/// Refuses `job` when its estimate exceeds `limit` bytes.
pub fn check_within(job: &Job, limit: u64) -> Result<()> {
    let e = estimate(job)?;
    if e.bytes > limit {
        return Err(Error::invalid(format!(
            "{} would need about {}, more than this machine's {}",
            e.parts,
            gib(e.bytes),
            gib(limit)
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_prior_batch_of_a_trillion_sequences_is_refused_and_eight_fit() {
        let prior = PriorConfig::default();
        let huge = Job::PriorSample {
            prior: &prior,
            batch: 1_000_000_000_000,
        };
        let err = check_within(&huge, 24 << 30).unwrap_err().to_string();
        assert!(
            err.starts_with("1000000000000 sequences of 1001 transitions would need about"),
            "{err}"
        );
        assert!(err.ends_with("more than this machine's 24.00 GiB"), "{err}");
        let eight = Job::PriorSample {
            prior: &prior,
            batch: 8,
        };
        // 8 x 1001 x 28 floats, twice: about 1.8 MB.
        let e = estimate(&eight).unwrap();
        assert_eq!(e.bytes, 8 * 1001 * 28 * 4 * 2);
        check_within(&eight, 24 << 30).unwrap();
    }

    #[test]
    fn fine_tuning_on_a_million_rows_is_refused_and_on_a_thousand_fits() {
        let model = ModelConfig::paper();
        let at = |rows| Job::Finetune {
            model: &model,
            rows,
        };
        check_within(&at(1000), 24 << 30).unwrap();
        let err = check_within(&at(1_000_000), 24 << 30)
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("fine-tuning on a context of 1000000 transitions would need about"),
            "{err}"
        );
    }

    #[test]
    fn a_plan_grows_with_its_population_and_context() {
        let model = ModelConfig::paper();
        let small = PlanConfig::default();
        let big = PlanConfig {
            population: 100_000,
            ..PlanConfig::default()
        };
        let at = |rows, plan| {
            estimate(&Job::Plan {
                model: &model,
                dtype: WeightDtype::F32,
                rows,
                plan,
            })
            .unwrap()
            .bytes
        };
        assert!(at(1000, &big) > at(1000, &small));
        assert!(at(100_000, &small) > at(1000, &small));
        assert!(check_within(
            &Job::Plan {
                model: &model,
                dtype: WeightDtype::F32,
                rows: 1000,
                plan: &small
            },
            24 << 30
        )
        .is_ok());
    }
}
