//! `oswm finetune`: a model fine-tuned on a context CSV, written as a model file.

use super::args::{finetune_options, ContextCsv, FinetuneFlags, TrainableArg};
use super::load::{load_model_file, read_context};
use crate::error::Result;
use std::path::PathBuf;

/// `oswm finetune`'s arguments.
#[derive(Debug, clap::Args)]
pub struct FinetuneArgs {
    /// Model file to start from.
    #[arg(long)]
    model: PathBuf,
    #[command(flatten)]
    context: ContextCsv,
    /// The fine-tuned model file to write.
    #[arg(long)]
    out: PathBuf,
    /// At most this many AdamW steps.
    #[arg(long, default_value_t = 300)]
    steps: u64,
    /// Wall-clock budget in seconds.
    #[arg(long, default_value_t = 15.0)]
    seconds: f64,
    /// Learning rate.
    #[arg(long, default_value_t = 1e-4)]
    lr: f64,
    /// Strength of the pull towards the pretrained weights (0: none; inf keeps them).
    #[arg(long, default_value_t = 0.0)]
    l2: f64,
    /// Which tensors train.
    #[arg(long, value_enum, default_value_t = TrainableArg::All)]
    trainable: TrainableArg,
    /// Seed of the splits.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// Fine-tunes and writes the model.
pub fn run(args: FinetuneArgs) -> Result<()> {
    super::refuse_overwriting_inputs(&args.out, &[&args.model, &args.context.context])?;
    let flags = FinetuneFlags {
        steps: args.steps,
        seconds: args.seconds,
        lr: args.lr,
        l2: args.l2,
        trainable: args.trainable,
    };
    let opts = finetune_options(flags, args.seed)?;
    let file = load_model_file(&args.model)?;
    let tr = read_context(&args.context.context, args.context.discrete)?;
    oswm_lab::allocation::check(&oswm_lab::allocation::Job::Finetune {
        model: &file.model.config,
        rows: tr.len(),
    })?;
    let (bytes, _) = file.finetuned_bytes(&tr, &opts, "")?;
    oswm_lab::files::write_atomic(&args.out, &bytes)?;
    crate::outln!("wrote {}", args.out.display())?;
    Ok(())
}
