//! The OSWM of docs/design.md §3 in the training layout, with hand-written forward and backward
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

use oswm_infer::config::{Activation, BranchConfig, ModelConfig, TensorSpec};
use oswm_infer::kernels::sigmoid;
use oswm_matmul::{m, mt, Finish, MatmulPath, Rhs, View};
use rayon::prelude::*;

/// An activation or gradient buffer, starting on a cache line (see `oswm_matmul::aligned`).
type Buf = oswm_matmul::Aligned<f32>;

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
    /// Rows `0..e` of the in-projection: the queries, for every token.
    q_proj: Lin,
    /// Rows `e..3e`: keys and values, needed for the context tokens only (queries attend
    /// to the context, never to each other), so computed for those alone.
    kv_proj: Lin,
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
    /// `[rows, width]`: the input Linear's output (the residual of every hidden block).
    r: Buf,
    /// Per hidden block, `[rows, width]`: its Linear's output before the activation.
    pre: Vec<Buf>,
    /// The input of each hidden block and of the output Linear, `[rows, width]` each.
    hs: Vec<Buf>,
}

#[derive(Debug, Clone, Default)]
struct LayerCache {
    /// `[t, e]`: the layer's input.
    h_in: Buf,
    /// `[t, 3e]`: Q | K | V, heads side by side.
    qkv: Buf,
    /// `[nhead, t]`: log-sum-exp of each query row's scaled scores.
    lse: Buf,
    /// `[t, e]`: attention output, heads side by side.
    attn: Buf,
    /// `[t, e]`: after the first LayerNorm.
    h1: Buf,
    /// `[t, e]` and `[t]`: the first LayerNorm's normalised input and 1 / std.
    xhat1: Buf,
    rstd1: Buf,
    /// `[t, nhid]`: feed-forward pre-activation and GELU output.
    f: Buf,
    g: Buf,
    /// `[t, e]` and `[t]`: the second LayerNorm's.
    xhat2: Buf,
    rstd2: Buf,
}

/// One sequence's buffers, forward and backward: allocated by a worker thread's first
/// sequence, grown when a longer one comes, then reused (llm.c style), so that a step
/// allocates no activations. Shapes in units of the sequence's `t` tokens, `pos` context
/// tokens and the model's sizes; each buffer is resized to its shape before use, and
/// zeroed only where it is accumulated into or written in part.
#[derive(Debug, Clone, Default)]
pub struct Workspace {
    enc: [BranchCache; 4],
    layers: Vec<LayerCache>,
    dec: [BranchCache; 2],
    /// `[t, e]`: the residual stream; after the forward pass, the decoders' input.
    h: Buf,
    /// `[t - pos, f]`: the predictions.
    out: Buf,
    /// `[t - pos, f]`: the loss gradient of the predictions.
    dout: Buf,
    /// `[tile, pos]`: one query tile's scores, then probabilities.
    scores: Buf,
    /// `[tile, pos]`: their gradient.
    dscores: Buf,
    /// `[t, e]`: a sublayer's output before its residual add.
    tmp: Buf,
    /// `[t, e]`: the gradient of the residual stream.
    dh: Buf,
    /// `[t, nhid]`: the gradient of the GELU output.
    dg: Buf,
    /// `[t, e]`: the gradient of the attention output.
    dattn: Buf,
    /// `[t, 3e]`: the gradient of Q | K | V.
    dqkv: Buf,
    branch: BranchScratch,
}

/// A branch's backward scratch, `[rows, width]` each.
#[derive(Debug, Clone, Default)]
struct BranchScratch {
    dh: Buf,
    dr: Buf,
    dpre: Buf,
}

/// The widths a sequence's passes slice by: features `f` of x and y rows, model width
/// `e`, an encoder's quarter `q` of it, the state slots `ms`, the reward feature `rf`.
struct Sizes {
    f: usize,
    e: usize,
    q: usize,
    ms: usize,
    rf: usize,
}

/// A sequence's token counts: `t` tokens, the first `pos` of them the context.
#[derive(Debug, Clone, Copy)]
struct Tokens {
    t: usize,
    pos: usize,
}

/// A layer's rows: the sequence's [`Tokens`] and `live`, the first row whose output is
/// read after the layer: 0 below the last layer, `pos` in the last, where the context
/// rows only give keys and values (the decoders read the query rows alone), so their
/// queries, attention, projection, FFN and norms are skipped, forward and backward.
#[derive(Debug, Clone, Copy)]
struct LayerRows {
    t: usize,
    pos: usize,
    live: usize,
}

impl Tokens {
    /// The rows of layer `i` of `nlayers`.
    fn layer_rows(self, i: usize, nlayers: usize) -> LayerRows {
        LayerRows {
            t: self.t,
            pos: self.pos,
            live: if i + 1 == nlayers { self.pos } else { 0 },
        }
    }
}

thread_local! {
    /// The workspace of this thread's sequences ([`Network::sequence_loss`]).
    static WORKSPACE: std::cell::RefCell<Workspace> = std::cell::RefCell::default();
}

/// The activation in place, on the engine's AVX-512 copy where the CPU has it.
fn act_fwd(act: Activation, v: &mut [f32]) {
    oswm_infer::kernels::activate_fast(act, v)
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

fn lin_fwd(w: &Prepared, l: &Lin, x: View, rows: usize, y: &mut [f32], ldy: usize) {
    w.mm.matmul_rhs(y, ldy, x, &w.fwd[l.id], rows, false);
    if let Some(b) = l.b {
        crate::simd::add_bias_rows(y, ldy, &w.p[b..b + l.out], rows);
    }
}

/// Accumulates the weight and bias gradients of a Linear (input `x`, output gradient
/// `dy`) and, if asked, writes (or adds into) the input gradient.
fn lin_bwd(
    w: &Prepared,
    g: &mut [f32],
    l: &Lin,
    x: View,
    rows: usize,
    dy: View,
    dx: Option<(&mut [f32], usize, bool)>,
) {
    let dy_t = View { t: true, ..dy };
    let gw = &mut g[l.w..l.w + l.out * l.inp];
    w.mm.matmul(gw, l.inp, dy_t, x, [l.out, l.inp, rows], true);
    if let Some(b) = l.b {
        crate::simd::add_row_sums(&mut g[b..b + l.out], dy.data, dy.ld, rows);
    }
    if let Some((dx, lddx, acc)) = dx {
        w.mm.matmul_rhs(dx, lddx, dy, &w.bwd[l.id], rows, acc);
    }
}

fn branch_fwd(
    p: &Prepared,
    br: &BranchIx,
    x: View,
    rows: usize,
    (y, ldy): (&mut [f32], usize),
    c: &mut BranchCache,
) {
    let w = br.input.out;
    let BranchCache { r, pre, hs } = c;
    pre.resize_with(br.hidden.len(), Buf::default);
    hs.resize_with(br.hidden.len() + 1, Buf::default);
    let r = r.sized(rows * w);
    lin_fwd(p, &br.input, x, rows, r, w);
    let h0 = hs[0].sized(rows * w);
    h0.copy_from_slice(r);
    act_fwd(br.act, h0);
    for (i, lin) in br.hidden.iter().enumerate() {
        let (done, next) = hs.split_at_mut(i + 1);
        let pre = pre[i].sized(rows * w);
        lin_fwd(p, lin, m(&done[i], w), rows, pre, w);
        let h = next[0].sized(rows * w);
        h.copy_from_slice(pre);
        act_fwd(br.act, h);
        if br.residual {
            h.iter_mut().zip(r.iter()).for_each(|(a, b)| *a += b);
        }
    }
    lin_fwd(p, &br.output, m(&hs[br.hidden.len()], w), rows, y, ldy);
}

fn branch_bwd(
    p: &Prepared,
    g: &mut [f32],
    (br, c): (&BranchIx, &BranchCache),
    (x, rows): (View, usize),
    dy: View,
    dx: Option<(&mut [f32], usize, bool)>,
    s: &mut BranchScratch,
) {
    let w = br.input.out;
    let dh = s.dh.sized(rows * w);
    let last = &c.hs[br.hidden.len()];
    lin_bwd(p, g, &br.output, m(last, w), rows, dy, Some((dh, w, false)));
    let dr = s.dr.zeroed(rows * w);
    for (i, lin) in br.hidden.iter().enumerate().rev() {
        if br.residual {
            dr.iter_mut().zip(dh.iter()).for_each(|(a, b)| *a += b);
        }
        let dpre = s.dpre.sized(rows * w);
        dpre.copy_from_slice(dh);
        act_bwd(br.act, &c.pre[i], dpre);
        lin_bwd(
            p,
            g,
            lin,
            m(&c.hs[i], w),
            rows,
            m(dpre, w),
            Some((dh, w, false)),
        );
    }
    act_bwd(br.act, &c.r, dh);
    dr.iter_mut().zip(dh.iter()).for_each(|(a, b)| *a += b);
    lin_bwd(p, g, &br.input, x, rows, m(dr, w), dx);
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
    crate::simd::layer_norm_forward(v, gw, gb, eps, xhat, rstd);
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
    // The weight's and the bias's gradients: two disjoint ranges of `g`.
    assert!(n.0 + e <= n.1, "LayerNorm weight before its bias");
    let (lo, hi) = g.split_at_mut(n.1);
    let (gw, gb) = (&mut lo[n.0..n.0 + e], &mut hi[..e]);
    crate::simd::layer_norm_backward(d, &p[n.0..n.0 + e], gw, gb, xhat, rstd);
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

    /// One weight and bias tensor read by two products, as two Linears: its first
    /// `outs[0]` rows, then the `outs[1]` rows after them.
    fn split_lin(
        &mut self,
        inp: usize,
        outs: [usize; 2],
        roles: (
            oswm_infer::config::TensorRole,
            oswm_infer::config::TensorRole,
        ),
    ) -> (Lin, Lin) {
        let first = self.lin(inp, outs[0], true, roles);
        let rest = Lin {
            id: self.linears.len(),
            w: first.w + outs[0] * inp,
            b: first.b.map(|b| b + outs[0]),
            inp,
            out: outs[1],
        };
        self.linears.push(rest.clone());
        (first, rest)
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
            .map(|_| {
                let in_proj = (R::InProjWeight, R::InProjBias);
                let (q_proj, kv_proj) = walk.split_lin(e, [e, 2 * e], in_proj);
                LayerIx {
                    q_proj,
                    kv_proj,
                    out_proj: walk.lin(e, e, true, zeroed),
                    linear1: walk.lin(e, config.nhid, true, (R::Weight, R::Bias)),
                    linear2: walk.lin(config.nhid, e, true, zeroed),
                    norm1: (walk.take(R::NormWeight), walk.take(R::NormBias)),
                    norm2: (walk.take(R::NormWeight), walk.take(R::NormBias)),
                }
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

    fn sizes(&self) -> Sizes {
        let c = &self.config;
        Sizes {
            f: c.features(),
            e: c.emsize,
            q: c.quarter(),
            ms: c.max_state_dims,
            rf: c.reward_feature(),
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

    /// Forward pass of one sequence into `ws`: `x`, `y` are `[t, features]`, normalised;
    /// tokens `0..pos` are the context. Returns the predictions of the query tokens
    /// (`[t - pos, features]`); `ws` keeps what the backward pass needs.
    pub fn forward<'w>(
        &self,
        p: &Prepared,
        (x, y): (&[f32], &[f32]),
        t: usize,
        pos: usize,
        ws: &'w mut Workspace,
    ) -> &'w [f32] {
        let Sizes { f, e, q, ms, rf } = self.sizes();
        let tok = Tokens { t, pos };
        // Query tokens have no y encoding: those quarters of h stay zero.
        let h = ws.h.zeroed(t * e);
        let [e0, e1, e2, e3] = &mut ws.enc;
        branch_fwd(p, &self.encoders[0], m(x, f), t, (h, e), e0);
        branch_fwd(
            p,
            &self.encoders[1],
            m(&x[ms..], f),
            t,
            (&mut h[q..], e),
            e1,
        );
        branch_fwd(p, &self.encoders[2], m(y, f), pos, (&mut h[2 * q..], e), e2);
        branch_fwd(
            p,
            &self.encoders[3],
            m(&y[rf..], f),
            pos,
            (&mut h[3 * q..], e),
            e3,
        );
        ws.layers
            .resize_with(self.layers.len(), LayerCache::default);
        let nl = self.layers.len();
        for (i, (l, lc)) in self.layers.iter().zip(&mut ws.layers).enumerate() {
            let rows = tok.layer_rows(i, nl);
            self.layer_fwd(p, l, lc, h, rows, (&mut ws.scores, &mut ws.tmp));
        }
        let nq = t - pos;
        // The columns of the action slots are predicted by neither decoder: zero.
        let out = ws.out.zeroed(nq * f);
        let hq = m(&h[pos * e..], e);
        let [d0, d1] = &mut ws.dec;
        branch_fwd(p, &self.decoders[0], hq, nq, (out, f), d0);
        branch_fwd(p, &self.decoders[1], hq, nq, (&mut out[rf..], f), d1);
        &ws.out
    }

    fn layer_fwd(
        &self,
        w: &Prepared,
        l: &LayerIx,
        lc: &mut LayerCache,
        h: &mut [f32],
        LayerRows { t, pos, live }: LayerRows,
        (scores, tmp): (&mut Buf, &mut Buf),
    ) {
        let c = &self.config;
        let (e, nh, d, nf) = (c.emsize, c.nhead, c.head_dim(), c.nhid);
        let scale = 1.0 / (d as f32).sqrt();
        let p = w.p;
        // Rows below `live` keep the layer's input in `h` and stale values in the caches.
        let n = t - live;
        lc.h_in.sized(t * e).copy_from_slice(h);
        // [t, 3e]: Q of the live rows; K and V of the context rows only (no query row's K
        // or V is ever read).
        let qkv = lc.qkv.sized(t * 3 * e);
        let hl = m(&h[live * e..], e);
        lin_fwd(w, &l.q_proj, hl, n, &mut qkv[live * 3 * e..], 3 * e);
        lin_fwd(w, &l.kv_proj, m(h, e), pos, &mut qkv[e..], 3 * e);
        let lse = lc.lse.sized(nh * t);
        let attn = lc.attn.sized(t * e);
        let tile = self.query_tile.min(t);
        let s_all = scores.sized(tile * pos);
        for hd in 0..nh {
            // Each tile multiplies the same keys and values: prepared once per head.
            let keys_t = w.mm.rhs(mt(&qkv[e + hd * d..], 3 * e), d, pos); // K^T [d, pos]
            let values = w.mm.rhs(m(&qkv[2 * e + hd * d..], 3 * e), pos, d); // V [pos, d]
            for r0 in (live..t).step_by(tile) {
                let rows = tile.min(t - r0);
                let s = &mut s_all[..rows * pos];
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
        let tmp = &mut tmp.sized(t * e)[live * e..];
        let h = &mut h[live * e..];
        lin_fwd(w, &l.out_proj, m(&attn[live * e..], e), n, tmp, e);
        h.iter_mut().zip(tmp.iter()).for_each(|(a, b)| *a += b);
        let (xhat1, rstd1) = (lc.xhat1.sized(t * e), lc.rstd1.sized(t));
        let eps = c.layer_norm_eps;
        ln_fwd(
            p,
            l.norm1,
            h,
            e,
            eps,
            &mut xhat1[live * e..],
            &mut rstd1[live..],
        );
        lc.h1.sized(t * e)[live * e..].copy_from_slice(h);
        let fpre = &mut lc.f.sized(t * nf)[live * nf..];
        lin_fwd(w, &l.linear1, m(h, e), n, fpre, nf);
        let g = &mut lc.g.sized(t * nf)[live * nf..];
        crate::simd::gelu_into(fpre, g);
        lin_fwd(w, &l.linear2, m(g, nf), n, tmp, e);
        h.iter_mut().zip(tmp.iter()).for_each(|(a, b)| *a += b);
        let (xhat2, rstd2) = (lc.xhat2.sized(t * e), lc.rstd2.sized(t));
        ln_fwd(
            p,
            l.norm2,
            h,
            e,
            eps,
            &mut xhat2[live * e..],
            &mut rstd2[live..],
        );
    }

    /// Backward pass of the sequence whose forward pass `ws` holds: accumulates into
    /// `grad` the gradient of `sum(ws.dout * out)`.
    fn backward(
        &self,
        p: &Prepared,
        grad: &mut [f32],
        (x, y): (&[f32], &[f32]),
        tok: Tokens,
        ws: &mut Workspace,
    ) {
        let Sizes { f, e, q, ms, rf } = self.sizes();
        let Tokens { t, pos } = tok;
        let nq = t - pos;
        // The decoders read the query rows only: the context rows of dh start at zero.
        let dh = ws.dh.zeroed(t * e);
        let hq = m(&ws.h[pos * e..], e);
        let dout = &ws.dout[..nq * f];
        let s = &mut ws.branch;
        let dq = &mut dh[pos * e..];
        branch_bwd(
            p,
            grad,
            (&self.decoders[0], &ws.dec[0]),
            (hq, nq),
            m(dout, f),
            Some((&mut *dq, e, false)),
            s,
        );
        branch_bwd(
            p,
            grad,
            (&self.decoders[1], &ws.dec[1]),
            (hq, nq),
            m(&dout[rf..], f),
            Some((dq, e, true)),
            s,
        );
        let nl = self.layers.len();
        for (i, (l, lc)) in self.layers.iter().zip(&ws.layers).enumerate().rev() {
            let rows = tok.layer_rows(i, nl);
            let scratch = LayerScratch {
                dg: &mut ws.dg,
                dattn: &mut ws.dattn,
                dqkv: &mut ws.dqkv,
                prob: &mut ws.scores,
                ds: &mut ws.dscores,
            };
            self.layer_bwd(p, grad, (l, lc), dh, rows, scratch);
        }
        let enc = |i: usize| (&self.encoders[i], &ws.enc[i]);
        branch_bwd(p, grad, enc(0), (m(x, f), t), m(dh, e), None, s);
        branch_bwd(
            p,
            grad,
            enc(1),
            (m(&x[ms..], f), t),
            m(&dh[q..], e),
            None,
            s,
        );
        branch_bwd(p, grad, enc(2), (m(y, f), pos), m(&dh[2 * q..], e), None, s);
        branch_bwd(
            p,
            grad,
            enc(3),
            (m(&y[rf..], f), pos),
            m(&dh[3 * q..], e),
            None,
            s,
        );
    }

    fn layer_bwd(
        &self,
        w: &Prepared,
        g: &mut [f32],
        (l, lc): (&LayerIx, &LayerCache),
        dh: &mut [f32],
        LayerRows { t, pos, live }: LayerRows,
        s: LayerScratch,
    ) {
        let c = &self.config;
        let (e, nh, d, nf) = (c.emsize, c.nhead, c.head_dim(), c.nhid);
        let scale = 1.0 / (d as f32).sqrt();
        let p = w.p;
        let n = t - live;
        // Rows below `live` of dh are zero (nothing after the layer read them) until the
        // key and value projections' input gradient lands there, last.
        let dhl = &mut dh[live * e..];
        // dh: gradient w.r.t. the layer output; becomes the gradient w.r.t. z2 = h1 + ffn.
        ln_bwd(
            p,
            g,
            l.norm2,
            dhl,
            e,
            &lc.xhat2[live * e..],
            &lc.rstd2[live..],
        );
        let dg = &mut s.dg.sized(t * nf)[live * nf..];
        let gl = m(&lc.g[live * nf..], nf);
        lin_bwd(w, g, &l.linear2, gl, n, m(dhl, e), None);
        // d f = (d z2 . W2) * gelu'(f), the GELU step fused into the product, which applies
        // it to each block of d f while the block is in cache (6 % of a paper-size bf16
        // step as a pass of its own).
        let gelu_bwd = |r: usize, c0: usize, v: &mut [f32]| {
            let at = (live + r) * nf + c0;
            crate::simd::gelu_backward(&lc.f[at..at + v.len()], v)
        };
        let finish = Finish {
            accumulate: false,
            then: Some(&gelu_bwd),
        };
        w.mm.matmul_rhs_then(dg, nf, m(dhl, e), &w.bwd[l.linear2.id], n, finish);
        // d h1 = d z2 (residual) + linear1's input gradient.
        lin_bwd(
            w,
            g,
            &l.linear1,
            m(&lc.h1[live * e..], e),
            n,
            m(dg, nf),
            Some((&mut *dhl, e, true)),
        );
        ln_bwd(
            p,
            g,
            l.norm1,
            dhl,
            e,
            &lc.xhat1[live * e..],
            &lc.rstd1[live..],
        );
        // dh is now d z1 = d h_in (residual) = d proj.
        let dattn = s.dattn.sized(t * e);
        lin_bwd(
            w,
            g,
            &l.out_proj,
            m(&lc.attn[live * e..], e),
            n,
            m(dhl, e),
            Some((&mut dattn[live * e..], e, false)),
        );
        // The tiles write dQ of the live rows and dK, dV of the context rows (the first tile
        // of each head overwrites, the others add); nothing else of dqkv is read.
        let dqkv = s.dqkv.sized(t * 3 * e);
        let tile = self.query_tile.min(t);
        let (prob_all, ds_all) = (s.prob.sized(tile * pos), s.ds.sized(tile * pos));
        for hd in 0..nh {
            let (qh, kh, vh) = (hd * d, e + hd * d, 2 * e + hd * d);
            let keys_t = w.mm.rhs(mt(&lc.qkv[kh..], 3 * e), d, pos); // K^T [d, pos]
            let values_t = w.mm.rhs(mt(&lc.qkv[vh..], 3 * e), d, pos); // V^T [d, pos]
            let keys = w.mm.rhs(m(&lc.qkv[kh..], 3 * e), pos, d); // K [pos, d]
            for r0 in (live..t).step_by(tile) {
                let rows = tile.min(t - r0);
                let (prob, ds) = (&mut prob_all[..rows * pos], &mut ds_all[..rows * pos]);
                let q = &lc.qkv[r0 * 3 * e + qh..];
                let dout = &dattn[r0 * e + hd * d..];
                let first = r0 == live;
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
                    [pos, d, rows],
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
                    [pos, d, rows],
                    !first,
                );
            }
        }
        lin_bwd(
            w,
            g,
            &l.q_proj,
            m(&lc.h_in[live * e..], e),
            n,
            m(&dqkv[live * 3 * e..], 3 * e),
            Some((&mut dh[live * e..], e, true)),
        );
        lin_bwd(
            w,
            g,
            &l.kv_proj,
            m(&lc.h_in, e),
            pos,
            m(&dqkv[e..], 3 * e),
            Some((dh, e, true)),
        );
    }
}

/// A layer's backward scratch, borrowed from the [`Workspace`].
struct LayerScratch<'a> {
    /// `[t, nhid]`
    dg: &'a mut Buf,
    /// `[t, e]`
    dattn: &'a mut Buf,
    /// `[t, 3e]`
    dqkv: &'a mut Buf,
    /// `[tile, pos]`
    prob: &'a mut Buf,
    /// `[tile, pos]`
    ds: &'a mut Buf,
}

impl Network {
    /// Squared error of one sequence's query predictions against its normalised targets,
    /// times `scale`; with `grad`, also accumulates the gradient of that scaled loss.
    /// A batch's MSE uses `scale = 1 / (batch * queries * features)`. Runs in this
    /// thread's [`Workspace`].
    pub fn sequence_loss(
        &self,
        p: &Prepared,
        grad: Option<&mut [f32]>,
        (x, y): (&[f32], &[f32]),
        t: usize,
        pos: usize,
        scale: f32,
    ) -> f64 {
        WORKSPACE.with_borrow_mut(|ws| {
            let f = self.config.features();
            self.forward(p, (x, y), t, pos, ws);
            let target = &y[pos * f..t * f];
            let mut loss = 0.0f64;
            let dout = ws.dout.sized(target.len());
            for ((d, o), y) in dout.iter_mut().zip(ws.out.iter()).zip(target) {
                let r = o - y;
                loss += (r as f64) * (r as f64);
                *d = 2.0 * r * scale;
            }
            if let Some(g) = grad {
                self.backward(p, g, (x, y), Tokens { t, pos }, ws);
            }
            loss * scale as f64
        })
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
        xs.normalise_rows(&mut x);
        // The closed-form baseline as the engine fits it (for `auto`, the basis the
        // engine chooses with these parameters): the model reads the residuals.
        let bases = match cfg.baseline.fixed() {
            Some(b) => vec![b; ds + 1],
            None => {
                let bytes = crate::export::to_safetensors(self, p, crate::export::ExportDtype::F32);
                oswm_infer::Model::from_safetensors(&bytes)
                    .and_then(|m| oswm_infer::Context::choose_bases(&m, context))
                    .unwrap_or_else(|_| vec![oswm_infer::Basis::None; ds + 1])
            }
        };
        let layout = oswm_infer::baseline::SlotLayout::new(&cfg, ds, context.action_space());
        let fit =
            oswm_infer::Baseline::fit_each(&bases, &layout, &xs, (&x[..n * f], &y[..n * f], n));
        let ys = fit.residuals(&x[..n * f], &mut y[..n * f], n, f);
        ys.normalise_rows(&mut y[..n * f]);
        let mut ws = Workspace::default();
        let out = self.forward(&self.prepare(p), (&x, &y), t, n, &mut ws);
        let rf = cfg.reward_feature();
        let mut ns = vec![0.0; nq * ds];
        let mut r = vec![0.0; nq];
        let mut row = vec![0.0; f];
        for q in 0..nq {
            row.iter_mut().for_each(|v| *v = 0.0);
            for j in (0..ds).chain(std::iter::once(rf)) {
                row[j] = ys.denormalise(j, out[q * f + j]);
            }
            let z = &x[(n + q) * f..(n + q + 1) * f];
            let base = fit.predict(z, f);
            for j in 0..ds {
                ns[q * ds + j] = cfg.target.decode(states[q * ds + j], row[j] + base[j]);
            }
            r[q] = row[rf] + base[rf];
        }
        (ns, r)
    }
}
