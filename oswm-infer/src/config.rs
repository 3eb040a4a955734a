//! The model's hyperparameters and the tensor layout they imply.
//!
//! This is the single definition of the weight format: the trainer writes and the engine
//! reads exactly the names and shapes listed by [`ModelConfig::tensor_layout`], and the
//! configuration travels in the safetensors metadata under the keys of [`ModelConfig::to_metadata`].

use crate::baseline::BaselineMode;
use crate::error::Error;
use alloc::format;
use alloc::string::{String, ToString};
use alloc::vec::Vec;

/// Version of the weight format this crate writes (metadata key `oswm.format_version`).
/// Version 2 added `oswm.target`; version 1 files (which lack it) still load, as
/// next-state models.
pub const FORMAT_VERSION: u32 = 2;

/// The version of files with int8 weight matrices (dtype I8, each with an F32 tensor of
/// per-row scales named [`TensorSpec::scale_name`]). Files of float weights are still
/// written as version 2, so that readers that predate int8 keep loading them.
pub const INT8_FORMAT_VERSION: u32 = 3;

/// Format versions this crate reads.
const READABLE_VERSIONS: [&str; 3] = ["1", "2", "3"];

/// What the state slots of `y` hold, and so what the model predicts there (docs/design.md §10).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Target {
    /// The next state `s'` (the paper's choice).
    #[default]
    NextState,
    /// The state change `s' - s` (PETS, MBPO): the engine adds the raw state back after
    /// de-normalising the prediction.
    Delta,
}

impl Target {
    /// The name used in the metadata and in training configurations.
    pub fn name(self) -> &'static str {
        match self {
            Target::NextState => "next_state",
            Target::Delta => "delta",
        }
    }

    /// Parses a metadata or configuration name.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "next_state" => Some(Target::NextState),
            "delta" => Some(Target::Delta),
            _ => None,
        }
    }

    /// The value a state slot of `y` holds for state `s` and next state `next` (raw units).
    #[inline]
    pub fn encode(self, s: f32, next: f32) -> f32 {
        match self {
            Target::NextState => next,
            Target::Delta => next - s,
        }
    }

    /// The next state (raw units) from state `s` and the de-normalised value `v` that
    /// the model predicted for its slot; the inverse of [`Target::encode`].
    #[inline]
    pub fn decode(self, s: f32, v: f32) -> f32 {
        match self {
            Target::NextState => v,
            Target::Delta => s + v,
        }
    }
}

/// Element-wise non-linearity of an encoder or decoder branch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// Exact GELU, `x * (1 + erf(x / sqrt 2)) / 2`.
    Gelu,
    /// Logistic sigmoid.
    Sigmoid,
    /// Hyperbolic tangent.
    Tanh,
    /// max(x, 0).
    Relu,
}

impl Activation {
    /// The name used in the metadata.
    pub fn name(self) -> &'static str {
        match self {
            Activation::Gelu => "gelu",
            Activation::Sigmoid => "sigmoid",
            Activation::Tanh => "tanh",
            Activation::Relu => "relu",
        }
    }

    /// Parses a metadata name.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "gelu" => Some(Activation::Gelu),
            "sigmoid" => Some(Activation::Sigmoid),
            "tanh" => Some(Activation::Tanh),
            "relu" => Some(Activation::Relu),
            _ => None,
        }
    }
}

/// Shape of one encoder or decoder branch (docs/design.md §3, "cat" type):
/// `r = Linear(in, width)(v); h = act(r)`, then `depth` times `h = act(Linear(width, width)(h)) (+ r)`,
/// then `Linear(width, out)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BranchConfig {
    /// Hidden width.
    pub width: usize,
    /// Number of hidden `Linear(width, width)` blocks.
    pub depth: usize,
    /// Non-linearity after every hidden linear.
    pub activation: Activation,
    /// Whether the linears carry biases.
    pub bias: bool,
    /// Whether every hidden block adds the first linear's output `r`.
    pub residual: bool,
}

/// Every hyperparameter that shapes an OSWM (docs/design.md §3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelConfig {
    /// Maximum state dimensions (state slots of `x` and `y`); 11 in the paper.
    pub max_state_dims: usize,
    /// Maximum action dimensions (action slots of `x`); 3 in the paper.
    pub max_action_dims: usize,
    /// Transformer width E.
    pub emsize: usize,
    /// Attention heads; E must be divisible by it.
    pub nhead: usize,
    /// Transformer layers.
    pub nlayers: usize,
    /// Feed-forward hidden width.
    pub nhid: usize,
    /// LayerNorm epsilon.
    pub layer_norm_eps: f32,
    /// Encoder branches (`encoder_x.state`, `encoder_x.action`, `encoder_y.state`, `encoder_y.reward`).
    pub encoder: BranchConfig,
    /// Decoder branches (`decoder.state`, `decoder.reward`).
    pub decoder: BranchConfig,
    /// What the state outputs predict: next state or state change.
    pub target: Target,
    /// The closed-form baseline the model was trained with, and so the one a context is
    /// encoded with unless the caller says otherwise (metadata `oswm.baseline`).
    pub baseline: BaselineMode,
}

/// One tensor of the format: name, PyTorch-style shape (`[out, in]` for a Linear weight,
/// `[n, 1]` is never used: vectors have `cols == 0`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorSpec {
    /// PyTorch-style parameter name.
    pub name: String,
    /// What the tensor is in the model, so that initialisation and the loaders dispatch on
    /// it rather than on its name.
    pub role: TensorRole,
    /// The module it belongs to, so that a subset (fine-tuning's trainable sets) is chosen
    /// by structure rather than by name.
    pub module: TensorModule,
    /// Rows (out features, or the vector length).
    pub rows: usize,
    /// Columns (in features), or 0 for a 1-D tensor.
    pub cols: usize,
}

/// The module of the model a tensor belongs to (docs/design.md §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TensorModule {
    /// An encoder branch.
    Encoder,
    /// Transformer layer `l` (from 0).
    Layer(usize),
    /// A decoder branch.
    Decoder,
}

/// The part a tensor plays (docs/design.md §3), which decides its initialisation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TensorRole {
    /// A Linear layer's weight (encoder and decoder branches, `linear1`).
    Weight,
    /// A Linear layer's bias.
    Bias,
    /// The attention's packed q, k, v projection weight `[3E, E]`.
    InProjWeight,
    /// Its bias `[3E]`.
    InProjBias,
    /// A weight the reference zeroes at initialisation: the attention out-projection's and
    /// `linear2`'s.
    ZeroInitWeight,
    /// Their biases.
    ZeroInitBias,
    /// A LayerNorm's weight (initialised to 1).
    NormWeight,
    /// A LayerNorm's bias (initialised to 0).
    NormBias,
}

impl TensorSpec {
    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.rows * self.cols.max(1)
    }

    /// The name of the per-row scales of this matrix when it is stored as int8.
    pub fn scale_name(&self) -> String {
        format!("{}_scale", self.name)
    }

    /// The shape as safetensors stores it.
    pub fn shape(&self) -> Vec<usize> {
        if self.cols == 0 {
            alloc::vec![self.rows]
        } else {
            alloc::vec![self.rows, self.cols]
        }
    }
}

/// Names of the four encoder branches with their input widths, in format order.
pub const ENCODER_BRANCHES: [&str; 4] = [
    "encoder_x.state",
    "encoder_x.action",
    "encoder_y.state",
    "encoder_y.reward",
];
/// Names of the two decoder branches, in format order.
pub const DECODER_BRANCHES: [&str; 2] = ["decoder.state", "decoder.reward"];

impl ModelConfig {
    /// The configuration of the paper's trained model (docs/design.md §3).
    pub fn paper() -> Self {
        ModelConfig {
            max_state_dims: 11,
            max_action_dims: 3,
            emsize: 512,
            nhead: 4,
            nlayers: 6,
            nhid: 1024,
            layer_norm_eps: 1e-5,
            encoder: BranchConfig {
                width: 512,
                depth: 3,
                activation: Activation::Gelu,
                bias: true,
                residual: true,
            },
            decoder: BranchConfig {
                width: 64,
                depth: 2,
                activation: Activation::Sigmoid,
                bias: false,
                residual: true,
            },
            target: Target::NextState,
            baseline: BaselineMode::None,
        }
    }

    /// Width of `x` and `y`: `max_state_dims + max_action_dims` (14 in the paper).
    /// `x = [s, a]`; `y = [s', 0.., r]` with the reward in the last feature.
    pub fn features(&self) -> usize {
        self.max_state_dims + self.max_action_dims
    }

    /// Index of the reward in `y` (13 in the paper).
    pub fn reward_feature(&self) -> usize {
        self.features() - 1
    }

    /// Width of each quarter of the token embedding (E / 4).
    pub fn quarter(&self) -> usize {
        self.emsize / 4
    }

    /// Head dimension E / heads.
    pub fn head_dim(&self) -> usize {
        self.emsize / self.nhead
    }

    /// Checks that the numbers describe a model that can exist.
    pub fn validate(&self) -> Result<(), Error> {
        let c = self;
        if c.max_state_dims == 0 || c.max_action_dims == 0 {
            return Err(Error::InconsistentConfig(
                "maximum state and action dims must be positive",
            ));
        }
        if c.emsize == 0 || c.nhead == 0 || c.nlayers == 0 || c.nhid == 0 {
            return Err(Error::InconsistentConfig(
                "emsize, nhead, nlayers and nhid must be positive",
            ));
        }
        if !c.emsize.is_multiple_of(c.nhead) {
            return Err(Error::InconsistentConfig(
                "emsize must be divisible by nhead",
            ));
        }
        if !c.emsize.is_multiple_of(4) {
            return Err(Error::InconsistentConfig("emsize must be divisible by 4"));
        }
        if c.encoder.width == 0 || c.decoder.width == 0 {
            return Err(Error::InconsistentConfig("branch widths must be positive"));
        }
        let limit = 1usize << 16;
        for v in [
            c.emsize,
            c.nhid,
            c.encoder.width,
            c.decoder.width,
            c.max_state_dims,
            c.max_action_dims,
        ] {
            if v > limit {
                return Err(Error::InconsistentConfig("a width exceeds 65536"));
            }
        }
        if c.nlayers > 256 || c.encoder.depth > 64 || c.decoder.depth > 64 || c.nhead > c.emsize {
            return Err(Error::InconsistentConfig("too many layers or heads"));
        }
        if !(c.layer_norm_eps.is_finite() && c.layer_norm_eps > 0.0) {
            return Err(Error::InconsistentConfig(
                "layer_norm_eps must be positive and finite",
            ));
        }
        Ok(())
    }

    /// Input width of each encoder branch, in [`ENCODER_BRANCHES`] order.
    pub fn encoder_inputs(&self) -> [usize; 4] {
        [
            self.max_state_dims,
            self.max_action_dims,
            self.max_state_dims,
            1,
        ]
    }

    /// Output width of each decoder branch, in [`DECODER_BRANCHES`] order.
    pub fn decoder_outputs(&self) -> [usize; 2] {
        [self.max_state_dims, 1]
    }

    /// Every tensor of the format, in a fixed order (the order the trainer stores them).
    pub fn tensor_layout(&self) -> Vec<TensorSpec> {
        let mut out = Vec::new();
        let q = self.quarter();
        for (name, inp) in ENCODER_BRANCHES.iter().zip(self.encoder_inputs()) {
            push_branch(
                &mut out,
                (name, TensorModule::Encoder),
                inp,
                q,
                &self.encoder,
            );
        }
        let e = self.emsize;
        for l in 0..self.nlayers {
            let p = format!("transformer.layers.{l}");
            let mut t = |n: &str, role: TensorRole, rows: usize, cols: usize| {
                out.push(TensorSpec {
                    name: format!("{p}.{n}"),
                    role,
                    module: TensorModule::Layer(l),
                    rows,
                    cols,
                })
            };
            use TensorRole as R;
            t("self_attn.in_proj_weight", R::InProjWeight, 3 * e, e);
            t("self_attn.in_proj_bias", R::InProjBias, 3 * e, 0);
            t("self_attn.out_proj.weight", R::ZeroInitWeight, e, e);
            t("self_attn.out_proj.bias", R::ZeroInitBias, e, 0);
            t("linear1.weight", R::Weight, self.nhid, e);
            t("linear1.bias", R::Bias, self.nhid, 0);
            t("linear2.weight", R::ZeroInitWeight, e, self.nhid);
            t("linear2.bias", R::ZeroInitBias, e, 0);
            t("norm1.weight", R::NormWeight, e, 0);
            t("norm1.bias", R::NormBias, e, 0);
            t("norm2.weight", R::NormWeight, e, 0);
            t("norm2.bias", R::NormBias, e, 0);
        }
        for (name, o) in DECODER_BRANCHES.iter().zip(self.decoder_outputs()) {
            push_branch(&mut out, (name, TensorModule::Decoder), e, o, &self.decoder);
        }
        out
    }

    /// Total number of parameters.
    pub fn parameter_count(&self) -> usize {
        self.tensor_layout().iter().map(TensorSpec::numel).sum()
    }

    /// The metadata entries (key, value) that describe this configuration.
    pub fn to_metadata(&self) -> Vec<(String, String)> {
        let mut m = Vec::new();
        let mut put = |k: &str, v: String| m.push((k.to_string(), v));
        put("oswm.format_version", FORMAT_VERSION.to_string());
        put("oswm.max_state_dims", self.max_state_dims.to_string());
        put("oswm.max_action_dims", self.max_action_dims.to_string());
        put("oswm.emsize", self.emsize.to_string());
        put("oswm.nhead", self.nhead.to_string());
        put("oswm.nlayers", self.nlayers.to_string());
        put("oswm.nhid", self.nhid.to_string());
        put("oswm.layer_norm_eps", format!("{:e}", self.layer_norm_eps));
        for (p, b) in [("encoder", &self.encoder), ("decoder", &self.decoder)] {
            put(&format!("oswm.{p}_width"), b.width.to_string());
            put(&format!("oswm.{p}_depth"), b.depth.to_string());
            put(
                &format!("oswm.{p}_activation"),
                b.activation.name().to_string(),
            );
            put(&format!("oswm.{p}_bias"), b.bias.to_string());
            put(&format!("oswm.{p}_residual"), b.residual.to_string());
        }
        put("oswm.target", self.target.name().to_string());
        if self.baseline != BaselineMode::None {
            put("oswm.baseline", self.baseline.name().to_string());
        }
        m
    }

    /// Reads a configuration back from metadata, through `get(key) -> value`.
    pub fn from_metadata<'a>(get: impl Fn(&str) -> Option<&'a str>) -> Result<Self, Error> {
        let version =
            get("oswm.format_version").ok_or(Error::MissingMetadata("oswm.format_version"))?;
        if !READABLE_VERSIONS.contains(&version) {
            return Err(Error::UnsupportedVersion(version.to_string()));
        }
        fn value<'a>(
            get: &impl Fn(&str) -> Option<&'a str>,
            key: &'static str,
        ) -> Result<&'a str, Error> {
            get(key).ok_or(Error::MissingMetadata(key))
        }
        fn num<'a>(
            get: &impl Fn(&str) -> Option<&'a str>,
            key: &'static str,
        ) -> Result<usize, Error> {
            let v = value(get, key)?;
            // Digits only: `str::parse` would also read "+11" as 11, which no writer of
            // this format writes.
            let digits = !v.is_empty() && v.bytes().all(|b| b.is_ascii_digit());
            digits
                .then(|| v.parse().ok())
                .flatten()
                .ok_or_else(|| Error::BadMetadata {
                    key,
                    value: v.to_string(),
                })
        }
        fn flag<'a>(
            get: &impl Fn(&str) -> Option<&'a str>,
            key: &'static str,
        ) -> Result<bool, Error> {
            let v = value(get, key)?;
            v.parse().map_err(|_| Error::BadMetadata {
                key,
                value: v.to_string(),
            })
        }
        fn act<'a>(
            get: &impl Fn(&str) -> Option<&'a str>,
            key: &'static str,
        ) -> Result<Activation, Error> {
            let v = value(get, key)?;
            Activation::from_name(v).ok_or(Error::BadMetadata {
                key,
                value: v.to_string(),
            })
        }
        let eps_s = value(&get, "oswm.layer_norm_eps")?;
        let layer_norm_eps: f32 = eps_s.parse().map_err(|_| Error::BadMetadata {
            key: "oswm.layer_norm_eps",
            value: eps_s.to_string(),
        })?;
        let c = ModelConfig {
            max_state_dims: num(&get, "oswm.max_state_dims")?,
            max_action_dims: num(&get, "oswm.max_action_dims")?,
            emsize: num(&get, "oswm.emsize")?,
            nhead: num(&get, "oswm.nhead")?,
            nlayers: num(&get, "oswm.nlayers")?,
            nhid: num(&get, "oswm.nhid")?,
            layer_norm_eps,
            encoder: BranchConfig {
                width: num(&get, "oswm.encoder_width")?,
                depth: num(&get, "oswm.encoder_depth")?,
                activation: act(&get, "oswm.encoder_activation")?,
                bias: flag(&get, "oswm.encoder_bias")?,
                residual: flag(&get, "oswm.encoder_residual")?,
            },
            decoder: BranchConfig {
                width: num(&get, "oswm.decoder_width")?,
                depth: num(&get, "oswm.decoder_depth")?,
                activation: act(&get, "oswm.decoder_activation")?,
                bias: flag(&get, "oswm.decoder_bias")?,
                residual: flag(&get, "oswm.decoder_residual")?,
            },
            target: match (version, get("oswm.target")) {
                // Version 1 predates the key: its models predict next states.
                ("1", None) => Target::NextState,
                (_, None) => return Err(Error::MissingMetadata("oswm.target")),
                ("1", Some(_)) => {
                    return Err(Error::BadMetadata {
                        key: "oswm.target",
                        value: "present in a version 1 file".to_string(),
                    })
                }
                (_, Some(v)) => Target::from_name(v).ok_or(Error::BadMetadata {
                    key: "oswm.target",
                    value: v.to_string(),
                })?,
            },
            baseline: match get("oswm.baseline") {
                None => BaselineMode::None,
                Some(v) => BaselineMode::from_name(v).ok_or(Error::BadMetadata {
                    key: "oswm.baseline",
                    value: v.to_string(),
                })?,
            },
        };
        c.validate()?;
        Ok(c)
    }
}

fn push_branch(
    out: &mut Vec<TensorSpec>,
    (prefix, module): (&str, TensorModule),
    inp: usize,
    outw: usize,
    b: &BranchConfig,
) {
    let mut lin = |n: String, rows: usize, cols: usize| {
        out.push(TensorSpec {
            name: format!("{n}.weight"),
            role: TensorRole::Weight,
            module,
            rows,
            cols,
        });
        if b.bias {
            out.push(TensorSpec {
                name: format!("{n}.bias"),
                role: TensorRole::Bias,
                module,
                rows,
                cols: 0,
            });
        }
    };
    lin(format!("{prefix}.input"), b.width, inp);
    for i in 0..b.depth {
        lin(format!("{prefix}.hidden.{i}"), b.width, b.width);
    }
    lin(format!("{prefix}.output"), outw, b.width);
}
