//! `oswm-train`: the synthetic prior, the hand-written PFN trainer, and the exporter to
//! the format of `oswm-infer`.

pub mod error;
pub mod export;
pub mod finetune;
pub mod network;
pub mod optim;
pub mod params;
pub mod prior;
pub mod reference;
pub mod simd;
pub mod train;
pub mod weights;
