//! The OSWM of SPEC §3 in the training layout, with hand-written forward and backward
//! passes (llm.c style) over one flat parameter vector.
//!
//! A sequence of `T` tokens is cut at the eval position `P`: tokens `0..P` are the context
//! (`enc_x(x) + enc_y(y)`), tokens `P..T` the queries (`enc_x(x)`). Every token attends to
//! the context tokens only, so the attention of a layer is `softmax(Q K_ctx^T / sqrt d) V_ctx`.
//! The loss is the MSE over all output features of the query tokens.
//!
//! Attention is computed a tile of [`Network::query_tile`] query rows at a time (flash-attention
//! style, the key dimension left whole since the context is at most a few thousand
//! tokens): the forward pass keeps only each row's log-sum-exp, and the backward pass
//! recomputes the tile's scores from Q and K, so no `[t, P]` probability matrix outlives
//! its tile.
//!
//! Every matrix product runs on [`Network::matmul`]'s path: f32, or bf16 inputs with f32
//! accumulation (parameters, gradients and optimiser state stay f32 either way).

use crate::matmul::{m, mt, MatmulPath, Rhs};
use oswm_infer::config::{Activation, BranchConfig, ModelConfig, TensorSpec};
use oswm_infer::kernels::sigmoid;
use rayon::prelude::*;

/// Query rows per attention tile by default: the tile's scores are `[QUERY_TILE, P]` f32
/// (400 KB at P = 800).
pub const QUERY_TILE: usize = 128;

/// The parameters ready for the products of one step: each Linear's weight prepared as
/// the right-hand operand of its forward product (`W^T`) and of its input gradient (`W`),
/// once for all the sequences of a batch ([`Network::prepare`]).
pub struct Prepared<'a> {
    p: &'a [f32],
    mm: MatmulPath,
    /// By [`Lin::id`]: `W^T` `[inp, out]`.
    fwd: Vec<Rhs<'a>>,
    /// By [`Lin::id`]: `W` `[out, inp]`.
    bwd: Vec<Rhs<'a>>,
}

/// Offsets of one Linear in the parameter vector.
#[derive(Debug, Clone)]
struct Lin {
    /// Its place among the network's Linears, in layout order.
    id: usize,
    w: usize,
    b: Option<usize>,
    inp: usize,
    out: usize,
}

#[derive(Debug, Clone)]
struct BranchIx {
    input: Lin,
    hidden: Vec<Lin>,
    output: Lin,
    act: Activation,
    residual: bool,
}

#[derive(Debug, Clone)]
struct LayerIx {
    in_proj: Lin,
    out_proj: Lin,
    linear1: Lin,
    linear2: Lin,
    norm1: (usize, usize),
    norm2: (usize, usize),
}

/// The network's structure: where each tensor lives in the flat parameter vector.
#[derive(Debug, Clone)]
pub struct Network {
    /// The configuration.
    pub config: ModelConfig,
    /// The tensors in storage order, with [`Network::offsets`].
    pub layout: Vec<TensorSpec>,
    /// Start of each tensor of `layout` in the parameter vector.
    pub offsets: Vec<usize>,
    /// Total parameters.
    pub n_params: usize,
    /// The path every matrix product takes ([`MatmulPath::F32`] unless set).
    pub matmul: MatmulPath,
    /// Query rows per attention tile ([`QUERY_TILE`] unless set; tests set it small so
    /// that a short sequence spans several tiles).
    pub query_tile: usize,
    encoders: [BranchIx; 4],
    layers: Vec<LayerIx>,
    decoders: [BranchIx; 2],
    /// Every Linear, by [`Lin::id`].
    linears: Vec<Lin>,
}

/// What the forward pass keeps of one branch for the backward pass.
#[derive(Debug, Clone, Default)]
struct BranchCache {
    r: Vec<f32>,
    pre: Vec<Vec<f32>>,
    hs: Vec<Vec<f32>>,
}

#[derive(Debug, Clone, Default)]
struct LayerCache {
    h_in: Vec<f32>,
    qkv: Vec<f32>,
    /// `[nhead, t]`: log-sum-exp of each query row's scaled scores.
    lse: Vec<f32>,
    attn: Vec<f32>,
    h1: Vec<f32>,
    xhat1: Vec<f32>,
    rstd1: Vec<f32>,
    f: Vec<f32>,
    g: Vec<f32>,
    xhat2: Vec<f32>,
    rstd2: Vec<f32>,
}

/// Everything the backward pass of one sequence needs.
#[derive(Debug, Clone, Default)]
pub struct SequenceCache {
    enc: [BranchCache; 4],
    layers: Vec<LayerCache>,
    dec: [BranchCache; 2],
    h_final: Vec<f32>,
}

fn act_fwd(act: Activation, v: &mut [f32]) {
    oswm_infer::kernels::activate(act, v)
}

/// `d *= act'(pre)` element-wise.
fn act_bwd(act: Activation, pre: &[f32], d: &mut [f32]) {
    if act == Activation::Gelu {
        return crate::simd::gelu_backward(pre, d);
    }
    for (g, &x) in d.iter_mut().zip(pre) {
        let dydx = match act {
            Activation::Gelu => unreachable!("handled above"),
            Activation::Sigmoid => {
                let s = sigmoid(x);
                s * (1.0 - s)
            }
            Activation::Tanh => {
                let t = x.tanh();
                1.0 - t * t
            }
            Activation::Relu => {
                if x > 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
        };
        *g *= dydx;
    }
}

fn lin_fwd(w: &Prepared, l: &Lin, x: &[f32], ldx: usize, rows: usize, y: &mut [f32], ldy: usize) {
    let p = w.p;
    w.mm.matmul_rhs(y, ldy, m(x, ldx), &w.fwd[l.id], rows, false);
    if let Some(b) = l.b {
        let bias = &p[b..b + l.out];
        for r in 0..rows {
            for (v, bb) in y[r * ldy..r * ldy + l.out].iter_mut().zip(bias) {
                *v += bb;
            }
        }
    }
}

/// Accumulates the weight and bias gradients of a Linear and, if asked, writes (or adds
/// into) the input gradient.
fn lin_bwd(
    w: &Prepared,
    g: &mut [f32],
    l: &Lin,
    x: &[f32],
    ldx: usize,
    rows: usize,
    dy: &[f32],
    ldy: usize,
    dx: Option<(&mut [f32], usize, bool)>,
) {
    w.mm.matmul(
        &mut g[l.w..l.w + l.out * l.inp],
        l.inp,
        mt(dy, ldy),
        m(x, ldx),
        l.out,
        l.inp,
        rows,
        true,
    );
    if let Some(b) = l.b {
        let gb = &mut g[b..b + l.out];
        for r in 0..rows {
            for (v, d) in gb.iter_mut().zip(&dy[r * ldy..r * ldy + l.out]) {
                *v += d;
            }
        }
    }
    if let Some((dx, lddx, acc)) = dx {
        w.mm.matmul_rhs(dx, lddx, m(dy, ldy), &w.bwd[l.id], rows, acc);
    }
}

fn branch_fwd(
    p: &Prepared,
    br: &BranchIx,
    x: &[f32],
    ldx: usize,
    rows: usize,
    y: &mut [f32],
    ldy: usize,
) -> BranchCache {
    let w = br.input.out;
    let mut r = vec![0.0; rows * w];
    lin_fwd(p, &br.input, x, ldx, rows, &mut r, w);
    let mut h = r.clone();
    act_fwd(br.act, &mut h);
    let mut hs = vec![h];
    let mut pres = Vec::with_capacity(br.hidden.len());
    for lin in &br.hidden {
        let mut pre = vec![0.0; rows * w];
        lin_fwd(p, lin, hs.last().unwrap(), w, rows, &mut pre, w);
        let mut h = pre.clone();
        act_fwd(br.act, &mut h);
        if br.residual {
            h.iter_mut().zip(&r).for_each(|(a, b)| *a += b);
        }
        pres.push(pre);
        hs.push(h);
    }
    lin_fwd(p, &br.output, hs.last().unwrap(), w, rows, y, ldy);
    BranchCache { r, pre: pres, hs }
}

fn branch_bwd(
    p: &Prepared,
    g: &mut [f32],
    br: &BranchIx,
    c: &BranchCache,
    x: &[f32],
    ldx: usize,
    rows: usize,
    dy: &[f32],
    ldy: usize,
    dx: Option<(&mut [f32], usize, bool)>,
) {
    let w = br.input.out;
    let mut dh = vec![0.0; rows * w];
    lin_bwd(
        p,
        g,
        &br.output,
        c.hs.last().unwrap(),
        w,
        rows,
        dy,
        ldy,
        Some((&mut dh, w, false)),
    );
    let mut dr = vec![0.0; rows * w];
    for (i, lin) in br.hidden.iter().enumerate().rev() {
        if br.residual {
            dr.iter_mut().zip(&dh).for_each(|(a, b)| *a += b);
        }
        let mut dpre = dh.clone();
        act_bwd(br.act, &c.pre[i], &mut dpre);
        lin_bwd(
            p,
            g,
            lin,
            &c.hs[i],
            w,
            rows,
            &dpre,
            w,
            Some((&mut dh, w, false)),
        );
    }
    act_bwd(br.act, &c.r, &mut dh);
    dr.iter_mut().zip(&dh).for_each(|(a, b)| *a += b);
    lin_bwd(p, g, &br.input, x, ldx, rows, &dr, w, dx);
}

/// LayerNorm forward in place over rows of `e`; keeps `xhat` and `rstd`.
fn ln_fwd(
    p: &[f32],
    n: (usize, usize),
    v: &mut [f32],
    e: usize,
    eps: f32,
    xhat: &mut [f32],
    rstd: &mut [f32],
) {
    let (gw, gb) = (&p[n.0..n.0 + e], &p[n.1..n.1 + e]);
    for (r, row) in v.chunks_exact_mut(e).enumerate() {
        let mean = row.iter().sum::<f32>() / e as f32;
        let var = row.iter().map(|x| (x - mean) * (x - mean)).sum::<f32>() / e as f32;
        let rs = 1.0 / (var + eps).sqrt();
        rstd[r] = rs;
        for (i, x) in row.iter_mut().enumerate() {
            let xh = (*x - mean) * rs;
            xhat[r * e + i] = xh;
            *x = xh * gw[i] + gb[i];
        }
    }
}

/// LayerNorm backward: turns `d` (gradient of the output) into the gradient of the input.
fn ln_bwd(
    p: &[f32],
    g: &mut [f32],
    n: (usize, usize),
    d: &mut [f32],
    e: usize,
    xhat: &[f32],
    rstd: &[f32],
) {
    let gw = &p[n.0..n.0 + e];
    for (r, row) in d.chunks_exact_mut(e).enumerate() {
        let xh = &xhat[r * e..(r + 1) * e];
        let mut mean_d = 0.0;
        let mut mean_dx = 0.0;
        for i in 0..e {
            g[n.0 + i] += row[i] * xh[i];
            g[n.1 + i] += row[i];
            let dxh = row[i] * gw[i];
            mean_d += dxh;
            mean_dx += dxh * xh[i];
        }
        mean_d /= e as f32;
        mean_dx /= e as f32;
        for i in 0..e {
            let dxh = row[i] * gw[i];
            row[i] = rstd[r] * (dxh - mean_d - xh[i] * mean_dx);
        }
    }
}

/// A cursor over the tensor layout: each `take` is the next tensor's offset, which must
/// play the expected role (the layout's order is an invariant of `tensor_layout`).
struct LayoutWalk<'a> {
    layout: &'a [oswm_infer::config::TensorSpec],
    offsets: &'a [usize],
    next: usize,
    /// Every Linear taken so far, in order (each one's `id` is its index here).
    linears: Vec<Lin>,
}

impl LayoutWalk<'_> {
    fn take(&mut self, role: oswm_infer::config::TensorRole) -> usize {
        let t = &self.layout[self.next];
        assert_eq!(t.role, role, "tensor layout out of order at `{}`", t.name);
        self.next += 1;
        self.offsets[self.next - 1]
    }

    fn lin(
        &mut self,
        inp: usize,
        out: usize,
        bias: bool,
        (w, b): (
            oswm_infer::config::TensorRole,
            oswm_infer::config::TensorRole,
        ),
    ) -> Lin {
        let w = self.take(w);
        let lin = Lin {
            id: self.linears.len(),
            w,
            b: bias.then(|| self.take(b)),
            inp,
            out,
        };
        self.linears.push(lin.clone());
        lin
    }

    fn branch(&mut self, inp: usize, out: usize, b: &BranchConfig) -> BranchIx {
        use oswm_infer::config::TensorRole as R;
        BranchIx {
            input: self.lin(inp, b.width, b.bias, (R::Weight, R::Bias)),
            hidden: (0..b.depth)
                .map(|_| self.lin(b.width, b.width, b.bias, (R::Weight, R::Bias)))
                .collect(),
            output: self.lin(b.width, out, b.bias, (R::Weight, R::Bias)),
            act: b.activation,
            residual: b.residual,
        }
    }
}

impl Network {
    /// The structure of a model of `config`: the offsets of its tensors, found by walking
    /// [`ModelConfig::tensor_layout`] in its order (the one place that names and orders
    /// the tensors), each checked by its role.
    pub fn new(config: ModelConfig) -> Self {
        use oswm_infer::config::TensorRole as R;
        let layout = config.tensor_layout();
        let mut offsets = Vec::with_capacity(layout.len());
        let mut at = 0;
        for t in &layout {
            offsets.push(at);
            at += t.numel();
        }
        let mut walk = LayoutWalk {
            layout: &layout,
            offsets: &offsets,
            next: 0,
            linears: Vec::new(),
        };
        let ei = config.encoder_inputs();
        let q = config.quarter();
        let encoders = [0, 1, 2, 3].map(|i| walk.branch(ei[i], q, &config.encoder));
        let e = config.emsize;
        let zeroed = (R::ZeroInitWeight, R::ZeroInitBias);
        let layers = (0..config.nlayers)
            .map(|_| LayerIx {
                in_proj: walk.lin(e, 3 * e, true, (R::InProjWeight, R::InProjBias)),
                out_proj: walk.lin(e, e, true, zeroed),
                linear1: walk.lin(e, config.nhid, true, (R::Weight, R::Bias)),
                linear2: walk.lin(config.nhid, e, true, zeroed),
                norm1: (walk.take(R::NormWeight), walk.take(R::NormBias)),
                norm2: (walk.take(R::NormWeight), walk.take(R::NormBias)),
            })
            .collect();
        let dout = config.decoder_outputs();
        let decoders = [0, 1].map(|i| walk.branch(e, dout[i], &config.decoder));
        assert_eq!(walk.next, layout.len(), "tensors left over in the layout");
        let linears = walk.linears;
        Network {
            linears,
            config,
            layout,
            offsets,
            n_params: at,
            matmul: MatmulPath::F32,
            query_tile: QUERY_TILE,
            encoders,
            layers,
            decoders,
        }
    }

    /// `p` ready for the products of [`Network::forward`] and [`Network::backward`] on
    /// [`Network::matmul`]'s path: for bf16, every weight packed twice (about 4 bytes a
    /// parameter), in parallel; for f32, borrowed.
    pub fn prepare<'a>(&self, p: &'a [f32]) -> Prepared<'a> {
        assert_eq!(
            p.len(),
            self.n_params,
            "parameter vector of another network"
        );
        let mm = self.matmul;
        let weight = |l: &Lin| &p[l.w..l.w + l.out * l.inp];
        let (fwd, bwd) = self
            .linears
            .par_iter()
            .map(|l| {
                (
                    mm.rhs(mt(weight(l), l.inp), l.inp, l.out),
                    mm.rhs(m(weight(l), l.inp), l.out, l.inp),
                )
            })
            .unzip();
        Prepared { p, mm, fwd, bwd }
    }

    /// The slice of tensor `i` of [`Network::layout`] inside a parameter-shaped vector.
    pub fn tensor<'a>(&self, params: &'a [f32], i: usize) -> &'a [f32] {
        &params[self.offsets[i]..self.offsets[i] + self.layout[i].numel()]
    }

    /// Forward pass of one sequence: `x`, `y` are `[t, features]`, normalised; tokens
    /// `0..pos` are the context. Returns the predictions of the query tokens
    /// (`[t - pos, features]`) and the cache for [`Network::backward`].
    pub fn forward(
        &self,
        p: &Prepared,
        x: &[f32],
        y: &[f32],
        t: usize,
        pos: usize,
    ) -> (Vec<f32>, SequenceCache) {
        let c = &self.config;
        let (f, e, q, ms) = (c.features(), c.emsize, c.quarter(), c.max_state_dims);
        let mut h = vec![0.0; t * e];
        let enc = [
            branch_fwd(p, &self.encoders[0], x, f, t, &mut h, e),
            branch_fwd(p, &self.encoders[1], &x[ms..], f, t, &mut h[q..], e),
            branch_fwd(p, &self.encoders[2], y, f, pos, &mut h[2 * q..], e),
            branch_fwd(
                p,
                &self.encoders[3],
                &y[c.reward_feature()..],
                f,
                pos,
                &mut h[3 * q..],
                e,
            ),
        ];
        let mut layers = Vec::with_capacity(self.layers.len());
        for l in &self.layers {
            layers.push(self.layer_fwd(p, l, &mut h, t, pos));
        }
        let nq = t - pos;
        let mut out = vec![0.0; nq * f];
        let hq = &h[pos * e..];
        let dec = [
            branch_fwd(p, &self.decoders[0], hq, e, nq, &mut out, f),
            branch_fwd(
                p,
                &self.decoders[1],
                hq,
                e,
                nq,
                &mut out[c.reward_feature()..],
                f,
            ),
        ];
        (
            out,
            SequenceCache {
                enc,
                layers,
                dec,
                h_final: h,
            },
        )
    }

    fn layer_fwd(
        &self,
        w: &Prepared,
        l: &LayerIx,
        h: &mut [f32],
        t: usize,
        pos: usize,
    ) -> LayerCache {
        let c = &self.config;
        let (e, nh, d) = (c.emsize, c.nhead, c.head_dim());
        let scale = 1.0 / (d as f32).sqrt();
        let p = w.p;
        let h_in = h.to_vec();
        let mut qkv = vec![0.0; t * 3 * e]; // [t, 3e]: Q | K | V, heads side by side
        lin_fwd(w, &l.in_proj, h, e, t, &mut qkv, 3 * e);
        let mut lse = vec![0.0; nh * t]; // [nh, t]
        let mut attn = vec![0.0; t * e]; // [t, e]
        let mut s = vec![0.0; self.query_tile.min(t) * pos]; // [tile, pos]
        for hd in 0..nh {
            // Each tile multiplies the same keys and values: prepared once per head.
            let keys_t = w.mm.rhs(mt(&qkv[e + hd * d..], 3 * e), d, pos); // K^T [d, pos]
            let values = w.mm.rhs(m(&qkv[2 * e + hd * d..], 3 * e), pos, d); // V [pos, d]
            for r0 in (0..t).step_by(self.query_tile) {
                let rows = self.query_tile.min(t - r0);
                let s = &mut s[..rows * pos];
                let q = &qkv[r0 * 3 * e + hd * d..];
                w.mm.matmul_rhs(s, pos, m(q, 3 * e), &keys_t, rows, false);
                let lse = &mut lse[hd * t + r0..hd * t + r0 + rows];
                crate::simd::softmax_rows(s, pos, scale, lse);
                w.mm.matmul_rhs(
                    &mut attn[r0 * e + hd * d..],
                    e,
                    m(s, pos),
                    &values,
                    rows,
                    false,
                );
            }
        }
        let mut tmp = vec![0.0; t * e];
        lin_fwd(w, &l.out_proj, &attn, e, t, &mut tmp, e);
        h.iter_mut().zip(&tmp).for_each(|(a, b)| *a += b);
        let mut xhat1 = vec![0.0; t * e];
        let mut rstd1 = vec![0.0; t];
        ln_fwd(p, l.norm1, h, e, c.layer_norm_eps, &mut xhat1, &mut rstd1);
        let h1 = h.to_vec();
        let nf = c.nhid;
        let mut fpre = vec![0.0; t * nf];
        lin_fwd(w, &l.linear1, h, e, t, &mut fpre, nf);
        let mut g = vec![0.0; t * nf];
        crate::simd::gelu_into(&fpre, &mut g);
        lin_fwd(w, &l.linear2, &g, nf, t, &mut tmp, e);
        h.iter_mut().zip(&tmp).for_each(|(a, b)| *a += b);
        let mut xhat2 = vec![0.0; t * e];
        let mut rstd2 = vec![0.0; t];
        ln_fwd(p, l.norm2, h, e, c.layer_norm_eps, &mut xhat2, &mut rstd2);
        LayerCache {
            h_in,
            qkv,
            lse,
            attn,
            h1,
            xhat1,
            rstd1,
            f: fpre,
            g,
            xhat2,
            rstd2,
        }
    }

    /// Backward pass of one sequence: accumulates into `grad` the gradient of
    /// `sum(dout * out)`, where `dout` is the gradient of the loss w.r.t. the predictions.
    pub fn backward(
        &self,
        p: &Prepared,
        grad: &mut [f32],
        x: &[f32],
        y: &[f32],
        t: usize,
        pos: usize,
        cache: &SequenceCache,
        dout: &[f32],
    ) {
        let c = &self.config;
        let (f, e, q, ms) = (c.features(), c.emsize, c.quarter(), c.max_state_dims);
        let nq = t - pos;
        let mut dh = vec![0.0; t * e];
        let hq = &cache.h_final[pos * e..];
        let rf = c.reward_feature();
        branch_bwd(
            p,
            grad,
            &self.decoders[0],
            &cache.dec[0],
            hq,
            e,
            nq,
            dout,
            f,
            Some((&mut dh[pos * e..], e, false)),
        );
        branch_bwd(
            p,
            grad,
            &self.decoders[1],
            &cache.dec[1],
            hq,
            e,
            nq,
            &dout[rf..],
            f,
            Some((&mut dh[pos * e..], e, true)),
        );
        for (l, lc) in self.layers.iter().zip(&cache.layers).rev() {
            self.layer_bwd(p, grad, l, lc, &mut dh, t, pos);
        }
        branch_bwd(
            p,
            grad,
            &self.encoders[0],
            &cache.enc[0],
            x,
            f,
            t,
            &dh,
            e,
            None,
        );
        branch_bwd(
            p,
            grad,
            &self.encoders[1],
            &cache.enc[1],
            &x[ms..],
            f,
            t,
            &dh[q..],
            e,
            None,
        );
        branch_bwd(
            p,
            grad,
            &self.encoders[2],
            &cache.enc[2],
            y,
            f,
            pos,
            &dh[2 * q..],
            e,
            None,
        );
        branch_bwd(
            p,
            grad,
            &self.encoders[3],
            &cache.enc[3],
            &y[rf..],
            f,
            pos,
            &dh[3 * q..],
            e,
            None,
        );
    }

    fn layer_bwd(
        &self,
        w: &Prepared,
        g: &mut [f32],
        l: &LayerIx,
        lc: &LayerCache,
        dh: &mut [f32],
        t: usize,
        pos: usize,
    ) {
        let c = &self.config;
        let (e, nh, d, nf) = (c.emsize, c.nhead, c.head_dim(), c.nhid);
        let scale = 1.0 / (d as f32).sqrt();
        let p = w.p;
        // dh: gradient w.r.t. the layer output; becomes the gradient w.r.t. z2 = h1 + ffn.
        ln_bwd(p, g, l.norm2, dh, e, &lc.xhat2, &lc.rstd2);
        let mut dg = vec![0.0; t * nf];
        lin_bwd(
            w,
            g,
            &l.linear2,
            &lc.g,
            nf,
            t,
            dh,
            e,
            Some((&mut dg, nf, false)),
        );
        act_bwd(Activation::Gelu, &lc.f, &mut dg);
        // d h1 = d z2 (residual) + linear1's input gradient.
        lin_bwd(w, g, &l.linear1, &lc.h1, e, t, &dg, nf, Some((dh, e, true)));
        ln_bwd(p, g, l.norm1, dh, e, &lc.xhat1, &lc.rstd1);
        // dh is now d z1 = d h_in (residual) = d proj.
        let mut dattn = vec![0.0; t * e];
        lin_bwd(
            w,
            g,
            &l.out_proj,
            &lc.attn,
            e,
            t,
            dh,
            e,
            Some((&mut dattn, e, false)),
        );
        let mut dqkv = vec![0.0; t * 3 * e]; // [t, 3e]
        let tile = self.query_tile.min(t);
        let mut prob = vec![0.0; tile * pos]; // [tile, pos]
        let mut ds = vec![0.0; tile * pos]; // [tile, pos]
        for hd in 0..nh {
            let (qh, kh, vh) = (hd * d, e + hd * d, 2 * e + hd * d);
            let keys_t = w.mm.rhs(mt(&lc.qkv[kh..], 3 * e), d, pos); // K^T [d, pos]
            let values_t = w.mm.rhs(mt(&lc.qkv[vh..], 3 * e), d, pos); // V^T [d, pos]
            let keys = w.mm.rhs(m(&lc.qkv[kh..], 3 * e), pos, d); // K [pos, d]
            for r0 in (0..t).step_by(self.query_tile) {
                let rows = self.query_tile.min(t - r0);
                let (prob, ds) = (&mut prob[..rows * pos], &mut ds[..rows * pos]);
                let q = &lc.qkv[r0 * 3 * e + qh..];
                let dout = &dattn[r0 * e + hd * d..];
                let first = r0 == 0;
                // The tile's probabilities again: exp(Q K^T * scale - lse).
                w.mm.matmul_rhs(prob, pos, m(q, 3 * e), &keys_t, rows, false);
                let lse = &lc.lse[hd * t + r0..hd * t + r0 + rows];
                crate::simd::softmax_recompute(prob, pos, scale, lse);
                // dA = dO V^T
                w.mm.matmul_rhs(ds, pos, m(dout, e), &values_t, rows, false);
                // dV += A^T dO (context rows only)
                w.mm.matmul(
                    &mut dqkv[vh..],
                    3 * e,
                    mt(prob, pos),
                    m(dout, e),
                    pos,
                    d,
                    rows,
                    !first,
                );
                // dS = A * (dA - rowsum(dA * A)), times the score scale.
                crate::simd::softmax_backward(ds, prob, pos, scale);
                // dQ = dS K ; dK += dS^T Q
                w.mm.matmul_rhs(
                    &mut dqkv[r0 * 3 * e + qh..],
                    3 * e,
                    m(ds, pos),
                    &keys,
                    rows,
                    false,
                );
                w.mm.matmul(
                    &mut dqkv[kh..],
                    3 * e,
                    mt(ds, pos),
                    m(q, 3 * e),
                    pos,
                    d,
                    rows,
                    !first,
                );
            }
        }
        lin_bwd(
            w,
            g,
            &l.in_proj,
            &lc.h_in,
            e,
            t,
            &dqkv,
            3 * e,
            Some((dh, e, true)),
        );
    }
}

impl Network {
    /// Squared error of one sequence's query predictions against its normalised targets,
    /// times `scale`; with `grad`, also accumulates the gradient of that scaled loss.
    /// A batch's MSE uses `scale = 1 / (batch * queries * features)`.
    pub fn sequence_loss(
        &self,
        p: &Prepared,
        grad: Option<&mut [f32]>,
        x: &[f32],
        y: &[f32],
        t: usize,
        pos: usize,
        scale: f32,
    ) -> f64 {
        let f = self.config.features();
        let (out, cache) = self.forward(p, x, y, t, pos);
        let target = &y[pos * f..t * f];
        let mut loss = 0.0f64;
        let mut dout = vec![0.0; out.len()];
        for ((d, o), y) in dout.iter_mut().zip(&out).zip(target) {
            let r = o - y;
            loss += (r as f64) * (r as f64);
            *d = 2.0 * r * scale;
        }
        if let Some(g) = grad {
            self.backward(p, g, x, y, t, pos, &cache, &dout);
        }
        loss * scale as f64
    }
}

impl Network {
    /// The trainer's own prediction for raw queries against raw context transitions, as
    /// the engine defines it (context statistics, zero-std rule, denormalised outputs):
    /// the independent implementation that fixtures and parity tests compare the engine to.
    /// `states` is `[q, d_s]`, `actions` `[q, d_a]`; returns next states `[q, d_s]` and rewards.
    pub fn predict_raw(
        &self,
        p: &[f32],
        context: &oswm_infer::Transitions,
        states: &[f32],
        actions: &[f32],
    ) -> (Vec<f32>, Vec<f32>) {
        use oswm_infer::context::{layout_x, layout_y};
        let cfg = self.config;
        let f = cfg.features();
        let (ds, da) = (context.state_dims(), context.action_space().dims());
        let n = context.len();
        let nq = states.len() / ds;
        let t = n + nq;
        let mut x = vec![0.0; t * f];
        let mut y = vec![0.0; t * f];
        for i in 0..n {
            layout_x(
                &cfg,
                context.state(i),
                context.action(i),
                &mut x[i * f..(i + 1) * f],
            );
            layout_y(
                &cfg,
                context.state(i),
                context.next_state(i),
                context.reward(i),
                &mut y[i * f..(i + 1) * f],
            );
        }
        for q in 0..nq {
            let r = n + q;
            layout_x(
                &cfg,
                &states[q * ds..(q + 1) * ds],
                &actions[q * da..(q + 1) * da],
                &mut x[r * f..(r + 1) * f],
            );
        }
        let xs = oswm_infer::FeatureStats::from_rows(&x[..n * f], n, f);
        let ys = oswm_infer::FeatureStats::from_rows(&y[..n * f], n, f);
        xs.normalise_rows(&mut x);
        ys.normalise_rows(&mut y[..n * f]);
        let (out, _) = self.forward(&self.prepare(p), &x, &y, t, n);
        let rf = cfg.reward_feature();
        let mut ns = vec![0.0; nq * ds];
        let mut r = vec![0.0; nq];
        for q in 0..nq {
            for j in 0..ds {
                let v = ys.denormalise(j, out[q * f + j]);
                ns[q * ds + j] = cfg.target.decode(states[q * ds + j], v);
            }
            r[q] = ys.denormalise(rf, out[q * f + rf]);
        }
        (ns, r)
    }
}
