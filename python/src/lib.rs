//! `oswm._native`: the engine, the prior and the weight format behind the Python package
//! `oswm` (whose `oswm/*.py` check shapes and dtypes and hand out numpy arrays).
//!
//! Arrays cross the boundary as little-endian `float32` bytes, `[rows, cols]` row-major,
//! and come back as `bytearray`s that numpy wraps without a copy. That keeps the module on
//! the stable ABI with no numpy headers, so one abi3 wheel serves every CPython from 3.9
//! and every numpy. Every engine call runs with the GIL released. Errors are Python
//! exceptions: `ValueError` with the engine's message, `OSError` from file reads.

use oswm_infer::config::ModelConfig;
use oswm_infer::{
    ActionSpace, BaselineMode, BranchConfig, Context, ContextEnsemble, EnsemblePrediction,
    EnsembleWorkspace, Model, Resample, Target, Transitions, Workspace,
};
use oswm_infer::{Predictions, Queries};
use oswm_rng::Rng;
use oswm_train::export::{to_safetensors, ExportDtype};
use oswm_train::prior::{sample_batch, Batch, PriorConfig};
use oswm_train::train::{validation_eval_pos, TrainConfig, Trainer};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyByteArray, PyDict};
use std::collections::HashMap;
use std::fmt::Display;
use std::sync::Arc;

fn value_error(e: impl Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// `len` little-endian f32 values from `bytes`; `what` names the array in the error.
fn floats(what: &str, bytes: &[u8], len: usize) -> PyResult<Vec<f32>> {
    if Some(bytes.len()) != len.checked_mul(4) {
        return Err(value_error(format!(
            "{what}: expected {len} float32 values, got {} bytes",
            bytes.len()
        )));
    }
    Ok(bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

/// A `bytearray` holding `v` as little-endian f32.
fn bytearray<'py>(py: Python<'py>, v: &[f32]) -> PyResult<Bound<'py, PyByteArray>> {
    PyByteArray::new_with(py, 4 * v.len(), |buf| {
        for (out, x) in buf.chunks_exact_mut(4).zip(v) {
            out.copy_from_slice(&x.to_le_bytes());
        }
        Ok(())
    })
}

/// A loaded model (`oswm.Model` wraps it).
#[pyclass(name = "Model", module = "oswm._native", frozen)]
struct PyModel {
    model: Arc<Model>,
}

fn branch_dict<'py>(py: Python<'py>, b: &BranchConfig) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("width", b.width)?;
    d.set_item("depth", b.depth)?;
    d.set_item("activation", b.activation.name())?;
    d.set_item("bias", b.bias)?;
    d.set_item("residual", b.residual)?;
    Ok(d)
}

#[pymethods]
impl PyModel {
    /// Parses and validates a safetensors file's bytes (f32 or f16 weights).
    #[staticmethod]
    fn from_bytes(py: Python<'_>, data: &[u8]) -> PyResult<Self> {
        let model = py
            .detach(|| Model::from_safetensors(data))
            .map_err(value_error)?;
        Ok(PyModel {
            model: Arc::new(model),
        })
    }

    /// The configuration, as the file's metadata gives it.
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = &self.model.config;
        let d = PyDict::new(py);
        d.set_item("max_state_dims", c.max_state_dims)?;
        d.set_item("max_action_dims", c.max_action_dims)?;
        d.set_item("emsize", c.emsize)?;
        d.set_item("nhead", c.nhead)?;
        d.set_item("nlayers", c.nlayers)?;
        d.set_item("nhid", c.nhid)?;
        // The f32 as its shortest decimal, so 1e-5 reads back as 1e-05, not 9.99999974e-06.
        let eps: f64 = c
            .layer_norm_eps
            .to_string()
            .parse()
            .unwrap_or(c.layer_norm_eps as f64);
        d.set_item("layer_norm_eps", eps)?;
        d.set_item("encoder", branch_dict(py, &c.encoder)?)?;
        d.set_item("decoder", branch_dict(py, &c.decoder)?)?;
        d.set_item("target", c.target.name())?;
        d.set_item("baseline", c.baseline.name())?;
        Ok(d)
    }

    #[getter]
    fn parameter_count(&self) -> usize {
        self.model.config.parameter_count()
    }

    /// The 64-bit hash of the file that contexts remember their model by.
    #[getter]
    fn fingerprint(&self) -> u64 {
        self.model.fingerprint
    }

    /// `"float32"`, `"float16"` or `"int8"`: how the weight matrices are stored.
    #[getter]
    fn weight_dtype(&self) -> &'static str {
        match self.model.weight_dtype {
            oswm_infer::WeightDtype::F32 => "float32",
            oswm_infer::WeightDtype::F16 => "float16",
            oswm_infer::WeightDtype::Int8 => "int8",
        }
    }

    /// `"float16"` for models loaded from f16 or int8 files (their context cache is f16).
    #[getter]
    fn cache_dtype(&self) -> &'static str {
        if self.model.half_cache {
            "float16"
        } else {
            "float32"
        }
    }
}

/// Real transitions, filled by `extend` (`oswm.Context` builds one).
#[pyclass(name = "Transitions", module = "oswm._native")]
struct PyTransitions {
    inner: Transitions,
}

#[pymethods]
impl PyTransitions {
    /// `discrete`: the number of actions when the single action feature is an index.
    #[new]
    #[pyo3(signature = (state_dims, action_dims, discrete=None))]
    fn new(state_dims: usize, action_dims: usize, discrete: Option<usize>) -> PyResult<Self> {
        let space = match discrete {
            Some(0) => {
                return Err(value_error(
                    "discrete: the number of actions must be at least 1",
                ))
            }
            Some(n) if action_dims == 1 => ActionSpace::Discrete { n },
            Some(_) => {
                return Err(value_error(format!(
                    "discrete actions need exactly one action column, found {action_dims}"
                )))
            }
            None => ActionSpace::Continuous { dims: action_dims },
        };
        let inner = Transitions::new(state_dims, space).map_err(value_error)?;
        Ok(PyTransitions { inner })
    }

    /// Appends `n` rows: `states`/`next_states` `[n, d_s]`, `actions` `[n, d_a]`,
    /// `rewards` `[n]` as f32 bytes, `episode_starts` one byte a row (non-zero: the row's
    /// state starts an episode).
    fn extend(
        &mut self,
        states: &[u8],
        actions: &[u8],
        next_states: &[u8],
        rewards: &[u8],
        episode_starts: &[u8],
    ) -> PyResult<()> {
        let n = episode_starts.len();
        let ds = self.inner.state_dims();
        let da = self.inner.action_space().dims();
        let s = floats("states", states, n * ds)?;
        let a = floats("actions", actions, n * da)?;
        let ns = floats("next_states", next_states, n * ds)?;
        let r = floats("rewards", rewards, n)?;
        for i in 0..n {
            let row = self.inner.len();
            self.inner
                .push(
                    &s[i * ds..(i + 1) * ds],
                    &a[i * da..(i + 1) * da],
                    &ns[i * ds..(i + 1) * ds],
                    r[i],
                    episode_starts[i] != 0,
                )
                .map_err(|e| value_error(format!("transition {row}: {e}")))?;
        }
        Ok(())
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }
}

/// The episode starts of a context, `[k, d_s]` f32 bytes and `k`.
fn starts<'py>(py: Python<'py>, ctx: &Context) -> PyResult<(Bound<'py, PyByteArray>, usize)> {
    let k = ctx.episode_start_count();
    let v: Vec<f32> = (0..k).flat_map(|i| ctx.episode_start(i).to_vec()).collect();
    Ok((bytearray(py, &v)?, k))
}

/// The baseline a context is encoded with: `name` (`none`, `linear`, `quadratic`,
/// `auto`), or the model's own where it is `None`.
fn baseline_mode(name: Option<&str>, model: &Model) -> PyResult<BaselineMode> {
    match name {
        None => Ok(model.config.baseline),
        Some(n) => BaselineMode::from_name(n).ok_or_else(|| {
            value_error(format!(
                "baseline: unknown `{n}` (none, linear, quadratic or auto)"
            ))
        }),
    }
}

/// An encoded context with its query workspace (`oswm.Context` wraps it).
#[pyclass(name = "Context", module = "oswm._native")]
struct PyContext {
    model: Arc<Model>,
    ctx: Context,
    workspace: Workspace,
}

#[pymethods]
impl PyContext {
    /// Encodes `transitions` with `model`: the closed-form baseline (`baseline`, or the
    /// model's `oswm.baseline`), then every layer's keys and values, once.
    #[new]
    #[pyo3(signature = (model, transitions, baseline=None))]
    fn new(
        py: Python<'_>,
        model: &PyModel,
        transitions: &PyTransitions,
        baseline: Option<&str>,
    ) -> PyResult<Self> {
        let mode = baseline_mode(baseline, &model.model)?;
        let model = model.model.clone();
        let tr = &transitions.inner;
        let ctx = py
            .detach(|| Context::encode_with(&model, tr, mode))
            .map_err(value_error)?;
        Ok(PyContext {
            model,
            ctx,
            workspace: Workspace::new(),
        })
    }

    /// Predicts `b` queries (`states` `[b, d_s]`, `actions` `[b, d_a]` as f32 bytes):
    /// next states `[b, d_s]` and rewards `[b]`, as f32 bytearrays.
    fn predict<'py>(
        &mut self,
        py: Python<'py>,
        states: &[u8],
        actions: &[u8],
        b: usize,
    ) -> PyResult<(Bound<'py, PyByteArray>, Bound<'py, PyByteArray>)> {
        let ds = self.ctx.state_dims();
        let s = floats("states", states, b * ds)?;
        let a = floats("actions", actions, b * self.ctx.action_space().dims())?;
        let (mut ns, mut r) = (vec![0.0; b * ds], vec![0.0; b]);
        let PyContext {
            model,
            ctx,
            workspace,
        } = self;
        py.detach(|| {
            workspace.predict(
                model,
                ctx,
                Queries::new(&s, &a),
                Predictions::new(&mut ns, &mut r),
            )
        })
        .map_err(value_error)?;
        Ok((bytearray(py, &ns)?, bytearray(py, &r)?))
    }

    fn __len__(&self) -> usize {
        self.ctx.len()
    }

    #[getter]
    fn state_dims(&self) -> usize {
        self.ctx.state_dims()
    }

    #[getter]
    fn action_dims(&self) -> usize {
        self.ctx.action_space().dims()
    }

    /// Bytes of the key/value cache, what each query reads besides the weights.
    #[getter]
    fn cache_bytes(&self) -> usize {
        self.ctx.cache_bytes()
    }

    /// The closed-form baseline the context was encoded with: a basis, or one an output.
    #[getter]
    fn baseline(&self) -> String {
        self.ctx.baseline().name()
    }

    /// The states that start the context's episodes: `[k, d_s]` f32 bytes and `k`.
    fn episode_starts<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyByteArray>, usize)> {
        starts(py, &self.ctx)
    }
}

/// K contexts over resamples of one set of transitions (`oswm.ContextEnsemble`).
#[pyclass(name = "ContextEnsemble", module = "oswm._native")]
struct PyContextEnsemble {
    model: Arc<Model>,
    ensemble: ContextEnsemble,
    workspace: EnsembleWorkspace,
}

/// The five outputs of an ensemble query, f32 bytearrays: mean next states, their stds,
/// mean rewards, their stds, and the spread of each query.
type EnsembleOut<'py> = (
    Bound<'py, PyByteArray>,
    Bound<'py, PyByteArray>,
    Bound<'py, PyByteArray>,
    Bound<'py, PyByteArray>,
    Bound<'py, PyByteArray>,
);

#[pymethods]
impl PyContextEnsemble {
    /// `members` contexts (1..=64) over `resample` (`"bootstrap"` or `"split"`) draws of
    /// `transitions`, the draws seeded by `seed`.
    #[new]
    #[pyo3(signature = (model, transitions, members, resample, seed, baseline=None))]
    fn new(
        py: Python<'_>,
        model: &PyModel,
        transitions: &PyTransitions,
        members: usize,
        resample: &str,
        seed: u64,
        baseline: Option<&str>,
    ) -> PyResult<Self> {
        let mode = baseline_mode(baseline, &model.model)?;
        let resample = match resample {
            "bootstrap" => Resample::Bootstrap,
            "split" => Resample::DisjointSplit,
            other => {
                return Err(value_error(format!(
                    "resample: unknown `{other}` (bootstrap or split)"
                )))
            }
        };
        let model = model.model.clone();
        let tr = &transitions.inner;
        let ensemble = py
            .detach(|| {
                let mut rng = Rng::new(seed, &[]);
                ContextEnsemble::encode_with(&model, tr, (members, resample, mode), &mut rng)
            })
            .map_err(value_error)?;
        Ok(PyContextEnsemble {
            model,
            ensemble,
            workspace: EnsembleWorkspace::default(),
        })
    }

    /// Predicts `b` queries with every member: means, sample stds and each query's spread
    /// (the largest std over its outputs in units of that output's std in the context).
    fn predict<'py>(
        &mut self,
        py: Python<'py>,
        states: &[u8],
        actions: &[u8],
        b: usize,
    ) -> PyResult<EnsembleOut<'py>> {
        let first = &self.ensemble.members()[0];
        let ds = first.state_dims();
        let s = floats("states", states, b * ds)?;
        let a = floats("actions", actions, b * first.action_space().dims())?;
        let (mut ns, mut ns_std) = (vec![0.0; b * ds], vec![0.0; b * ds]);
        let (mut r, mut r_std) = (vec![0.0; b], vec![0.0; b]);
        let PyContextEnsemble {
            model,
            ensemble,
            workspace,
        } = self;
        let spread = py
            .detach(|| {
                let mut out = EnsemblePrediction {
                    next_states: &mut ns,
                    next_state_std: &mut ns_std,
                    rewards: &mut r,
                    reward_std: &mut r_std,
                };
                workspace.predict(model, ensemble, Queries::new(&s, &a), &mut out)?;
                Ok::<_, oswm_infer::Error>(
                    (0..b)
                        .map(|i| out.spread(ensemble, i))
                        .collect::<Vec<f32>>(),
                )
            })
            .map_err(value_error)?;
        Ok((
            bytearray(py, &ns)?,
            bytearray(py, &ns_std)?,
            bytearray(py, &r)?,
            bytearray(py, &r_std)?,
            bytearray(py, &spread)?,
        ))
    }

    fn __len__(&self) -> usize {
        self.ensemble.members().len()
    }

    #[getter]
    fn state_dims(&self) -> usize {
        self.ensemble.members()[0].state_dims()
    }

    #[getter]
    fn action_dims(&self) -> usize {
        self.ensemble.members()[0].action_space().dims()
    }

    /// The first member's episode starts (every member's are a subset of the whole set's;
    /// see `oswm.ContextEnsemble.episode_starts`).
    fn episode_starts<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyByteArray>, usize)> {
        starts(py, &self.ensemble.members()[0])
    }
}

/// The prior's default configuration (the reference's BO-tuned one) as JSON.
#[pyfunction]
fn prior_default_config() -> PyResult<String> {
    serde_json::to_string(&PriorConfig::default()).map_err(value_error)
}

/// Parses and validates a prior configuration in TOML; returns it as JSON.
#[pyfunction]
fn prior_config_from_toml(text: &str) -> PyResult<String> {
    let c = PriorConfig::from_toml(text).map_err(value_error)?;
    serde_json::to_string(&c).map_err(value_error)
}

fn prior_config(json: Option<&str>) -> PyResult<PriorConfig> {
    match json {
        None => Ok(PriorConfig::default()),
        Some(j) => {
            let c: PriorConfig =
                serde_json::from_str(j).map_err(|e| value_error(format!("prior config: {e}")))?;
            c.validate().map_err(value_error)?;
            Ok(c)
        }
    }
}

/// Most floats one `prior_sample` call hands out in each of `x` and `y` (4 GiB each).
const PRIOR_SAMPLE_MAX_FLOATS: usize = 1 << 30;

/// `x`, `y` and their shape `[batch, seq_len, features]`.
type PriorBatch<'py> = (
    Bound<'py, PyByteArray>,
    Bound<'py, PyByteArray>,
    (usize, usize, usize),
);

/// One training batch of the prior, as `oswm prior sample` writes it: `x` and `y`
/// `[batch, seq_len, features]` f32 bytes and that shape.
#[pyfunction]
#[pyo3(signature = (config_json, seed, batch, target))]
fn prior_sample<'py>(
    py: Python<'py>,
    config_json: Option<&str>,
    seed: u64,
    batch: usize,
    target: &str,
) -> PyResult<PriorBatch<'py>> {
    let cfg = prior_config(config_json)?;
    let target = Target::from_name(target)
        .ok_or_else(|| value_error(format!("target: unknown `{target}` (next_state or delta)")))?;
    let f = cfg.max_state_dims + cfg.max_action_dims;
    let floats = batch
        .checked_mul(cfg.seq_len)
        .and_then(|v| v.checked_mul(f));
    match floats {
        Some(n) if batch > 0 && n <= PRIOR_SAMPLE_MAX_FLOATS => {}
        _ => {
            return Err(value_error(format!(
                "batch: {batch} sequences of {} x {f} floats is outside 1..={} floats",
                cfg.seq_len, PRIOR_SAMPLE_MAX_FLOATS
            )))
        }
    }
    let b = py.detach(|| sample_batch(&cfg, target, seed, &[], batch));
    batch_out(py, &b)
}

fn batch_out<'py>(py: Python<'py>, b: &Batch) -> PyResult<PriorBatch<'py>> {
    Ok((
        bytearray(py, &b.x)?,
        bytearray(py, &b.y)?,
        (b.size, b.seq_len, b.features),
    ))
}

/// What the Rust trainer draws for a training configuration, step by step: its batches,
/// eval positions, learning rates, validation batch and initial weights. The PyTorch
/// trainer (`oswm.torch_train`) trains on exactly these, so the two trainers differ only
/// in their arithmetic.
#[pyclass(name = "TrainPlan", module = "oswm._native", frozen)]
struct PyTrainPlan {
    config: TrainConfig,
    target: Target,
}

#[pymethods]
impl PyTrainPlan {
    /// Parses and validates a training configuration (the TOML `oswm train` reads).
    #[new]
    fn new(toml_text: &str) -> PyResult<Self> {
        let config = TrainConfig::from_toml(toml_text).map_err(value_error)?;
        let target = config
            .model
            .to_config(&config.prior)
            .map_err(value_error)?
            .target;
        Ok(PyTrainPlan { config, target })
    }

    /// The configuration with every default filled in, as JSON.
    fn config_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.config).map_err(value_error)
    }

    /// The batch update `step` trains on.
    fn training_batch<'py>(&self, py: Python<'py>, step: u64) -> PyResult<PriorBatch<'py>> {
        let b = py.detach(|| self.config.training_batch(self.target, step));
        batch_out(py, &b)
    }

    /// The eval position of update `step`.
    fn eval_pos(&self, step: u64) -> usize {
        self.config.eval_pos(step)
    }

    /// The learning rate of update `step`.
    fn learning_rate(&self, step: u64) -> f64 {
        self.config.learning_rate(step)
    }

    /// The fixed validation batch.
    fn validation_batch<'py>(&self, py: Python<'py>) -> PyResult<PriorBatch<'py>> {
        let b = py.detach(|| self.config.validation_batch(self.target));
        batch_out(py, &b)
    }

    /// Where the validation batch splits into context and queries.
    fn validation_eval_pos(&self) -> usize {
        validation_eval_pos(self.config.prior.seq_len)
    }

    /// The initial weights of a fresh run, as a weight file's bytes.
    fn initial_model(&self, py: Python<'_>) -> PyResult<Vec<u8>> {
        let config = self.config.clone();
        py.detach(|| {
            let t = Trainer::new(config)?;
            Ok(to_safetensors(&t.net, &t.params, ExportDtype::F32))
        })
        .map_err(|e: oswm_train::error::TrainError| value_error(e))
    }
}

/// Reads a configuration from `oswm.*` metadata entries and validates it.
fn config_from_metadata(meta: &HashMap<String, String>) -> PyResult<ModelConfig> {
    let c = ModelConfig::from_metadata(|k| meta.get(k).map(String::as_str)).map_err(value_error)?;
    c.validate().map_err(value_error)?;
    Ok(c)
}

/// The canonical metadata of a configuration given as `oswm.*` metadata entries: what a
/// weight file of that model carries (the format version included).
#[pyfunction]
fn model_metadata(meta: HashMap<String, String>) -> PyResult<Vec<(String, String)>> {
    Ok(config_from_metadata(&meta)?.to_metadata())
}

/// Every tensor of the format for a configuration, in order: `(name, shape)`, shapes as
/// PyTorch writes them (`[out, in]` for a weight, `[n]` for a vector).
#[pyfunction]
fn tensor_layout(meta: HashMap<String, String>) -> PyResult<Vec<(String, Vec<usize>)>> {
    Ok(config_from_metadata(&meta)?
        .tensor_layout()
        .into_iter()
        .map(|t| {
            let shape = t.shape();
            (t.name, shape)
        })
        .collect())
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyModel>()?;
    m.add_class::<PyTransitions>()?;
    m.add_class::<PyContext>()?;
    m.add_class::<PyContextEnsemble>()?;
    m.add_class::<PyTrainPlan>()?;
    m.add_function(wrap_pyfunction!(prior_default_config, m)?)?;
    m.add_function(wrap_pyfunction!(prior_config_from_toml, m)?)?;
    m.add_function(wrap_pyfunction!(prior_sample, m)?)?;
    m.add_function(wrap_pyfunction!(model_metadata, m)?)?;
    m.add_function(wrap_pyfunction!(tensor_layout, m)?)?;
    m.add("FORMAT_VERSION", oswm_infer::FORMAT_VERSION)?;
    Ok(())
}
