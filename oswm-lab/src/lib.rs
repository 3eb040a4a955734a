//! The paper's loop over the engine, as a library: OSWM as an environment and the context
//! strategies ([`world_model`]), the per-environment protocol table ([`protocol`]), PPO
//! inside a world model ([`solve`]) and model-predictive control with it ([`plan`]), the
//! experts, the world models a practitioner would fit instead ([`baselines`]), and the
//! experiments. The `oswm` command line parses arguments, calls in here and prints.

pub mod allocation;
pub mod baselines;
pub mod bench;
pub mod csv;
pub mod ensemble_env;
pub mod error;
pub mod experiments;
pub mod expert;
pub mod files;
pub mod memory;
pub mod model_file;
pub mod plan;
pub mod prior;
pub mod progress;
pub mod protocol;
pub mod solve;
pub mod true_dynamics;
pub mod world_model;

pub use error::{Error, Result};
