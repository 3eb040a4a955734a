//! The frozen model: weights grouped into the modules of SPEC §3, stored input-major for
//! the kernels of [`crate::matmul`], in f32 or (for f16 files) f16.

use crate::config::{Activation, BranchConfig, ModelConfig};
use crate::kernels;
use crate::matmul::{matmul, Shape, Weights};
use alloc::vec::Vec;

/// The storage of a weight matrix.
#[derive(Debug, Clone, PartialEq)]
pub enum Storage {
    /// f32 values.
    F32(Vec<f32>),
    /// IEEE half-precision bit patterns (kept from an f16 file: half the bytes to stream).
    F16(Vec<u16>),
}

impl Storage {
    /// The kernels' view.
    pub fn weights(&self) -> Weights<'_> {
        match self {
            Storage::F32(v) => Weights::F32(v),
            Storage::F16(v) => Weights::F16(v),
        }
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        match self {
            Storage::F32(v) => 4 * v.len(),
            Storage::F16(v) => 2 * v.len(),
        }
    }
}

/// A PyTorch `Linear` with its weight stored transposed: `weight_t` is `[inp, out]`.
#[derive(Debug, Clone)]
pub struct Linear {
    /// `[inp, out]`: PyTorch's `[out, inp]` weight, transposed.
    pub weight_t: Storage,
    /// `[out]`, absent where the configuration says no bias.
    pub bias: Option<Vec<f32>>,
    /// Input features.
    pub inp: usize,
    /// Output features.
    pub out: usize,
}

impl Linear {
    /// `y[r] = W x[r] + b` for `rows` rows; `x` rows `x_stride` apart, `y` rows `y_stride`
    /// apart; with `accumulate`, adds into `y` instead.
    pub fn forward(
        &self,
        x: &[f32],
        x_stride: usize,
        rows: usize,
        y: &mut [f32],
        y_stride: usize,
        accumulate: bool,
    ) {
        self.forward_cols(0, self.out, x, x_stride, rows, y, y_stride, accumulate)
    }

    /// As [`Linear::forward`], for output features `lo..hi` only (written from `y[0]`).
    pub fn forward_cols(
        &self,
        lo: usize,
        hi: usize,
        x: &[f32],
        x_stride: usize,
        rows: usize,
        y: &mut [f32],
        y_stride: usize,
        accumulate: bool,
    ) {
        let s = Shape {
            rows,
            k: self.inp,
            n: hi - lo,
            x_stride,
            w_stride: self.out,
            y_stride,
        };
        let bias = self.bias.as_ref().map(|b| &b[lo..hi]);
        matmul(
            x,
            self.weight_t.weights().offset(lo),
            bias,
            y,
            s,
            accumulate,
        );
    }

    /// Bytes of weights and bias.
    pub fn bytes(&self) -> usize {
        self.weight_t.bytes() + self.bias.as_ref().map_or(0, |b| 4 * b.len())
    }
}

/// Scratch rows for [`Branch::forward`]: three `[rows, width]` buffers.
#[derive(Debug, Clone, Default)]
pub struct BranchScratch {
    r: Vec<f32>,
    h: Vec<f32>,
    t: Vec<f32>,
}

fn grow(b: &mut Vec<f32>, n: usize) {
    if b.len() < n {
        b.resize(n, 0.0);
    }
}

impl BranchScratch {
    /// Grows the buffers to hold `rows` rows of `width` (allocates only when growing).
    pub fn reserve(&mut self, rows: usize, width: usize) {
        for b in [&mut self.r, &mut self.h, &mut self.t] {
            grow(b, rows * width);
        }
    }
}

/// One encoder or decoder branch (SPEC §3, "cat" type).
#[derive(Debug, Clone)]
pub struct Branch {
    /// `Linear(in, width)`; its output `r` is the residual of every hidden block.
    pub input: Linear,
    /// `depth` blocks `Linear(width, width)`.
    pub hidden: Vec<Linear>,
    /// `Linear(width, out)`.
    pub output: Linear,
    /// Non-linearity.
    pub activation: Activation,
    /// Whether hidden blocks add `r`.
    pub residual: bool,
}

impl Branch {
    /// Runs `rows` input rows (`x_stride` apart) and writes `rows` outputs (`y_stride` apart).
    /// `scratch` must have been reserved for `rows` rows of this branch's width.
    pub fn forward(
        &self,
        x: &[f32],
        x_stride: usize,
        rows: usize,
        y: &mut [f32],
        y_stride: usize,
        scratch: &mut BranchScratch,
    ) {
        let w = self.input.out;
        let n = rows * w;
        let (r, h, t) = (
            &mut scratch.r[..n],
            &mut scratch.h[..n],
            &mut scratch.t[..n],
        );
        self.input.forward(x, x_stride, rows, r, w, false);
        h.copy_from_slice(r);
        kernels::activate_fast(self.activation, h);
        for lin in &self.hidden {
            lin.forward(h, w, rows, t, w, false);
            kernels::activate_fast(self.activation, t);
            if self.residual {
                kernels::add_assign(t, r);
            }
            h.copy_from_slice(t);
        }
        self.output.forward(h, w, rows, y, y_stride, false);
    }

    /// Bytes of the branch's parameters.
    pub fn bytes(&self) -> usize {
        self.input.bytes()
            + self.hidden.iter().map(Linear::bytes).sum::<usize>()
            + self.output.bytes()
    }
}

/// One post-norm transformer encoder layer (PyTorch `TransformerEncoderLayer`, GELU).
#[derive(Debug, Clone)]
pub struct Layer {
    /// Packed q, k, v projection (PyTorch `[3E, E]`, stored `[E, 3E]`) with bias `[3E]`.
    pub in_proj: Linear,
    /// `[E, E]` with bias.
    pub out_proj: Linear,
    /// `[nhid, E]` with bias.
    pub linear1: Linear,
    /// `[E, nhid]` with bias.
    pub linear2: Linear,
    /// LayerNorm after attention: weight, bias.
    pub norm1: (Vec<f32>, Vec<f32>),
    /// LayerNorm after the feed-forward block: weight, bias.
    pub norm2: (Vec<f32>, Vec<f32>),
}

/// A loaded OSWM. Build it with [`Model::from_safetensors`].
#[derive(Debug, Clone)]
pub struct Model {
    /// The configuration read from the file's metadata.
    pub config: ModelConfig,
    /// `encoder_x.state`, `encoder_x.action`, `encoder_y.state`, `encoder_y.reward`.
    pub encoders: [Branch; 4],
    /// Transformer layers.
    pub layers: Vec<Layer>,
    /// `decoder.state`, `decoder.reward`.
    pub decoders: [Branch; 2],
}

/// Scratch for one run of layers over `rows` tokens attending to `keys` key rows.
#[derive(Debug, Clone, Default)]
pub struct LayerScratch {
    pub(crate) qkv: Vec<f32>,
    pub(crate) attn: Vec<f32>,
    pub(crate) ffn: Vec<f32>,
    pub(crate) scores: Vec<f32>,
    pub(crate) keys_t: Vec<f32>,
}

impl LayerScratch {
    /// Grows the buffers for `rows` tokens and `keys` keys (allocates only when growing).
    pub fn reserve(&mut self, config: &ModelConfig, rows: usize, keys: usize, full: bool) {
        let e = config.emsize;
        grow(&mut self.qkv, rows * if full { 3 * e } else { e });
        grow(&mut self.attn, rows * e);
        grow(&mut self.ffn, rows * config.nhid);
        grow(&mut self.scores, rows * keys);
        if full {
            grow(&mut self.keys_t, config.head_dim() * keys);
        }
    }
}

impl Layer {
    /// After attention: `h = LN1(h + out_proj(attn)); h = LN2(h + FFN(h))`, the residual
    /// additions done by accumulating products into `h`.
    fn finish(&self, config: &ModelConfig, h: &mut [f32], rows: usize, s: &mut LayerScratch) {
        let (e, f) = (config.emsize, config.nhid);
        let eps = config.layer_norm_eps;
        self.out_proj
            .forward(&s.attn[..rows * e], e, rows, h, e, true);
        kernels::layer_norm_rows(h, &self.norm1.0, &self.norm1.1, eps);
        let ffn = &mut s.ffn[..rows * f];
        self.linear1.forward(h, e, rows, ffn, f, false);
        kernels::activate_fast(Activation::Gelu, ffn);
        self.linear2.forward(ffn, f, rows, h, e, true);
        kernels::layer_norm_rows(h, &self.norm2.0, &self.norm2.1, eps);
    }

    /// Attention of `rows` queries (`q`, row stride `q_stride`) of one head against keys
    /// stored transposed (`[d, keys]`) and values (`v`, row stride `v_stride`), written to
    /// the head's columns of `s.attn`.
    #[allow(clippy::too_many_arguments)]
    fn attend(
        config: &ModelConfig,
        head: usize,
        q: &[f32],
        q_stride: usize,
        keys_t: &[f32],
        v: &[f32],
        v_stride: usize,
        rows: usize,
        keys: usize,
        scores: &mut [f32],
        attn: &mut [f32],
    ) {
        let (e, d) = (config.emsize, config.head_dim());
        let scores = &mut scores[..rows * keys];
        let sq = Shape {
            rows,
            k: d,
            n: keys,
            x_stride: q_stride,
            w_stride: keys,
            y_stride: keys,
        };
        matmul(
            &q[head * d..],
            Weights::F32(keys_t),
            None,
            scores,
            sq,
            false,
        );
        kernels::softmax_rows(scores, keys, 1.0 / libm::sqrtf(d as f32));
        let sv = Shape {
            rows,
            k: keys,
            n: d,
            x_stride: keys,
            w_stride: v_stride,
            y_stride: e,
        };
        matmul(
            scores,
            Weights::F32(&v[head * d..]),
            None,
            &mut attn[head * d..],
            sv,
            false,
        );
    }

    /// Full layer over `rows` tokens whose first `keys` rows are the context: every token
    /// attends to the context tokens only (the PFN mask). `h` is updated in place and, if
    /// given, the context's keys (transposed per head, `[heads, d, keys]`) and values
    /// (`[keys, E]`) are stored.
    pub fn forward_full(
        &self,
        config: &ModelConfig,
        h: &mut [f32],
        rows: usize,
        keys: usize,
        s: &mut LayerScratch,
        mut kv_out: Option<(&mut [f32], &mut [f32])>,
    ) {
        let (e, d) = (config.emsize, config.head_dim());
        let qkv = &mut s.qkv[..rows * 3 * e];
        self.in_proj.forward(h, e, rows, qkv, 3 * e, false);
        for head in 0..config.nhead {
            let kt = &mut s.keys_t[..d * keys];
            for j in 0..keys {
                for c in 0..d {
                    kt[c * keys + j] = qkv[j * 3 * e + e + head * d + c];
                }
            }
            if let Some((k_out, _)) = kv_out.as_mut() {
                k_out[head * d * keys..(head + 1) * d * keys].copy_from_slice(kt);
            }
            Self::attend(
                config,
                head,
                qkv,
                3 * e,
                kt,
                &qkv[2 * e..],
                3 * e,
                rows,
                keys,
                &mut s.scores,
                &mut s.attn,
            );
        }
        if let Some((_, v_out)) = kv_out {
            for j in 0..keys {
                v_out[j * e..(j + 1) * e]
                    .copy_from_slice(&qkv[j * 3 * e + 2 * e..j * 3 * e + 3 * e]);
            }
        }
        self.finish(config, h, rows, s);
    }

    /// Layer for query tokens only, against the context's cached keys (`[heads, d, keys]`)
    /// and values (`[keys, E]`). Only the query third of the in-projection is computed:
    /// a query needs no key or value of its own.
    pub fn forward_cached(
        &self,
        config: &ModelConfig,
        h: &mut [f32],
        rows: usize,
        keys_t: &[f32],
        values: &[f32],
        keys: usize,
        s: &mut LayerScratch,
    ) {
        let (e, d) = (config.emsize, config.head_dim());
        let q = &mut s.qkv[..rows * e];
        self.in_proj.forward_cols(0, e, h, e, rows, q, e, false);
        for head in 0..config.nhead {
            let kt = &keys_t[head * d * keys..(head + 1) * d * keys];
            Self::attend(
                config,
                head,
                q,
                e,
                kt,
                values,
                e,
                rows,
                keys,
                &mut s.scores,
                &mut s.attn,
            );
        }
        self.finish(config, h, rows, s);
    }

    /// Bytes of parameters a query reads: the q third of the in-projection, the rest whole.
    pub fn query_bytes(&self, config: &ModelConfig) -> usize {
        let e = config.emsize;
        let inproj = self.in_proj.weight_t.bytes() / 3 + 4 * e;
        inproj + self.out_proj.bytes() + self.linear1.bytes() + self.linear2.bytes() + 16 * e
    }
}

impl Model {
    /// Widest branch hidden layer of the model (for scratch sizing).
    pub fn max_branch_width(&self) -> usize {
        self.config.encoder.width.max(self.config.decoder.width)
    }

    /// Writes the token embeddings of `rows` normalised rows: `enc_x(x)` always, plus
    /// `enc_y(y)` where `y` is given (context tokens). `x` and `y` are `[rows, features]`;
    /// `h` is `[rows, E]`, laid out `[state, action, next_state, reward]` quarters.
    pub fn embed(
        &self,
        x: &[f32],
        y: Option<&[f32]>,
        rows: usize,
        h: &mut [f32],
        scratch: &mut BranchScratch,
    ) {
        let c = &self.config;
        let (f, e, q, ms) = (c.features(), c.emsize, c.quarter(), c.max_state_dims);
        self.encoders[0].forward(x, f, rows, h, e, scratch);
        self.encoders[1].forward(&x[ms..], f, rows, &mut h[q..], e, scratch);
        match y {
            Some(y) => {
                self.encoders[2].forward(y, f, rows, &mut h[2 * q..], e, scratch);
                self.encoders[3].forward(
                    &y[c.reward_feature()..],
                    f,
                    rows,
                    &mut h[3 * q..],
                    e,
                    scratch,
                );
            }
            None => {
                for r in 0..rows {
                    h[r * e + 2 * q..(r + 1) * e]
                        .iter_mut()
                        .for_each(|v| *v = 0.0);
                }
            }
        }
    }

    /// Decodes `rows` final hidden states into `[rows, features]` normalised predictions:
    /// `[state(max_state_dims), 0.., reward]`.
    pub fn decode(&self, h: &[f32], rows: usize, out: &mut [f32], scratch: &mut BranchScratch) {
        let c = &self.config;
        let (f, e) = (c.features(), c.emsize);
        out[..rows * f].iter_mut().for_each(|v| *v = 0.0);
        self.decoders[0].forward(h, e, rows, out, f, scratch);
        self.decoders[1].forward(h, e, rows, &mut out[c.reward_feature()..], f, scratch);
    }

    /// Bytes of parameters one query reads: the `x` encoders, every layer's query path
    /// (not the key and value projections) and the decoders.
    pub fn query_parameter_bytes(&self) -> usize {
        self.encoders[0].bytes()
            + self.encoders[1].bytes()
            + self
                .layers
                .iter()
                .map(|l| l.query_bytes(&self.config))
                .sum::<usize>()
            + self.decoders.iter().map(Branch::bytes).sum::<usize>()
    }

    /// Builds an all-zero model of a configuration; the loader fills it.
    pub(crate) fn zeros(config: ModelConfig) -> Self {
        let lin = |inp: usize, out: usize, bias: bool| Linear {
            weight_t: Storage::F32(alloc::vec![0.0; inp * out]),
            bias: if bias {
                Some(alloc::vec![0.0; out])
            } else {
                None
            },
            inp,
            out,
        };
        let branch = |inp: usize, out: usize, b: &BranchConfig| Branch {
            input: lin(inp, b.width, b.bias),
            hidden: (0..b.depth)
                .map(|_| lin(b.width, b.width, b.bias))
                .collect(),
            output: lin(b.width, out, b.bias),
            activation: b.activation,
            residual: b.residual,
        };
        let ei = config.encoder_inputs();
        let q = config.quarter();
        let e = config.emsize;
        let encoders = [0, 1, 2, 3].map(|i| branch(ei[i], q, &config.encoder));
        let dout = config.decoder_outputs();
        let decoders = [
            branch(e, dout[0], &config.decoder),
            branch(e, dout[1], &config.decoder),
        ];
        let layers = (0..config.nlayers)
            .map(|_| Layer {
                in_proj: lin(e, 3 * e, true),
                out_proj: lin(e, e, true),
                linear1: lin(e, config.nhid, true),
                linear2: lin(config.nhid, e, true),
                norm1: (alloc::vec![1.0; e], alloc::vec![0.0; e]),
                norm2: (alloc::vec![1.0; e], alloc::vec![0.0; e]),
            })
            .collect();
        Model {
            config,
            encoders,
            layers,
            decoders,
        }
    }

    /// The parameter named `name` in the format, if the model has it.
    pub(crate) fn parameter_mut(&mut self, name: &str) -> Option<Parameter<'_>> {
        fn in_branch<'a>(b: &'a mut Branch, rest: &str) -> Option<Parameter<'a>> {
            let (module, field) = rest.rsplit_once('.')?;
            let lin = match module {
                "input" => &mut b.input,
                "output" => &mut b.output,
                m => {
                    let i: usize = m.strip_prefix("hidden.")?.parse().ok()?;
                    b.hidden.get_mut(i)?
                }
            };
            linear_field(lin, field)
        }
        fn linear_field<'a>(lin: &'a mut Linear, field: &str) -> Option<Parameter<'a>> {
            match field {
                "weight" => Some(Parameter::Matrix(&mut lin.weight_t)),
                "bias" => lin.bias.as_mut().map(Parameter::Vector),
                _ => None,
            }
        }
        for (i, p) in crate::config::ENCODER_BRANCHES.iter().enumerate() {
            if let Some(rest) = name.strip_prefix(p).and_then(|r| r.strip_prefix('.')) {
                return in_branch(&mut self.encoders[i], rest);
            }
        }
        for (i, p) in crate::config::DECODER_BRANCHES.iter().enumerate() {
            if let Some(rest) = name.strip_prefix(p).and_then(|r| r.strip_prefix('.')) {
                return in_branch(&mut self.decoders[i], rest);
            }
        }
        let rest = name.strip_prefix("transformer.layers.")?;
        let (idx, field) = rest.split_once('.')?;
        let layer = self.layers.get_mut(idx.parse::<usize>().ok()?)?;
        match field {
            "self_attn.in_proj_weight" => linear_field(&mut layer.in_proj, "weight"),
            "self_attn.in_proj_bias" => linear_field(&mut layer.in_proj, "bias"),
            "self_attn.out_proj.weight" => linear_field(&mut layer.out_proj, "weight"),
            "self_attn.out_proj.bias" => linear_field(&mut layer.out_proj, "bias"),
            "linear1.weight" => linear_field(&mut layer.linear1, "weight"),
            "linear1.bias" => linear_field(&mut layer.linear1, "bias"),
            "linear2.weight" => linear_field(&mut layer.linear2, "weight"),
            "linear2.bias" => linear_field(&mut layer.linear2, "bias"),
            "norm1.weight" => Some(Parameter::Vector(&mut layer.norm1.0)),
            "norm1.bias" => Some(Parameter::Vector(&mut layer.norm1.1)),
            "norm2.weight" => Some(Parameter::Vector(&mut layer.norm2.0)),
            "norm2.bias" => Some(Parameter::Vector(&mut layer.norm2.1)),
            _ => None,
        }
    }
}

/// Where the loader puts one tensor.
pub(crate) enum Parameter<'a> {
    /// A Linear weight, stored transposed.
    Matrix(&'a mut Storage),
    /// A bias or LayerNorm vector.
    Vector(&'a mut Vec<f32>),
}
