//! The frozen model: weights in f32, grouped into the modules of SPEC §3.

use crate::config::{Activation, BranchConfig, ModelConfig};
use crate::kernels;
use alloc::vec::Vec;

/// A PyTorch `Linear`: `weight` row-major `[out, inp]`, optional `bias` `[out]`.
#[derive(Debug, Clone)]
pub struct Linear {
    /// Row-major `[out, inp]`.
    pub weight: Vec<f32>,
    /// `[out]`, absent where the configuration says no bias.
    pub bias: Option<Vec<f32>>,
    /// Input features.
    pub inp: usize,
    /// Output features.
    pub out: usize,
}

impl Linear {
    /// `y[r] = W x[r] + b` for `rows` rows; `x` rows `x_stride` apart, `y` rows `y_stride` apart.
    pub fn forward(&self, x: &[f32], x_stride: usize, rows: usize, y: &mut [f32], y_stride: usize) {
        for r in 0..rows {
            let xr = &x[r * x_stride..r * x_stride + self.inp];
            let yr = &mut y[r * y_stride..r * y_stride + self.out];
            for (o, yo) in yr.iter_mut().enumerate() {
                let b = self.bias.as_ref().map_or(0.0, |b| b[o]);
                *yo = b + kernels::dot(xr, &self.weight[o * self.inp..(o + 1) * self.inp]);
            }
        }
    }
}

/// Scratch rows for [`Branch::forward`]: three `[rows, width]` buffers.
#[derive(Debug, Clone, Default)]
pub struct BranchScratch {
    r: Vec<f32>,
    h: Vec<f32>,
    t: Vec<f32>,
}

impl BranchScratch {
    /// Grows the buffers to hold `rows` rows of `width` (allocates only when growing).
    pub fn reserve(&mut self, rows: usize, width: usize) {
        let n = rows * width;
        for b in [&mut self.r, &mut self.h, &mut self.t] {
            if b.len() < n {
                b.resize(n, 0.0);
            }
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
        self.input.forward(x, x_stride, rows, r, w);
        h.copy_from_slice(r);
        kernels::activate(self.activation, h);
        for lin in &self.hidden {
            lin.forward(h, w, rows, t, w);
            kernels::activate(self.activation, t);
            if self.residual {
                kernels::add_assign(t, r);
            }
            h.copy_from_slice(t);
        }
        self.output.forward(h, w, rows, y, y_stride);
    }
}

/// One post-norm transformer encoder layer (PyTorch `TransformerEncoderLayer`, GELU).
#[derive(Debug, Clone)]
pub struct Layer {
    /// Packed q, k, v projection `[3E, E]` with bias `[3E]`.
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
    pub(crate) tmp: Vec<f32>,
    pub(crate) ffn: Vec<f32>,
    pub(crate) scores: Vec<f32>,
}

impl LayerScratch {
    /// Grows the buffers for `rows` tokens and `keys` keys (allocates only when growing).
    pub fn reserve(&mut self, config: &ModelConfig, rows: usize, keys: usize) {
        let e = config.emsize;
        let grow = |b: &mut Vec<f32>, n: usize| {
            if b.len() < n {
                b.resize(n, 0.0)
            }
        };
        grow(&mut self.qkv, rows * 3 * e);
        grow(&mut self.attn, rows * e);
        grow(&mut self.tmp, rows * e);
        grow(&mut self.ffn, rows * config.nhid);
        grow(&mut self.scores, keys);
    }
}

impl Layer {
    /// The part of a layer after attention: `h = LN1(h + out_proj(attn)); h = LN2(h + FFN(h))`.
    fn finish(&self, config: &ModelConfig, h: &mut [f32], rows: usize, s: &mut LayerScratch) {
        let e = config.emsize;
        let eps = config.layer_norm_eps;
        let tmp = &mut s.tmp[..rows * e];
        self.out_proj.forward(&s.attn[..rows * e], e, rows, tmp, e);
        kernels::add_assign(h, tmp);
        kernels::layer_norm(h, &self.norm1.0, &self.norm1.1, eps);
        let f = config.nhid;
        let ffn = &mut s.ffn[..rows * f];
        self.linear1.forward(h, e, rows, ffn, f);
        kernels::activate(Activation::Gelu, ffn);
        self.linear2.forward(ffn, f, rows, tmp, e);
        kernels::add_assign(h, tmp);
        kernels::layer_norm(h, &self.norm2.0, &self.norm2.1, eps);
    }

    /// Full layer over `rows` tokens whose first `keys` rows are the context: every token
    /// attends to the context tokens only (the PFN mask). Returns nothing; `h` is updated in
    /// place and, if given, the context's keys and values (`[keys, E]` each) are stored.
    pub fn forward_full(
        &self,
        config: &ModelConfig,
        h: &mut [f32],
        rows: usize,
        keys: usize,
        s: &mut LayerScratch,
        kv_out: Option<(&mut [f32], &mut [f32])>,
    ) {
        let e = config.emsize;
        let qkv = &mut s.qkv[..rows * 3 * e];
        self.in_proj.forward(h, e, rows, qkv, 3 * e);
        let d = config.head_dim();
        let scale = 1.0 / libm::sqrtf(d as f32);
        let attn = &mut s.attn[..rows * e];
        for head in 0..config.nhead {
            kernels::attention_head(
                &qkv[..],
                3 * e,
                &qkv[e..],
                &qkv[2 * e..],
                3 * e,
                rows,
                keys,
                head * d,
                d,
                scale,
                &mut s.scores,
                attn,
                e,
            );
        }
        if let Some((k, v)) = kv_out {
            for j in 0..keys {
                k[j * e..(j + 1) * e].copy_from_slice(&qkv[j * 3 * e + e..j * 3 * e + 2 * e]);
                v[j * e..(j + 1) * e].copy_from_slice(&qkv[j * 3 * e + 2 * e..j * 3 * e + 3 * e]);
            }
        }
        self.finish(config, h, rows, s);
    }

    /// Layer for query tokens only, against cached context keys and values (`[keys, E]`).
    /// Only the query third of the in-projection is computed: a query needs no key or value.
    pub fn forward_cached(
        &self,
        config: &ModelConfig,
        h: &mut [f32],
        rows: usize,
        k: &[f32],
        v: &[f32],
        keys: usize,
        s: &mut LayerScratch,
    ) {
        let e = config.emsize;
        let q = &mut s.qkv[..rows * e];
        for r in 0..rows {
            let hr = &h[r * e..(r + 1) * e];
            let bias = self.in_proj.bias.as_deref();
            for (o, qo) in q[r * e..(r + 1) * e].iter_mut().enumerate() {
                let b = bias.map_or(0.0, |b| b[o]);
                *qo = b + kernels::dot(hr, &self.in_proj.weight[o * e..(o + 1) * e]);
            }
        }
        let d = config.head_dim();
        let scale = 1.0 / libm::sqrtf(d as f32);
        let attn = &mut s.attn[..rows * e];
        for head in 0..config.nhead {
            kernels::attention_head(
                q,
                e,
                k,
                v,
                e,
                rows,
                keys,
                head * d,
                d,
                scale,
                &mut s.scores,
                attn,
                e,
            );
        }
        self.finish(config, h, rows, s);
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

    /// Builds an un-initialised (all-zero) model of a configuration; used by the loader.
    pub(crate) fn zeros(config: ModelConfig) -> Self {
        let lin = |inp: usize, out: usize, bias: bool| Linear {
            weight: alloc::vec![0.0; inp * out],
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
        let encoders = [
            branch(ei[0], q, &config.encoder),
            branch(ei[1], q, &config.encoder),
            branch(ei[2], q, &config.encoder),
            branch(ei[3], q, &config.encoder),
        ];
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

    /// The storage of the tensor named `name` in the format, if the model has it.
    pub(crate) fn tensor_mut(&mut self, name: &str) -> Option<&mut Vec<f32>> {
        fn in_branch<'a>(b: &'a mut Branch, rest: &str) -> Option<&'a mut Vec<f32>> {
            let (module, field) = rest.rsplit_once('.')?;
            let lin = match module {
                "input" => &mut b.input,
                "output" => &mut b.output,
                m => {
                    let i: usize = m.strip_prefix("hidden.")?.parse().ok()?;
                    b.hidden.get_mut(i)?
                }
            };
            match field {
                "weight" => Some(&mut lin.weight),
                "bias" => lin.bias.as_mut(),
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
        Some(match field {
            "self_attn.in_proj_weight" => &mut layer.in_proj.weight,
            "self_attn.in_proj_bias" => layer.in_proj.bias.as_mut()?,
            "self_attn.out_proj.weight" => &mut layer.out_proj.weight,
            "self_attn.out_proj.bias" => layer.out_proj.bias.as_mut()?,
            "linear1.weight" => &mut layer.linear1.weight,
            "linear1.bias" => layer.linear1.bias.as_mut()?,
            "linear2.weight" => &mut layer.linear2.weight,
            "linear2.bias" => layer.linear2.bias.as_mut()?,
            "norm1.weight" => &mut layer.norm1.0,
            "norm1.bias" => &mut layer.norm1.1,
            "norm2.weight" => &mut layer.norm2.0,
            "norm2.bias" => &mut layer.norm2.1,
            _ => return None,
        })
    }
}
