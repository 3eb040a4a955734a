//! The world-model stepping benchmark (`oswm bench`, `cargo bench --bench stepping`): on one
//! thread, for a model (its contexts encoded without the closed-form baseline, whose cost
//! [`baseline_lines`] reports apart), the context encoding, the cached step at batch 1, 8, 64 and 256, the
//! naive full-recompute step of the reference, and two machine limits measured in the
//! same run: the time to stream the bytes a batch-1 step reads, and the f32 matmul peak,
//! each batch-64 and batch-256 step timed alternately with a peak product; and the
//! engine's planner at two environments' sizes (control steps and model queries per second).

use crate::Result;
use oswm_infer::plan::Dynamics;
use oswm_infer::{predict_naive, ActionSpace, Context, Model, Transitions, Workspace};
use oswm_infer::{Predictions, Queries};
use oswm_rng::Rng;
use std::time::Instant;

/// Context transitions of the benchmark (docs/design.md §6: 1,000).
pub const CONTEXT: usize = 1000;
/// State and action dims of the benchmark's environment (CartPole's shape).
const STATE_DIMS: usize = 4;

/// The median of `v` (not empty; the upper one of an even count).
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median wall time of `f` over `reps` runs after one warm-up, in seconds.
pub fn median_seconds(reps: usize, mut f: impl FnMut()) -> f64 {
    f();
    median(
        (0..reps.max(1))
            .map(|_| {
                let s = Instant::now();
                f();
                s.elapsed().as_secs_f64()
            })
            .collect(),
    )
}

/// Random transitions of a 4-dim state, 1-dim action system.
pub fn transitions(n: usize, seed: u64) -> Transitions {
    let mut rng = Rng::new(seed, &[]);
    let mut tr =
        Transitions::new(STATE_DIMS, ActionSpace::Continuous { dims: 1 }).expect("valid dims");
    for i in 0..n {
        let s: Vec<f32> = (0..STATE_DIMS).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let a = [rng.range_f32(-1.0, 1.0)];
        let ns: Vec<f32> = s.iter().map(|v| 0.9 * v + 0.1 * a[0]).collect();
        tr.push(&s, &a, &ns, -s[0].abs(), i % 50 == 0)
            .expect("finite rows");
    }
    tr
}

/// Floating-point operations of one query against a context of `keys` transitions.
pub fn query_flops(model: &Model, keys: usize) -> f64 {
    let c = &model.config;
    let branch = |inp: usize, out: usize, b: &oswm_infer::BranchConfig| {
        (inp * b.width + b.depth * b.width * b.width + b.width * out) as f64
    };
    let q = c.quarter();
    let (e, f) = (c.emsize, c.nhid);
    let enc = branch(c.max_state_dims, q, &c.encoder) + branch(c.max_action_dims, q, &c.encoder);
    let layer = (e * e + 2 * keys * e + e * e + 2 * e * f) as f64;
    let dec = branch(e, c.max_state_dims, &c.decoder) + branch(e, 1, &c.decoder);
    2.0 * (enc + c.nlayers as f64 * layer + dec)
}

oswm_matmul::multiversion! {
    /// Reads every value of `v` (the streaming-bandwidth probe); returns their sum.
    pub fn stream_sum(v: &[f32]) -> f32 {
        let mut acc = [0.0f32; 64];
        let mut it = v.chunks_exact(64);
        for c in &mut it {
            for k in 0..64 {
                acc[k] += c[k];
            }
        }
        acc.iter().sum::<f32>() + it.remainder().iter().sum::<f32>()
    }
}

/// Seconds to stream `bytes` bytes from a buffer of that size (repeatedly read, as a
/// stepping loop rereads the same weights and cache).
pub fn stream_seconds(bytes: usize) -> f64 {
    let v: Vec<f32> = (0..bytes / 4).map(|i| (i % 7) as f32).collect();
    median_seconds(15, || {
        std::hint::black_box(stream_sum(std::hint::black_box(&v)));
    })
}

/// The f32 matmul-peak probe: `gemm` on a 1024^3 product, on buffers made once, timed
/// one product at a time so that a step's timing can alternate with it.
pub struct PeakProbe {
    /// `[1024, 1024]` each.
    a: Vec<f32>,
    b: Vec<f32>,
    c: Vec<f32>,
}

impl PeakProbe {
    /// Rows, columns and inner dimension of the product.
    const N: usize = 1024;

    /// The probe's buffers, with one product run (warm-up).
    pub fn new() -> Self {
        let n = Self::N;
        let a: Vec<f32> = (0..n * n).map(|i| (i % 13) as f32 * 0.1).collect();
        let mut p = PeakProbe {
            b: a.clone(),
            a,
            c: vec![0.0; n * n],
        };
        p.seconds();
        p
    }

    /// Seconds of one product.
    pub fn seconds(&mut self) -> f64 {
        let n = Self::N;
        let s = Instant::now();
        oswm_matmul::matmul(
            &mut self.c,
            n,
            oswm_matmul::m(&self.a, n),
            oswm_matmul::m(&self.b, n),
            [n, n, n],
            false,
        );
        std::hint::black_box(&self.c);
        s.elapsed().as_secs_f64()
    }

    /// Floating-point operations of one product.
    pub fn flops() -> f64 {
        2.0 * (Self::N * Self::N * Self::N) as f64
    }
}

impl Default for PeakProbe {
    fn default() -> Self {
        Self::new()
    }
}

/// This machine's single-thread f32 matmul rate (FLOP/s), the median of 5 products.
pub fn matmul_peak_flops() -> f64 {
    let mut p = PeakProbe::new();
    PeakProbe::flops() / median((0..5).map(|_| p.seconds()).collect())
}

/// A rate and its share of the matmul peak measured beside it: `rounds` rounds, each
/// one product of the probe and one call of `f` (`flops` floating-point operations);
/// returns the median of `f`'s rates and the median of the two rates' ratio within a
/// round. A shared host's speed drifts from minute to minute (on the AMD EPYC the peak
/// read 50.8 to 89.8 GFLOP/s within one A/B run, `results/bench/step_ab.txt`), so only
/// rates measured side by side compare.
pub fn beside_peak(
    probe: &mut PeakProbe,
    rounds: usize,
    flops: f64,
    mut f: impl FnMut(),
) -> (f64, f64) {
    f();
    let (mut rates, mut shares) = (Vec::new(), Vec::new());
    for _ in 0..rounds.max(1) {
        let peak = PeakProbe::flops() / probe.seconds();
        let s = Instant::now();
        f();
        let rate = flops / s.elapsed().as_secs_f64();
        rates.push(rate);
        shares.push(rate / peak);
    }
    (median(rates), median(shares))
}

/// One model's figures.
#[derive(Debug, Clone)]
pub struct Report {
    /// Label.
    pub name: String,
    /// Parameters.
    pub params: usize,
    /// Seconds to encode the context.
    pub encode_s: f64,
    /// Seconds to load that context from its snapshot (validation included).
    pub snapshot_load_s: f64,
    /// Bytes of the snapshot.
    pub snapshot_bytes: usize,
    /// Seconds of a batch-1 cached step.
    pub step1_s: f64,
    /// Queries per second at batch 8.
    pub qps8: f64,
    /// Queries per second at batch 64.
    pub qps64: f64,
    /// Queries per second at batch 256 (a planner's population of 256, or four of 64).
    pub qps256: f64,
    /// Seconds of the naive full-recompute step.
    pub naive_s: f64,
    /// Bytes a batch-1 step reads (query-path weights plus the key/value cache).
    pub step_bytes: usize,
    /// Seconds to stream that many bytes.
    pub stream_s: f64,
    /// FLOP/s reached at batch 64.
    pub flops64: f64,
    /// `flops64` over the matmul peak measured beside it ([`beside_peak`]).
    pub peak_share64: f64,
    /// FLOP/s reached at batch 256.
    pub flops256: f64,
    /// `flops256` over the matmul peak measured beside it.
    pub peak_share256: f64,
}

/// Measures one model, its contexts encoded without the closed-form baseline (the
/// transformer's own cost; [`baseline_lines`] gives what each baseline adds).
pub fn measure(name: &str, model: &Model, naive_reps: usize) -> Report {
    let tr = transitions(CONTEXT, 1);
    let mut ctx = None;
    let encode_s = median_seconds(3, || {
        ctx = Some(
            Context::encode_with(model, &tr, oswm_infer::BaselineMode::None)
                .expect("valid context"),
        )
    });
    let ctx = ctx.expect("encoded");
    let snapshot = ctx.to_snapshot();
    let snapshot_load_s = median_seconds(3, || {
        Context::from_snapshot(model, &snapshot).expect("its own snapshot");
    });
    const MAX_BATCH: usize = 256;
    let mut stepper = Stepper::new(model, ctx, MAX_BATCH);
    let mut step = |b: usize| stepper.step(b);
    let step1_s = median_seconds(51, || step(1));
    let qps8 = 8.0 / median_seconds(21, || step(8));
    let mut probe = PeakProbe::new();
    let flops = query_flops(model, CONTEXT);
    let (flops64, peak_share64) = beside_peak(&mut probe, 11, 64.0 * flops, || step(64));
    let batch = MAX_BATCH as f64;
    let (flops256, peak_share256) = beside_peak(&mut probe, 5, batch * flops, || step(MAX_BATCH));
    let Stepper {
        ctx,
        states,
        actions,
        mut ns,
        mut r,
        ..
    } = stepper;
    let naive_s = median_seconds(naive_reps, || {
        predict_naive(
            model,
            &ctx,
            Queries::new(&states[..STATE_DIMS], &actions[..1]),
            Predictions::new(&mut ns[..STATE_DIMS], &mut r[..1]),
        )
        .expect("valid query");
    });
    let step_bytes = model.query_parameter_bytes() + ctx.cache_bytes();
    Report {
        name: name.to_string(),
        params: model.config.parameter_count(),
        encode_s,
        snapshot_load_s,
        snapshot_bytes: snapshot.len(),
        step1_s,
        qps8,
        qps64: flops64 / flops,
        qps256: flops256 / flops,
        naive_s,
        step_bytes,
        stream_s: stream_seconds(step_bytes),
        flops64,
        peak_share64,
        flops256,
        peak_share256,
    }
}

/// A model's cached step, ready to time at any batch up to its capacity: its context,
/// a workspace, the benchmark's queries and the buffers of their predictions.
struct Stepper<'m> {
    model: &'m Model,
    ctx: Context,
    ws: Workspace,
    /// `[capacity, STATE_DIMS]`
    states: Vec<f32>,
    /// `[capacity]` (one action dimension)
    actions: Vec<f32>,
    ns: Vec<f32>,
    r: Vec<f32>,
}

impl<'m> Stepper<'m> {
    fn new(model: &'m Model, ctx: Context, capacity: usize) -> Self {
        let q = transitions(capacity, 2);
        Stepper {
            model,
            ws: Workspace::with_capacity(model, &ctx, capacity),
            ctx,
            states: (0..capacity).flat_map(|i| q.state(i).to_vec()).collect(),
            actions: (0..capacity).flat_map(|i| q.action(i).to_vec()).collect(),
            ns: vec![0.0; capacity * STATE_DIMS],
            r: vec![0.0; capacity],
        }
    }

    /// The context of [`CONTEXT`] transitions, encoded as [`measure`] encodes it (no
    /// baseline), with room for one query.
    fn batch_one(model: &'m Model) -> Self {
        let tr = transitions(CONTEXT, 1);
        let ctx = Context::encode_with(model, &tr, oswm_infer::BaselineMode::None)
            .expect("valid context");
        Self::new(model, ctx, 1)
    }

    /// One step of the first `b` queries.
    fn step(&mut self, b: usize) {
        self.ws
            .predict(
                self.model,
                &self.ctx,
                Queries::new(&self.states[..b * STATE_DIMS], &self.actions[..b]),
                Predictions::new(&mut self.ns[..b * STATE_DIMS], &mut self.r[..b]),
            )
            .expect("valid queries");
    }
}

/// `other`'s batch-1 step over `base`'s, measured in alternation so that a drift of the
/// host (a neighbour's load, the memory bandwidth it leaves) falls on both: each of
/// `rounds` rounds times the median of 31 steps of each model, in the order of the round
/// before reversed, and gives one ratio.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairedStep {
    /// The median of the rounds' ratios.
    pub median: f64,
    /// The least round's ratio.
    pub low: f64,
    /// The greatest round's ratio.
    pub high: f64,
    /// Rounds timed.
    pub rounds: usize,
}

/// [`PairedStep`] of `other` against `base` over `rounds` rounds (at least one).
pub fn paired_step(base: &Model, other: &Model, rounds: usize) -> PairedStep {
    let (mut a, mut b) = (Stepper::batch_one(base), Stepper::batch_one(other));
    let rounds = rounds.max(1);
    let ratios: Vec<f64> = (0..rounds)
        .map(|i| {
            let (ta, tb) = if i % 2 == 0 {
                let ta = median_seconds(31, || a.step(1));
                (ta, median_seconds(31, || b.step(1)))
            } else {
                let tb = median_seconds(31, || b.step(1));
                (median_seconds(31, || a.step(1)), tb)
            };
            tb / ta
        })
        .collect();
    let low = ratios.iter().copied().fold(f64::INFINITY, f64::min);
    let high = ratios.iter().copied().fold(0.0, f64::max);
    PairedStep {
        median: median(ratios),
        low,
        high,
        rounds,
    }
}

/// The report as text lines, with the ratios.
pub fn format(r: &Report) -> String {
    format!(
        "{name}: {params} parameters, context {CONTEXT} transitions, 1 thread\n\
         \x20 context encoding        {enc:>10.2} ms\n\
         \x20 snapshot load           {snap:>10.2} ms   ({snap_mb:.1} MB; encoding is {snap_x:.0}x slower)\n\
         \x20 cached step, batch 1    {s1:>10.1} us\n\
         \x20 cached, batch 8         {q8:>10.0} queries/s\n\
         \x20 cached, batch 64        {q64:>10.0} queries/s\n\
         \x20 cached, batch 256       {q256:>10.0} queries/s\n\
         \x20 naive step (reference)  {naive:>10.1} ms   cached is {speedup:.0}x faster\n\
         \x20 batch-1 bytes read      {mb:>10.1} MB    streaming them takes {st:.1} us: step / stream = {sr:.2}\n\
         \x20 batch-64 rate           {gf:>10.1} GFLOP/s = {pct:.0} % of the matmul peak measured beside it\n\
         \x20 batch-256 rate          {gf256:>10.1} GFLOP/s = {pct256:.0} % of the matmul peak measured beside it\n",
        name = r.name,
        params = r.params,
        enc = r.encode_s * 1e3,
        snap = r.snapshot_load_s * 1e3,
        snap_mb = r.snapshot_bytes as f64 / 1e6,
        snap_x = r.encode_s / r.snapshot_load_s,
        s1 = r.step1_s * 1e6,
        q8 = r.qps8,
        q64 = r.qps64,
        q256 = r.qps256,
        naive = r.naive_s * 1e3,
        speedup = r.naive_s / r.step1_s,
        mb = r.step_bytes as f64 / 1e6,
        st = r.stream_s * 1e6,
        sr = r.step1_s / r.stream_s,
        gf = r.flops64 / 1e9,
        pct = 100.0 * r.peak_share64,
        gf256 = r.flops256 / 1e9,
        pct256 = 100.0 * r.peak_share256,
    )
}

/// Context encoding at each size of `sizes` (transitions): its time and the most heap
/// bytes it held at once (needs [`crate::memory::PeakAlloc`] as the global allocator, as
/// the `oswm` binary has), against the key/value cache it keeps.
pub fn encode_lines(model: &Model, sizes: &[usize]) -> Result<String> {
    let mut out = String::from(
        "context encoding against context size (1 thread; peak = heap bytes held at once):\n",
    );
    for &n in sizes {
        let tr = transitions(n, 11);
        let start = Instant::now();
        let (ctx, peak) = crate::memory::peak_bytes_of(|| {
            Context::encode_with(model, &tr, oswm_infer::BaselineMode::None)
        });
        let seconds = start.elapsed().as_secs_f64();
        let ctx = ctx.map_err(|source| crate::Error::Engine {
            context: format!("encoding {n} transitions: "),
            source,
        })?;
        out.push_str(&format!(
            "  {n:>7} transitions  {seconds:>9.3} s   peak {:>9.1} MB   key/value cache {:>9.1} MB   {:.0} bytes a transition\n",
            peak as f64 / 1e6,
            ctx.cache_bytes() as f64 / 1e6,
            peak as f64 / n as f64,
        ));
    }
    Ok(out)
}

/// What the closed-form baseline costs on one thread, for contexts of [`CONTEXT`]
/// transitions of an environment with every state and action slot of the model in use
/// (the most basis terms: 119 quadratic for the paper's 11 + 3) and of the benchmark's
/// 4 + 1: the encoding under each basis and under `auto` (its cross-validation
/// included), and the batch-1 step under each basis against `none`'s, the bases timed in
/// alternating rounds and each round's median kept.
pub fn baseline_lines(model: &Model) -> Result<String> {
    use oswm_infer::{BaselineMode, Basis};
    let c = model.config;
    let mut out = String::from(
        "closed-form baseline (1 thread; step = batch-1 median of 6 rounds alternating the bases, each round's order the last one's reversed):\n",
    );
    let full = wide_transitions(CONTEXT, c.max_state_dims, c.max_action_dims, 5);
    for (label, tr) in [
        ("benchmark system", transitions(CONTEXT, 5)),
        ("every slot", full),
    ] {
        let engine = |e| crate::Error::Engine {
            context: format!("baseline bench ({label}): "),
            source: e,
        };
        let mut encode = Vec::new();
        let mut ctxs = Vec::new();
        for basis in Basis::ALL {
            let s = Instant::now();
            ctxs.push(Context::encode_with(model, &tr, basis.into()).map_err(engine)?);
            encode.push(s.elapsed().as_secs_f64());
        }
        let s = Instant::now();
        let auto = Context::encode_with(model, &tr, BaselineMode::Auto).map_err(engine)?;
        let auto_s = s.elapsed().as_secs_f64();
        let (ds, da) = (tr.state_dims(), tr.action_space().dims());
        let (qs, qa) = (tr.state(3).to_vec(), tr.action(3).to_vec());
        let mut ws = Workspace::with_capacity(model, &ctxs[2], 1);
        let (mut ns, mut r) = (vec![0.0; ds], vec![0.0; 1]);
        let mut rounds = vec![Vec::new(); 3];
        for round in 0..6 {
            // Each round in the other order, so that no basis always runs first.
            let order: Vec<usize> = if round % 2 == 0 {
                vec![0, 1, 2]
            } else {
                vec![2, 1, 0]
            };
            for k in order {
                let ctx = &ctxs[k];
                rounds[k].push(median_seconds(20, || {
                    ws.predict(
                        model,
                        ctx,
                        Queries::new(&qs, &qa),
                        Predictions::new(&mut ns, &mut r),
                    )
                    .expect("a context row is a valid query");
                }));
            }
        }
        let step: Vec<f64> = rounds.into_iter().map(median).collect();
        // The baseline's own work a query (its terms and every output's dot product), timed
        // alone: the A/B of whole steps above moves by more than this between rounds.
        let f = c.features();
        let z: Vec<f32> = (0..f).map(|i| 0.1 * (i as f32 + 1.0)).collect();
        let mut y = vec![0.0f32; f];
        let own: Vec<f64> = ctxs[1..]
            .iter()
            .map(|ctx| {
                let b = ctx.baseline();
                let mut terms = vec![0.0f64; b.terms()];
                median_seconds(20, || {
                    for _ in 0..BASELINE_REPEATS {
                        b.add_to(std::hint::black_box(&z), &mut terms, &mut y);
                    }
                    std::hint::black_box(&y);
                }) / BASELINE_REPEATS as f64
            })
            .collect();
        let own_line = format!(
            "  {label}: the baseline alone a query, linear {:.2} us ({:.2} % of none's step), quadratic {:.2} us ({:.2} %)\n",
            own[0] * 1e6,
            100.0 * own[0] / step[0],
            own[1] * 1e6,
            100.0 * own[1] / step[0],
        );
        out.push_str(&format!(
            "  {label} ({ds} + {da}): terms linear {} quadratic {}; encoding none {:.3} s, linear {:.3} s, quadratic {:.3} s, auto {:.3} s (chose {}); \
             batch-1 step none {:.3} ms, linear {:.3} ms ({:+.1} %), quadratic {:.3} ms ({:+.1} %)\n",
            ctxs[1].baseline().terms(),
            ctxs[2].baseline().terms(),
            encode[0],
            encode[1],
            encode[2],
            auto_s,
            auto.baseline().name(),
            step[0] * 1e3,
            step[1] * 1e3,
            100.0 * (step[1] / step[0] - 1.0),
            step[2] * 1e3,
            100.0 * (step[2] / step[0] - 1.0),
        ));
        out.push_str(&own_line);
    }
    Ok(out)
}

/// Baseline evaluations per timed sample: one takes well under a microsecond.
const BASELINE_REPEATS: usize = 1000;

/// Random transitions of a smooth system of `ds` states and `da` actions.
fn wide_transitions(n: usize, ds: usize, da: usize, seed: u64) -> Transitions {
    let mut rng = Rng::new(seed, &[]);
    let mut tr = Transitions::new(ds, ActionSpace::Continuous { dims: da }).expect("valid dims");
    for i in 0..n {
        let s: Vec<f32> = (0..ds).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let a: Vec<f32> = (0..da).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let ns: Vec<f32> = s
            .iter()
            .enumerate()
            .map(|(j, v)| 0.9 * v + 0.1 * a[j % da] + 0.05 * s[(j + 1) % ds] * v)
            .collect();
        tr.push(&s, &a, &ns, -s[0] * s[0], i % 50 == 0)
            .expect("finite rows");
    }
    tr
}

/// The context ensemble's cost on one thread: for each member count, the encoding time,
/// the key/value bytes and the batch-1 and batch-64 query times (every member queried).
pub fn ensemble_lines(model: &Model, members: &[usize]) -> Result<String> {
    use oswm_infer::{ContextEnsemble, EnsemblePrediction, EnsembleWorkspace, Resample};
    let tr = transitions(CONTEXT, 7);
    let mut out = String::from(
        "context ensemble (bootstrap members of 1,000 transitions; mean and std of every output):\n",
    );
    for &k in members {
        let mut ens = None;
        let encode_s = median_seconds(1, || {
            let mut rng = Rng::new(1, &[k as u64]);
            ens = Some(ContextEnsemble::encode_with(
                model,
                &tr,
                (k, Resample::Bootstrap, oswm_infer::BaselineMode::None),
                &mut rng,
            ));
        });
        let ens = ens.expect("ran").map_err(|source| crate::Error::Engine {
            context: format!("ensemble of {k}: "),
            source,
        })?;
        let step = |b: usize| -> Result<f64> {
            let mut ws = EnsembleWorkspace::with_capacity(model, &ens, b);
            let s = vec![0.1f32; b * STATE_DIMS];
            let a = vec![0.2f32; b];
            let (mut ns, mut sd, mut r, mut rs) = (
                vec![0.0; b * STATE_DIMS],
                vec![0.0; b * STATE_DIMS],
                vec![0.0; b],
                vec![0.0; b],
            );
            let mut failed = None;
            let t = median_seconds(5, || {
                let mut p = EnsemblePrediction {
                    next_states: &mut ns,
                    next_state_std: &mut sd,
                    rewards: &mut r,
                    reward_std: &mut rs,
                };
                if let Err(e) = ws.predict(model, &ens, Queries::new(&s, &a), &mut p) {
                    failed = Some(e);
                }
            });
            failed.map_or(Ok(t), |e| Err(e.into()))
        };
        let (t1, t64) = (step(1)?, step(64)?);
        out.push_str(&format!(
            "  K = {k}: encode {:.1} ms, K/V cache {:.1} MB, batch-1 query {:.3} ms, batch-64 {:.3} ms\n",
            encode_s * 1e3,
            ens.cache_bytes() as f64 / 1e6,
            t1 * 1e3,
            t64 * 1e3
        ));
    }
    Ok(out)
}

/// The environments whose sizes the planning benchmark runs at: CartPole-v0 (4 state
/// dims, 2 discrete actions) and Pendulum-v1 (3 state dims, 1 continuous action), each
/// with its known cost.
pub const PLANNING_ENVS: [&str; 2] = ["CartPole-v0", "Pendulum-v1"];

/// A world model that counts the queries (rows) it answers, so that a planner's
/// throughput is counted rather than derived from its configuration.
struct Counted<D> {
    inner: D,
    queries: usize,
}

impl<D: Dynamics> Dynamics for Counted<D> {
    fn state_dims(&self) -> usize {
        self.inner.state_dims()
    }
    fn action_space(&self) -> ActionSpace {
        self.inner.action_space()
    }
    fn step_batch(
        &mut self,
        Queries { states, actions }: Queries<'_>,
        Predictions {
            next_states: next,
            rewards,
        }: Predictions<'_>,
    ) -> core::result::Result<(), oswm_infer::Error> {
        self.queries += rewards.len();
        self.inner.step_batch(
            Queries::new(states, actions),
            Predictions::new(next, rewards),
        )
    }
}

/// One model's planning figures at one environment's size.
#[derive(Debug, Clone)]
pub struct PlanningReport {
    /// The median control step (one whole plan), s.
    pub step_s: f64,
    /// The slowest control step, s.
    pub worst_s: f64,
    /// Model queries (rows) a control step asks.
    pub queries_per_step: f64,
    /// Model queries answered per second, the median over the timed steps.
    pub queries_per_s: f64,
    /// Those queries' FLOP/s over the matmul peak measured beside each step.
    pub peak_share: f64,
}

/// Times `steps` control steps of the engine's planner (`config`) at `env`'s size on one
/// thread: a context of 1,000 random transitions of the real environment encoded once
/// (under the model's own baseline), the planner replanning from successive real states
/// of a random-action trajectory, each step timed beside a matmul peak product
/// ([`beside_peak`]).
pub fn planning_report(
    model: &Model,
    env: &str,
    config: oswm_infer::plan::PlanConfig,
    steps: usize,
) -> Result<PlanningReport> {
    use oswm_infer::plan::{ContextDynamics, Planner};
    let engine = |e| crate::Error::Engine {
        context: format!("planning bench ({env}): "),
        source: e,
    };
    let tr = crate::world_model::paper_context(env, CONTEXT, &mut Rng::new(0, &[1]))?;
    let ctx = Context::encode(model, &tr).map_err(engine)?;
    let dynamics = ContextDynamics::new(model, &ctx, config.population).map_err(engine)?;
    let mut dynamics = Counted {
        inner: dynamics,
        queries: 0,
    };
    let mut real = crate::protocol::make(env)?;
    let actions = crate::plan::plan_actions(real.action_space());
    let mut planner = Planner::new(&dynamics, actions, config).map_err(engine)?;
    let mut cost = crate::plan::KnownCost::new(env)
        .ok_or_else(|| crate::Error::invalid(format!("no known cost for {env}")))?;
    let mut rng = Rng::new(0, &[2]);
    let mut state = real.reset(&mut Rng::new(0, &[3]));
    let mut probe = PeakProbe::new();
    let flops = query_flops(model, CONTEXT);
    let (mut times, mut rates, mut shares) = (Vec::new(), Vec::new(), Vec::new());
    // The first plan fills the warm start: setup, not timed.
    for step in 0..=steps.max(1) {
        let peak = PeakProbe::flops() / probe.seconds();
        let before = dynamics.queries;
        let started = Instant::now();
        let planned = planner
            .plan(
                &mut dynamics,
                &state,
                &mut oswm_infer::NeverTerminates,
                &mut cost,
                &mut rng,
            )
            .map_err(engine)?;
        let seconds = started.elapsed().as_secs_f64();
        let action = planned.to_vec();
        let queries = (dynamics.queries - before) as f64;
        if step > 0 {
            times.push(seconds);
            rates.push(queries / seconds);
            shares.push(queries * flops / seconds / peak);
        }
        let s = real.step(&action)?;
        state.copy_from_slice(&s.observation);
        if s.terminated || s.truncated {
            state = real.reset(&mut rng);
        }
    }
    let queries_per_step = dynamics.queries as f64 / (times.len() + 1) as f64;
    let worst_s = times.iter().copied().fold(0.0, f64::max);
    Ok(PlanningReport {
        step_s: median(times),
        worst_s,
        queries_per_step,
        queries_per_s: median(rates),
        peak_share: median(shares),
    })
}

/// Planning throughput of each model (label, model) at [`PLANNING_ENVS`]' sizes: control
/// steps per second, model queries per second and their share of the matmul peak, for
/// `oswm plan`'s defaults of the environment (its planner, P=100 I=3 at its horizon) and
/// for the control-loop setting of `examples/control_loop.rs` (P=64 I=2, the same planner
/// and horizon).
pub fn planning_lines(models: &[(&str, &Model)], steps: usize) -> Result<String> {
    use oswm_infer::plan::PlanConfig;
    let mut out = format!(
        "planning (1 thread; the engine's planner, known cost, context of {CONTEXT} real random transitions; median of {steps} control steps):\n"
    );
    for env in PLANNING_ENVS {
        let d = crate::protocol::plan_defaults(env);
        let settings =
            [(d.population, d.iterations), (64, 2)].map(|(population, iterations)| PlanConfig {
                method: d.method,
                horizon: d.horizon,
                population,
                iterations,
                ..PlanConfig::default()
            });
        for config in settings {
            let setting = format!(
                "{} H={} P={} I={}",
                config.method.name().to_uppercase(),
                config.horizon,
                config.population,
                config.iterations
            );
            for (label, model) in models {
                let r = planning_report(model, env, config, steps)?;
                out.push_str(&format!(
                    "  {env}, {setting}, {label}: control step {:.1} ms (worst {:.1}) = {:.1} steps/s; {:.0} queries a step, {:.0} queries/s = {:.0} % of the matmul peak measured beside it\n",
                    r.step_s * 1e3,
                    r.worst_s * 1e3,
                    1.0 / r.step_s,
                    r.queries_per_step,
                    r.queries_per_s,
                    100.0 * r.peak_share,
                ));
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_probe_measured_beside_itself_is_its_own_peak() {
        // The same product on both sides of every round: its share of the peak is 1
        // but for the host's noise (a wrong FLOP count or a swapped ratio is far off).
        let mut probe = PeakProbe::new();
        let mut other = PeakProbe::new();
        let (rate, share) = beside_peak(&mut probe, 5, PeakProbe::flops(), || {
            other.seconds();
        });
        assert!(rate > 0.0 && rate.is_finite(), "{rate}");
        assert!((0.33..3.0).contains(&share), "{share}");
    }

    /// The paired ratio's parts are consistent whatever the host's noise: the median lies
    /// between the least and the greatest round, every one positive and finite.
    #[test]
    fn a_paired_step_ratio_lies_within_its_rounds() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../models/small/model.safetensors"
        );
        let m = Model::from_safetensors(&std::fs::read(path).unwrap()).unwrap();
        let r = paired_step(&m, &m, 3);
        assert_eq!(r.rounds, 3);
        assert!(r.low > 0.0 && r.high.is_finite(), "{r:?}");
        assert!(r.low <= r.median && r.median <= r.high, "{r:?}");
    }
}
