//! `oswm-infer`: run a frozen One-Shot World Model (OSWM) without std.
//!
//! A model ([`Model::from_safetensors`]) and a set of real transitions ([`Transitions`])
//! make a [`Context`]: the normalisation statistics and every layer's keys and values,
//! computed once. Queries ([`Workspace::predict`]) and the [`Simulator`] then pay only
//! for their own tokens, and allocate nothing after their first call.
//!
//! With a closed-form baseline ([`BaselineMode`], OSWM-R), encoding first fits a ridge
//! regression of the targets on the context's standardised inputs; the transformer reads
//! what that fit leaves, and every query adds the fit back ([`baseline`]).
//!
//! A context survives save and load as a snapshot ([`Context::to_snapshot`],
//! [`Context::from_snapshot`]), so a device steps without encoding; [`budget()`] gives the
//! heap bytes of a model, a context and a workspace from the configuration alone.
//!
//! The weight format is defined in [`config`]; the architecture is docs/design.md §3 of the project.
#![no_std]
#![deny(unsafe_code)]
#![deny(unsafe_op_in_unsafe_fn)]

extern crate alloc;

pub mod baseline;
pub mod budget;
pub mod config;
pub mod context;
#[allow(unsafe_code)]
pub mod cpu;
pub mod ensemble;
pub mod error;
pub mod format;
#[allow(unsafe_code)]
pub mod kernels;
pub mod kv_cache;
#[allow(unsafe_code)]
pub mod matmul;
pub mod model;
pub mod normalisation;
pub mod plan;
pub mod query;
pub mod simulator;
pub mod snapshot;

/// The README's Rust quick start, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../../README.md")]
pub struct ReadmeQuickStart;

pub use baseline::{Baseline, BaselineMode, Basis};
pub use budget::{budget, MemoryBudget};
pub use config::{Activation, BranchConfig, ModelConfig, Target, FORMAT_VERSION};
pub use context::{ActionSpace, BasisScores, Context, FoldScore, Transitions};
pub use ensemble::{ContextEnsemble, EnsemblePrediction, EnsembleWorkspace, Resample};
pub use error::Error;
pub use matmul::WeightDtype;
pub use model::Model;
pub use normalisation::FeatureStats;
pub use query::{predict_naive, Workspace};
pub use simulator::{NeverTerminates, Simulator, SimulatorOptions, Step, Termination};
