//! `oswm-train`: the synthetic prior, the hand-written PFN trainer, and the exporter to
//! the format of `oswm-infer`.

pub mod export;
pub mod matmul;
pub mod network;
pub mod params;
pub mod rng;
