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
//!
//! ```
//! use oswm_infer::{
//!     ActionSpace, Context, Model, Predictions, Queries, Simulator, SimulatorOptions,
//!     Transitions, Workspace,
//! };
//! # fn main() -> Result<(), oswm_infer::Error> {
//! // The repository's tiny fixture model (random weights; any model file loads the same).
//! let bytes = include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/tiny.safetensors"));
//! let model = Model::from_safetensors(bytes)?;
//!
//! // 100 transitions of a damped two-dimensional system with one continuous action.
//! let mut context = Transitions::new(2, ActionSpace::Continuous { dims: 1 })?;
//! let mut s = [1.0f32, 0.0];
//! for t in 0..100 {
//!     let a = [((t * 7) % 11) as f32 / 5.0 - 1.0];
//!     let next = [s[0] + 0.1 * s[1], 0.9 * s[1] - 0.1 * s[0] + 0.1 * a[0]];
//!     context.push(&s, &a, &next, -next[0].abs(), t == 0)?;
//!     s = next;
//! }
//!
//! // Encode once; then every query pays only for its own rows.
//! let ctx = Context::encode(&model, &context)?;
//! let (states, actions) = ([0.5f32, 0.1, -0.3, 0.2], [0.0f32, 1.0]);
//! let (mut next, mut rewards) = ([0.0f32; 4], [0.0f32; 2]);
//! let mut workspace = Workspace::new();
//! let queries = Queries::new(&states, &actions);
//! workspace.predict(&model, &ctx, queries, Predictions::new(&mut next, &mut rewards))?;
//! assert!(next.iter().chain(&rewards).all(|v| v.is_finite()));
//!
//! // The learned simulator, with a known termination rule.
//! let done = |s: &[f32], _steps: usize| s[0].abs() > 10.0;
//! let options = SimulatorOptions { max_steps: 50, round_states: false };
//! let mut sim = Simulator::new(&model, &ctx, done, options)?;
//! sim.reset(&[0.5, 0.1])?;
//! let step = sim.step(&[0.0])?;
//! assert!(step.reward.is_finite() && !step.truncated);
//!
//! // A snapshot: the encoded context saved and loaded, predicting the same bits.
//! let snapshot = ctx.to_snapshot();
//! let loaded = Context::from_snapshot(&model, &snapshot)?;
//! let (mut again, mut again_r) = ([0.0f32; 4], [0.0f32; 2]);
//! workspace.predict(&model, &loaded, queries, Predictions::new(&mut again, &mut again_r))?;
//! assert_eq!((next, rewards), (again, again_r));
//! # Ok(())
//! # }
//! ```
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
pub use query::{predict_naive, Predictions, Queries, Workspace};
pub use simulator::{NeverTerminates, Simulator, SimulatorOptions, Step, Termination};
