//! The `oswm` package: the command line and what it needs beyond the two engine crates.

pub mod baselines;
pub mod bench;
pub mod commands;
pub mod csv;
pub mod ensemble_env;
pub mod experiments;
pub mod expert;
pub mod finetune;
pub mod memory;
pub mod output;
pub mod protocol;
pub mod world_model;
