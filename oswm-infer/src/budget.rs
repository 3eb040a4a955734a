//! The memory budget: the heap bytes a model, an encoded context, a query workspace and
//! the encoding itself need, computed from the configuration alone, so a device can set
//! aside its arena before it loads anything. Every figure follows the allocations the
//! engine makes (`Packed::new`, `Context::encode`, `Workspace::with_capacity`, the
//! scratch `reserve`s); `oswm-lab/tests/memory.rs` checks them against a counting allocator.

use crate::config::ModelConfig;
use crate::kv_cache::{head_keys_len, head_values_len};
use crate::matmul::{packed_len, WeightDtype, PANEL};
use crate::model::LayerScratch;

/// Bytes, by what holds them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MemoryBudget {
    /// The loaded weights: packed matrices (their panel padding included) in the file's
    /// dtype, f32 biases and LayerNorm vectors.
    pub weights: usize,
    /// The storage type of the weight matrices.
    pub weight_dtype: WeightDtype,
    /// Of `weights`, the packed matrix elements in that type (the rest is f32: biases,
    /// LayerNorms and, for int8, the per-column scales).
    pub weights_packed: usize,
    /// The key/value cache of a context.
    pub cache: usize,
    /// The rest of an encoded context: its normalised rows and statistics, and room for
    /// an episode start at every transition (the most there can be).
    pub context_rest: usize,
    /// A query workspace sized for the batch ([`crate::Workspace::with_capacity`]).
    pub workspace: usize,
    /// What encoding holds at its peak beyond the context it returns: one layer's
    /// activations and projections, the embedding rows, the attention scores of one tile
    /// of query rows, and for f16 models the f32 keys and values before rounding.
    pub encode_scratch: usize,
}

impl MemoryBudget {
    /// Stepping: the model, one context and one workspace.
    pub fn stepping(&self) -> usize {
        self.weights + self.cache + self.context_rest + self.workspace
    }

    /// The peak while encoding on the device: the model plus the encoding's peak.
    pub fn encoding_peak(&self) -> usize {
        self.weights + self.cache + self.context_rest + self.encode_scratch
    }
}

/// Bytes of one linear `inp -> out` stored as the engine stores it in `dtype`.
fn linear(inp: usize, out: usize, bias: bool, dtype: WeightDtype) -> usize {
    let scales = if dtype == WeightDtype::Int8 {
        4 * out.div_ceil(PANEL) * PANEL
    } else {
        0
    };
    packed_len(inp, out) * dtype.bytes() + scales + if bias { 4 * out } else { 0 }
}

/// f32 elements of a [`LayerScratch`] reserved for `rows` tokens and `keys` keys.
fn layer_scratch(c: &ModelConfig, rows: usize, keys: usize, full: bool) -> usize {
    LayerScratch::lens(c, rows, keys, full).iter().sum()
}

/// What the closed-form baseline adds, in bytes: at most, for the basis the model's
/// [`crate::BaselineMode`] can pick (every input slot continuous, or the most indicators).
struct BaselineBytes {
    /// The fitted baseline a context keeps.
    kept: usize,
    /// A workspace's scratch of one query's terms.
    workspace: usize,
    /// The fit's peak while encoding (the design matrix and its rotation `Φ V`, the targets
    /// and their fit, the Gram matrix and its eigendecomposition's copies), or for `auto`
    /// the folds' encodings of 80 % of the rows with the copy of those rows: it comes
    /// before the transformer's scratch, so the encoding peak is the larger of the two.
    scratch: usize,
}

fn baseline_bytes(c: &ModelConfig, n: usize) -> BaselineBytes {
    use crate::baseline::{max_terms, Basis};
    let basis = match c.baseline.fixed() {
        Some(b) => b,
        None => Basis::Quadratic,
    };
    if basis == Basis::None {
        return BaselineBytes {
            kept: 0,
            workspace: 0,
            scratch: 0,
        };
    }
    let p = max_terms(c, basis);
    let o = c.max_state_dims + 1;
    let inputs = c.features() * 16 + crate::baseline::MAX_INDICATORS * 16;
    let fit = 8 * (2 * n * p + 4 * p * p + 3 * n * o + p * o + 6 * p);
    let folds = if c.baseline == crate::BaselineMode::Auto {
        let rows = n - n / crate::context::AUTO_FOLDS;
        let width = c.encoder.width.max(c.decoder.width);
        let kv = c.nlayers * c.nhead * (head_keys_len(c, rows) + head_values_len(c, rows));
        4 * (rows * (3 * c.features() + 1) + 2 * rows * c.features() + kv)
            + 4 * (rows * c.emsize + 3 * rows * width + layer_scratch(c, rows, rows, true))
            + 4 * kv
    } else {
        0
    };
    BaselineBytes {
        kept: 8 * (o * p + 2 * o) + 4 * o + inputs,
        workspace: 8 * p,
        scratch: fit.max(folds),
    }
}

/// The budget of `config` with weight matrices in `dtype` (the cache is f16 unless the
/// weights are f32, as the loader sets it) for a context of `context` transitions and
/// query batches of up to `batch`.
pub fn budget(
    config: &ModelConfig,
    dtype: WeightDtype,
    context: usize,
    batch: usize,
) -> MemoryBudget {
    let c = config;
    let half = dtype != WeightDtype::F32;
    let cache_elem = if half { 2 } else { 4 };
    let (e, f, q) = (c.emsize, c.features(), c.quarter());
    let branch = |inp: usize, out: usize, b: &crate::config::BranchConfig| {
        linear(inp, b.width, b.bias, dtype)
            + b.depth * linear(b.width, b.width, b.bias, dtype)
            + linear(b.width, out, b.bias, dtype)
    };
    let packed_only = |inp: usize, out: usize| packed_len(inp, out) * dtype.bytes();
    let branch_packed = |inp: usize, out: usize, b: &crate::config::BranchConfig| {
        packed_only(inp, b.width)
            + b.depth * packed_only(b.width, b.width)
            + packed_only(b.width, out)
    };
    let layer = 4 * linear(e, e, true, dtype)
        + linear(e, c.nhid, true, dtype)
        + linear(c.nhid, e, true, dtype)
        + 4 * 4 * e;
    let layer_packed = 4 * packed_only(e, e) + packed_only(e, c.nhid) + packed_only(c.nhid, e);
    let enc_in = c.encoder_inputs();
    let dec_out = c.decoder_outputs();
    let weights = enc_in
        .iter()
        .map(|&i| branch(i, q, &c.encoder))
        .sum::<usize>()
        + c.nlayers * layer
        + dec_out
            .iter()
            .map(|&o| branch(e, o, &c.decoder))
            .sum::<usize>();
    let weights_packed = enc_in
        .iter()
        .map(|&i| branch_packed(i, q, &c.encoder))
        .sum::<usize>()
        + c.nlayers * layer_packed
        + dec_out
            .iter()
            .map(|&o| branch_packed(e, o, &c.decoder))
            .sum::<usize>();

    let n = context;
    let kv_elems = c.nlayers * c.nhead * (head_keys_len(c, n) + head_values_len(c, n));
    let width = c.encoder.width.max(c.decoder.width);
    let workspace =
        4 * (2 * batch * f + batch * e + 3 * batch * width + layer_scratch(c, batch, n, false));
    // The statistics' f64 sums (mean and variance, x and y) are freed before the peak.
    let encode_scratch = 4 * (n * e + 3 * n * width + layer_scratch(c, n, n, true))
        + if half { 4 * kv_elems } else { 0 };
    let fit = baseline_bytes(c, n);
    MemoryBudget {
        weights,
        weight_dtype: dtype,
        weights_packed,
        cache: kv_elems * cache_elem,
        context_rest: 4 * (2 * n * f + 4 * f + n * c.max_state_dims) + fit.kept,
        workspace: workspace + fit.workspace,
        encode_scratch: encode_scratch.max(fit.scratch),
    }
}
