//! The frozen model: weights grouped into the modules of docs/design.md §3, stored input-major for
//! the kernels of [`crate::matmul`], in f32 or (for f16 files) f16.

use crate::config::{Activation, BranchConfig, ModelConfig};
use crate::kernels;
use crate::kv_cache::{self, head_keys_len, head_values_len, KvSlices};
use crate::matmul::{matmul, Out, Packed, Rows, WeightDtype, Weights};
use alloc::vec::Vec;

/// A PyTorch `Linear` with its weight transposed to `[inp, out]` and packed for the
/// kernels ([`crate::matmul`]).
#[derive(Debug, Clone)]
pub struct Linear {
    /// PyTorch's `[out, inp]` weight as a packed `[inp, out]` matrix.
    pub weight: Packed,
    /// `[out]`, absent where the configuration says no bias.
    pub bias: Option<Vec<f32>>,
    /// Input features.
    pub inp: usize,
    /// Output features.
    pub out: usize,
}

impl Linear {
    /// `y[r] = W x[r] + b` for every row of `x` (added to `y` where it accumulates).
    pub fn forward(&self, x: Rows, y: Out) {
        matmul(x, self.weight.view(), self.bias.as_deref(), y);
    }

    /// Bytes of weights and bias.
    pub fn bytes(&self) -> usize {
        self.weight.bytes() + self.bias.as_ref().map_or(0, |b| 4 * b.len())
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

/// One encoder or decoder branch (docs/design.md §3, "cat" type).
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
        self.input
            .forward(Rows::new(x, x_stride, rows), Out::write(r, w));
        h.copy_from_slice(r);
        kernels::activate_fast(self.activation, h);
        for lin in &self.hidden {
            lin.forward(Rows::new(h, w, rows), Out::write(t, w));
            kernels::activate_fast(self.activation, t);
            if self.residual {
                kernels::add_assign(t, r);
            }
            h.copy_from_slice(t);
        }
        self.output
            .forward(Rows::new(h, w, rows), Out::write(y, y_stride));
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
    /// The query third of PyTorch's packed `in_proj_weight` / `in_proj_bias`.
    pub q_proj: Linear,
    /// The key third.
    pub k_proj: Linear,
    /// The value third.
    pub v_proj: Linear,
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
    /// The storage type of the weight matrices.
    pub weight_dtype: WeightDtype,
    /// Whether the context cache holds f16 (true for models loaded from f16 or int8 files,
    /// so their step streams half the cache bytes too).
    pub half_cache: bool,
    /// A 64-bit hash of the file the model was loaded from: contexts remember the model
    /// that encoded them by it, so a context never runs with other weights of the same
    /// shape.
    pub fingerprint: u64,
}

/// The fingerprint of a model file's bytes: a multiply-xor hash over 8-byte words (not
/// cryptographic; it tells models apart, it does not resist forgery).
pub fn fingerprint(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325 ^ bytes.len() as u64;
    let mut words = bytes.chunks_exact(8);
    for w in &mut words {
        let v = u64::from_le_bytes([w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7]]);
        h = (h ^ v).wrapping_mul(0x0000_0100_0000_01b3).rotate_left(29);
    }
    for b in words.remainder() {
        h = (h ^ *b as u64).wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Scratch for one run of layers over `rows` tokens attending to `keys` key rows.
#[derive(Debug, Clone, Default)]
pub struct LayerScratch {
    pub(crate) q: Vec<f32>,
    pub(crate) k: Vec<f32>,
    pub(crate) v: Vec<f32>,
    pub(crate) attn: Vec<f32>,
    pub(crate) ffn: Vec<f32>,
    pub(crate) scores: Vec<f32>,
    pub(crate) keys_t: Vec<f32>,
    pub(crate) values_p: Vec<f32>,
}

/// Query rows whose attention scores are held at once (`[tile, keys]` floats).
pub const ATTENTION_ROW_TILE: usize = 256;

impl LayerScratch {
    /// Grows the buffers for `rows` tokens and `keys` keys (allocates only when growing);
    /// `full` also sizes the key and value projections of a full forward.
    pub fn reserve(&mut self, config: &ModelConfig, rows: usize, keys: usize, full: bool) {
        let lens = Self::lens(config, rows, keys, full);
        let bufs = [
            &mut self.q,
            &mut self.attn,
            &mut self.ffn,
            &mut self.scores,
            &mut self.k,
            &mut self.v,
            &mut self.keys_t,
            &mut self.values_p,
        ];
        for (b, n) in bufs.into_iter().zip(lens) {
            grow(b, n);
        }
    }

    /// The f32 elements [`LayerScratch::reserve`] gives each buffer, in field order
    /// (`q`, `attn`, `ffn`, `scores`, then `k`, `v`, `keys_t`, `values_p`, 0 unless
    /// `full`): the one formula that the memory budget ([`crate::budget()`]) reads too.
    pub fn lens(config: &ModelConfig, rows: usize, keys: usize, full: bool) -> [usize; 8] {
        let e = config.emsize;
        let full_only = |n: usize| if full { n } else { 0 };
        [
            rows * e,
            rows * e,
            rows * config.nhid,
            rows.min(ATTENTION_ROW_TILE) * keys,
            full_only(keys * e),
            full_only(keys * e),
            full_only(head_keys_len(config, keys)),
            full_only(head_values_len(config, keys)),
        ]
    }
}

impl Layer {
    /// After attention: `h = LN1(h + out_proj(attn)); h = LN2(h + FFN(h))`, the residual
    /// additions done by accumulating products into `h`.
    fn finish(&self, config: &ModelConfig, h: &mut [f32], rows: usize, s: &mut LayerScratch) {
        let (e, f) = (config.emsize, config.nhid);
        let eps = config.layer_norm_eps;
        self.out_proj
            .forward(Rows::new(&s.attn[..rows * e], e, rows), Out::add(h, e));
        kernels::layer_norm_rows(h, &self.norm1.0, &self.norm1.1, eps);
        let ffn = &mut s.ffn[..rows * f];
        self.linear1
            .forward(Rows::new(h, e, rows), Out::write(ffn, f));
        kernels::activate_fast(Activation::Gelu, ffn);
        self.linear2
            .forward(Rows::new(ffn, f, rows), Out::add(h, e));
        kernels::layer_norm_rows(h, &self.norm2.0, &self.norm2.1, eps);
    }

    /// Attention of the rows of `q` (the head's columns from `head * d`) against one head's
    /// packed transposed keys `[d, keys]` and packed values `[keys, d]`, written to the
    /// head's columns of `attn`.
    fn attend(
        config: &ModelConfig,
        head: usize,
        q: Rows,
        (kt, vp): (Weights, Weights),
        scores: &mut [f32],
        attn: &mut [f32],
    ) {
        let (e, d) = (config.emsize, config.head_dim());
        let keys = kt.cols();
        // Row tiles: each row's softmax spans all keys but no other row, so a tile of rows
        // at a time gives the same result with scores of [ATTENTION_ROW_TILE, keys], memory
        // linear in the context length (a context of 100,000 transitions would need 40 GB
        // of [n, n] scores).
        for r0 in (0..q.rows).step_by(ATTENTION_ROW_TILE) {
            let tile = ATTENTION_ROW_TILE.min(q.rows - r0);
            let scores = &mut scores[..tile * keys];
            let q_tile = Rows::new(&q.data[r0 * q.stride + head * d..], q.stride, tile);
            matmul(q_tile, kt, None, Out::write(scores, keys));
            let mut inv_sums = [0.0f32; ATTENTION_ROW_TILE];
            let inv_sums = &mut inv_sums[..tile];
            kernels::softmax_numerators(scores, keys, 1.0 / libm::sqrtf(d as f32), inv_sums);
            let out = &mut attn[r0 * e + head * d..];
            matmul(Rows::new(scores, keys, tile), vp, None, Out::write(out, e));
            // The softmax's division, on the [tile, d] product instead of the scores.
            for (r, inv) in inv_sums.iter().enumerate() {
                out[r * e..r * e + d].iter_mut().for_each(|v| *v *= inv);
            }
        }
    }

    /// Full layer over `rows` tokens whose first `keys` rows are the context: every token
    /// attends to the context tokens only (the PFN mask). `h` is updated in place and, if
    /// given, the context's keys (per head, transposed and packed, [`head_keys_len`]
    /// each) and values (per head, packed, [`head_values_len`] each) are stored. With
    /// `half_cache` (f16 models) keys and values are rounded to f16, as the cache keeps them.
    pub fn forward_full(
        &self,
        config: &ModelConfig,
        h: &mut [f32],
        (rows, keys): (usize, usize),
        half_cache: bool,
        s: &mut LayerScratch,
        mut kv_out: Option<(&mut [f32], &mut [f32])>,
    ) {
        let (e, d) = (config.emsize, config.head_dim());
        let (kl, vl) = (head_keys_len(config, keys), head_values_len(config, keys));
        self.q_proj
            .forward(Rows::new(h, e, rows), Out::write(&mut s.q[..rows * e], e));
        self.k_proj
            .forward(Rows::new(h, e, keys), Out::write(&mut s.k[..keys * e], e));
        self.v_proj
            .forward(Rows::new(h, e, keys), Out::write(&mut s.v[..keys * e], e));
        for head in 0..config.nhead {
            let (kt, vp) = (&mut s.keys_t[..kl], &mut s.values_p[..vl]);
            kv_cache::pack_head(config, (head, keys), (&s.k, &s.v), (kt, vp), half_cache);
            if let Some((k_out, v_out)) = kv_out.as_mut() {
                k_out[head * kl..(head + 1) * kl].copy_from_slice(&s.keys_t[..kl]);
                v_out[head * vl..(head + 1) * vl].copy_from_slice(&s.values_p[..vl]);
            }
            let kt = Weights::F32 {
                data: &s.keys_t[..kl],
                k: d,
                n: keys,
            };
            let vp = Weights::F32 {
                data: &s.values_p[..vl],
                k: keys,
                n: d,
            };
            let q = Rows::new(&s.q, e, rows);
            Self::attend(config, head, q, (kt, vp), &mut s.scores, &mut s.attn);
        }
        self.finish(config, h, rows, s);
    }

    /// Layer for query tokens only, against the context's cached keys and values (laid
    /// out as [`Layer::forward_full`] stores them). A query needs no key or value of its
    /// own, so only the query projection runs.
    pub fn forward_cached(
        &self,
        config: &ModelConfig,
        h: &mut [f32],
        rows: usize,
        kv: KvSlices<'_>,
        keys: usize,
        s: &mut LayerScratch,
    ) {
        let e = config.emsize;
        self.q_proj
            .forward(Rows::new(h, e, rows), Out::write(&mut s.q[..rows * e], e));
        for head in 0..config.nhead {
            let (kt, vp) = kv.head(config, head, keys);
            let q = Rows::new(&s.q, e, rows);
            Self::attend(config, head, q, (kt, vp), &mut s.scores, &mut s.attn);
        }
        self.finish(config, h, rows, s);
    }

    /// Bytes of parameters a query reads (not the key and value projections).
    pub fn query_bytes(&self, config: &ModelConfig) -> usize {
        self.q_proj.bytes()
            + self.out_proj.bytes()
            + self.linear1.bytes()
            + self.linear2.bytes()
            + 16 * config.emsize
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
            weight: Packed::new(inp, out, &alloc::vec![0.0; inp * out], false),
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
                q_proj: lin(e, e, true),
                k_proj: lin(e, e, true),
                v_proj: lin(e, e, true),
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
            weight_dtype: WeightDtype::F32,
            half_cache: false,
            fingerprint: 0,
        }
    }

    /// Where tensor `index` of [`ModelConfig::tensor_layout`] goes, by its position in
    /// that order (branches, then layers of 12 tensors, then the decoders), so that no
    /// name is parsed back; `None` past the end.
    pub(crate) fn parameter_at(&mut self, index: usize) -> Option<Parameter<'_>> {
        /// Tensor `j` of a branch: its Linears in order, each weight then (with biases)
        /// bias.
        fn in_branch(b: &mut Branch, j: usize, bias: bool) -> Option<Parameter<'_>> {
            let per = 1 + bias as usize;
            let (k, is_bias) = (j / per, j % per == 1);
            let depth = b.hidden.len();
            let lin = match k {
                0 => &mut b.input,
                k if k <= depth => &mut b.hidden[k - 1],
                k if k == depth + 1 => &mut b.output,
                _ => return None,
            };
            if is_bias {
                lin.bias.as_mut().map(Parameter::Vector)
            } else {
                Some(Parameter::Matrix(&mut lin.weight))
            }
        }
        let c = self.config;
        let per_branch = |b: &BranchConfig| (b.depth + 2) * (1 + b.bias as usize);
        let (enc, dec) = (per_branch(&c.encoder), per_branch(&c.decoder));
        let mut i = index;
        if i < 4 * enc {
            return in_branch(&mut self.encoders[i / enc], i % enc, c.encoder.bias);
        }
        i -= 4 * enc;
        if i < 12 * c.nlayers {
            let layer = &mut self.layers[i / 12];
            return Some(match i % 12 {
                0 => Parameter::InProjWeight(layer),
                1 => Parameter::InProjBias(layer),
                2 => Parameter::Matrix(&mut layer.out_proj.weight),
                3 => Parameter::Vector(layer.out_proj.bias.as_mut()?),
                4 => Parameter::Matrix(&mut layer.linear1.weight),
                5 => Parameter::Vector(layer.linear1.bias.as_mut()?),
                6 => Parameter::Matrix(&mut layer.linear2.weight),
                7 => Parameter::Vector(layer.linear2.bias.as_mut()?),
                8 => Parameter::Vector(&mut layer.norm1.0),
                9 => Parameter::Vector(&mut layer.norm1.1),
                10 => Parameter::Vector(&mut layer.norm2.0),
                _ => Parameter::Vector(&mut layer.norm2.1),
            });
        }
        i -= 12 * c.nlayers;
        if i < 2 * dec {
            return in_branch(&mut self.decoders[i / dec], i % dec, c.decoder.bias);
        }
        None
    }
}

/// Where the loader puts one tensor.
pub(crate) enum Parameter<'a> {
    /// A Linear weight, stored transposed and packed.
    Matrix(&'a mut Packed),
    /// PyTorch's packed `[3E, E]` q, k, v weight, split into three Linears.
    InProjWeight(&'a mut Layer),
    /// PyTorch's packed `[3E]` q, k, v bias.
    InProjBias(&'a mut Layer),
    /// A bias or LayerNorm vector.
    Vector(&'a mut Vec<f32>),
}
