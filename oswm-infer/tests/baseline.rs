//! The closed-form baseline through the whole engine: `none` is the engine of before bit
//! for bit (against a snapshot that engine wrote), an exactly linear system is predicted
//! to float precision, queries far off the context stay bounded, every query path adds the
//! baseline back, snapshots carry it, and the weight metadata names it.

use oswm_infer::{
    predict_naive, ActionSpace, BaselineMode, Basis, BasisScores, Context, Error, FoldScore, Model,
    NeverTerminates, Simulator, SimulatorOptions, Transitions, Workspace,
};
use oswm_infer::{Predictions, Queries};
use std::path::PathBuf;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures")
        .join(name)
}

fn model(name: &str) -> Model {
    Model::from_safetensors(&std::fs::read(fixture(name)).unwrap()).unwrap()
}

/// `fixtures/context.csv` (64 transitions, episodes of 16) as the fixture generator
/// pushed them: the values are printed in Rust's shortest round-trip form.
fn fixture_context() -> Transitions {
    let text = std::fs::read_to_string(fixture("context.csv")).unwrap();
    let mut tr = Transitions::new(3, ActionSpace::Continuous { dims: 1 }).unwrap();
    for (i, line) in text.lines().skip(1).enumerate() {
        let v: Vec<f32> = line.split(',').map(|x| x.parse().unwrap()).collect();
        tr.push(&v[0..3], &v[3..4], &v[4..7], v[7], i % 16 == 0)
            .unwrap();
    }
    tr
}

/// A small deterministic generator in [-1, 1).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

/// An exactly linear system: `s' = A s + B a`, `r = c·s + d a`.
fn linear_step(s: &[f32], a: f32) -> ([f32; 3], f32) {
    let ns = [
        0.9 * s[0] + 0.1 * s[1] + 0.05 * a,
        -0.2 * s[0] + 0.95 * s[1] + 0.3 * s[2],
        0.5 * s[2] - 0.4 * a + 0.01,
    ];
    (ns, s[0] - 0.5 * s[1] + 0.25 * a)
}

/// A system with quadratic terms (and a product with the action).
fn quadratic_step(s: &[f32], a: f32) -> ([f32; 3], f32) {
    let ns = [
        s[0] + 0.1 * s[1] * s[1],
        s[1] - 0.2 * s[0] * a,
        0.8 * s[2] + 0.3 * s[0] * s[0],
    ];
    (ns, -(s[0] * s[0]) - 0.1 * a * a)
}

type Step = fn(&[f32], f32) -> ([f32; 3], f32);

fn transitions(step: Step, n: usize, seed: u64) -> Transitions {
    let mut g = Lcg(seed);
    let mut tr = Transitions::new(3, ActionSpace::Continuous { dims: 1 }).unwrap();
    for i in 0..n {
        let s = [g.next(), g.next(), g.next()];
        let a = 2.0 * g.next();
        let (ns, r) = step(&s, a);
        tr.push(&s, &[a], &ns, r, i == 0).unwrap();
    }
    tr
}

/// `b` queries inside the context's range: states, actions.
fn queries(b: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
    let mut g = Lcg(seed);
    let s: Vec<f32> = (0..3 * b).map(|_| 0.9 * g.next()).collect();
    let a: Vec<f32> = (0..b).map(|_| 1.8 * g.next()).collect();
    (s, a)
}

fn predict(model: &Model, ctx: &Context, s: &[f32], a: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let b = a.len();
    let (mut ns, mut r) = (vec![0.0; 3 * b], vec![0.0; b]);
    Workspace::new()
        .predict(
            model,
            ctx,
            Queries::new(s, a),
            Predictions::new(&mut ns, &mut r),
        )
        .unwrap();
    (ns, r)
}

/// Largest error of the predictions against `step`, relative to the targets' spread.
fn worst_error(model: &Model, ctx: &Context, step: Step) -> f32 {
    let (s, a) = queries(40, 99);
    let (ns, r) = predict(model, ctx, &s, &a);
    let mut worst = 0.0f32;
    for i in 0..a.len() {
        let (want, want_r) = step(&s[3 * i..3 * i + 3], a[i]);
        for j in 0..3 {
            worst = worst.max((ns[3 * i + j] - want[j]).abs());
        }
        worst = worst.max((r[i] - want_r).abs());
    }
    worst
}

#[test]
fn none_encodes_bit_for_bit_what_the_engine_wrote_before_the_baseline() {
    // `fixtures/tiny-context-v2.snapshot` is a version-2 snapshot the engine wrote before
    // the baseline existed (the regeneration example wrote it then; it is kept, not
    // regenerated). Its statistics and
    // normalised rows must be what `none` computes now, bit for bit: the naive oracle
    // reads only those (it recomputes every key and value with today's kernels), so its
    // predictions on the two contexts must be equal. The cached keys and values were
    // computed by the kernels of that day, so the cached path agrees to rounding.
    let m = model("tiny.safetensors");
    let old = std::fs::read(fixture("tiny-context-v2.snapshot")).unwrap();
    assert_eq!(old[8], 2, "the fixture is a version-2 snapshot");
    let fresh = Context::encode_with(&m, &fixture_context(), BaselineMode::None).unwrap();
    let new = fresh.to_snapshot();
    assert_eq!((new[8], new.len()), (4, old.len() + 8 + 4));
    // postcard writes a `none` baseline as its variant and seven empty sequences; the
    // checksum follows.
    assert_eq!(&new[new.len() - 12..new.len() - 4], &[0u8; 8]);
    let loaded = Context::from_snapshot(&m, &old).unwrap();
    assert_eq!(loaded.baseline().basis(), Basis::None);
    assert_eq!(loaded.x_stats(), fresh.x_stats());
    assert_eq!(loaded.y_stats(), fresh.y_stats());
    let (s, a) = queries(12, 5);
    let naive = |ctx: &Context| {
        let (mut ns, mut r) = (vec![0.0; 36], vec![0.0; 12]);
        predict_naive(
            &m,
            ctx,
            Queries::new(&s, &a),
            Predictions::new(&mut ns, &mut r),
        )
        .unwrap();
        (ns, r)
    };
    assert_eq!(naive(&loaded), naive(&fresh));
    let (cached_old, cached_new) = (predict(&m, &loaded, &s, &a), predict(&m, &fresh, &s, &a));
    for (x, y) in cached_old.0.iter().zip(&cached_new.0) {
        assert!((x - y).abs() < 1e-5, "{x} vs {y}");
    }
}

#[test]
fn an_exactly_linear_system_is_predicted_to_float_precision() {
    for file in [
        "tiny.safetensors",
        "tiny-delta.safetensors",
        "tiny-int8.safetensors",
    ] {
        let m = model(file);
        let tr = transitions(linear_step, 200, 1);
        let none = worst_error(
            &m,
            &Context::encode_with(&m, &tr, BaselineMode::None).unwrap(),
            linear_step,
        );
        let linear = Context::encode_with(&m, &tr, BaselineMode::Linear).unwrap();
        assert_eq!(linear.baseline().basis(), Basis::Linear);
        let err = worst_error(&m, &linear, linear_step);
        assert!(err < 2e-5, "{file}: linear baseline error {err}");
        assert!(none > 1e3 * err, "{file}: none {none} against linear {err}");
    }
}

#[test]
fn auto_picks_a_fit_for_a_fitted_system_and_none_for_a_tiny_context() {
    let m = model("tiny.safetensors");
    let lin = Context::choose_bases(&m, &transitions(linear_step, 200, 2)).unwrap();
    assert!(lin.iter().all(|b| *b != Basis::None), "{lin:?}");
    let quad = Context::choose_bases(&m, &transitions(quadratic_step, 300, 3)).unwrap();
    assert_eq!(quad, [Basis::Quadratic; 4]);
    let small = Context::choose_bases(&m, &transitions(linear_step, 9, 4)).unwrap();
    assert_eq!(small, [Basis::None; 4]);
    let auto =
        Context::encode_with(&m, &transitions(quadratic_step, 300, 3), BaselineMode::Auto).unwrap();
    assert_eq!(auto.baseline().basis(), Basis::Quadratic);
    assert!(worst_error(&m, &auto, quadratic_step) < 1e-4);
}

#[test]
fn queries_far_off_the_context_stay_bounded() {
    let m = model("tiny.safetensors");
    let ctx = Context::encode_with(
        &m,
        &transitions(quadratic_step, 300, 6),
        BaselineMode::Quadratic,
    )
    .unwrap();
    for scale in [10.0f32, 1e3, 1e6, 1e12] {
        let s = [scale, -scale, scale];
        let (ns, r) = predict(&m, &ctx, &s, &[scale]);
        for v in ns.iter().chain(&r) {
            // The context's states lie in [-1, 1]: a square would reach scale², the
            // clipped quadratic terms leave the linear part's growth.
            assert!(
                v.is_finite() && v.abs() < 10.0 * scale,
                "scale {scale}: {v}"
            );
        }
    }
}

#[test]
fn every_query_path_adds_the_baseline_back() {
    for file in ["tiny.safetensors", "tiny-f16.safetensors"] {
        let m = model(file);
        let tr = transitions(quadratic_step, 120, 7);
        let ctx = Context::encode_with(&m, &tr, BaselineMode::Quadratic).unwrap();
        let (s, a) = queries(8, 8);
        let (ns, r) = predict(&m, &ctx, &s, &a);
        let (mut ns2, mut r2) = (vec![0.0; 24], vec![0.0; 8]);
        predict_naive(
            &m,
            &ctx,
            Queries::new(&s, &a),
            Predictions::new(&mut ns2, &mut r2),
        )
        .unwrap();
        for (x, y) in ns.iter().chain(&r).zip(ns2.iter().chain(&r2)) {
            assert!((x - y).abs() < 1e-5, "{file}: cached {x} naive {y}");
        }
        // One query at a time gives what the batch gives.
        for i in 0..8 {
            let (one, one_r) = predict(&m, &ctx, &s[3 * i..3 * i + 3], &a[i..i + 1]);
            assert_eq!(one, ns[3 * i..3 * i + 3].to_vec());
            assert_eq!(one_r[0], r[i]);
        }
        // The simulator steps through the same path.
        let mut sim = Simulator::new(
            &m,
            &ctx,
            NeverTerminates,
            SimulatorOptions {
                max_steps: 10,
                round_states: false,
            },
        )
        .unwrap();
        let start = [0.2f32, -0.3, 0.4];
        sim.reset(&start).unwrap();
        let step = sim.step(&[0.5]).unwrap();
        let (want, want_r) = predict(&m, &ctx, &start, &[0.5]);
        assert_eq!(sim.state(), &want[..]);
        assert_eq!(step.reward, want_r[0]);
    }
}

#[test]
fn a_snapshot_carries_the_baseline_and_refuses_trailing_bytes() {
    let m = model("tiny.safetensors");
    let ctx = Context::encode_with(
        &m,
        &transitions(quadratic_step, 80, 9),
        BaselineMode::Quadratic,
    )
    .unwrap();
    let bytes = ctx.to_snapshot();
    let back = Context::from_snapshot(&m, &bytes).unwrap();
    assert_eq!(back.baseline(), ctx.baseline());
    let (s, a) = queries(6, 10);
    assert_eq!(predict(&m, &back, &s, &a), predict(&m, &ctx, &s, &a));
    // Anything after a version-4 snapshot moves its checksum: refused as damaged.
    let mut longer = bytes.clone();
    longer.push(0);
    let e = Context::from_snapshot(&m, &longer).unwrap_err();
    assert!(matches!(e, Error::Checksum { .. }), "{e}");
    let mut twice = bytes.clone();
    twice.extend_from_slice(&bytes);
    assert!(matches!(
        Context::from_snapshot(&m, &twice),
        Err(Error::Checksum { .. })
    ));
    // A version-3 snapshot (the same body, no checksum) loads, and refuses trailing bytes.
    let mut v3 = bytes[..bytes.len() - 4].to_vec();
    assert_eq!(v3[8], 4);
    v3[8] = 3;
    assert_eq!(
        Context::from_snapshot(&m, &v3).unwrap().baseline(),
        ctx.baseline()
    );
    v3.push(0);
    let e = Context::from_snapshot(&m, &v3).unwrap_err();
    assert!(e.to_string().contains("trailing bytes"), "{e}");
}

#[test]
fn every_damaged_byte_of_a_snapshot_is_refused() {
    // 89 of 246 single-byte mutations of a version-3 snapshot changed its predictions and
    // loaded; with the checksum, none loads.
    let m = model("tiny.safetensors");
    let ctx = Context::encode_with(&m, &fixture_context(), BaselineMode::Linear).unwrap();
    let bytes = ctx.to_snapshot();
    for at in 0..bytes.len() {
        let mut damaged = bytes.clone();
        damaged[at] = damaged[at].wrapping_add(1 + (at % 251) as u8);
        assert!(
            Context::from_snapshot(&m, &damaged).is_err(),
            "a change of byte {at} of {} loaded",
            bytes.len()
        );
    }
}

/// The fixture model's bytes with `oswm.baseline` set to `value` in its metadata.
fn with_baseline_metadata(value: &str) -> Vec<u8> {
    let bytes = std::fs::read(fixture("tiny.safetensors")).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    header["__metadata__"]["oswm.baseline"] = value.into();
    let mut h = serde_json::to_vec(&header).unwrap();
    while !h.len().is_multiple_of(8) {
        h.push(b' ');
    }
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&h);
    out.extend_from_slice(&bytes[8 + n..]);
    out
}

#[test]
fn the_metadata_names_the_baseline_contexts_are_encoded_with() {
    assert_eq!(
        model("tiny.safetensors").config.baseline,
        BaselineMode::None
    );
    for mode in BaselineMode::ALL {
        let m = Model::from_safetensors(&with_baseline_metadata(mode.name())).unwrap();
        assert_eq!(m.config.baseline, mode);
        let tr = transitions(linear_step, 100, 11);
        let ctx = Context::encode(&m, &tr).unwrap();
        match mode.fixed() {
            Some(b) => assert_eq!(ctx.baseline().basis(), b),
            None => assert_eq!(
                ctx.baseline().bases(),
                Context::choose_bases(&m, &tr).unwrap()
            ),
        }
    }
    let e = Model::from_safetensors(&with_baseline_metadata("cubic")).unwrap_err();
    assert!(
        matches!(
            e,
            Error::BadMetadata {
                key: "oswm.baseline",
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn a_linear_baseline_reproduces_the_trainers_forward_with_it() {
    // `fixtures/expected-linear.csv`: oswm-train's own forward over the fixture context
    // with the linear fit (examples/regenerate_fixtures.rs), the model's second
    // implementation beside the engine.
    let m = model("tiny.safetensors");
    let ctx = Context::encode_with(&m, &fixture_context(), BaselineMode::Linear).unwrap();
    let q = std::fs::read_to_string(fixture("queries.csv")).unwrap();
    let want = std::fs::read_to_string(fixture("expected-linear.csv")).unwrap();
    let rows = |t: &str| -> Vec<Vec<f32>> {
        t.lines()
            .skip(1)
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect()
    };
    let (q, want) = (rows(&q), rows(&want));
    assert_eq!(q.len(), want.len());
    let s: Vec<f32> = q.iter().flat_map(|r| r[..3].to_vec()).collect();
    let a: Vec<f32> = q.iter().map(|r| r[3]).collect();
    let (ns, r) = predict(&m, &ctx, &s, &a);
    let (mut ns2, mut r2) = (vec![0.0; ns.len()], vec![0.0; r.len()]);
    predict_naive(
        &m,
        &ctx,
        Queries::new(&s, &a),
        Predictions::new(&mut ns2, &mut r2),
    )
    .unwrap();
    for (i, w) in want.iter().enumerate() {
        for (path, (ns, r)) in [("cached", (&ns, &r)), ("naive", (&ns2, &r2))] {
            let got = [ns[3 * i], ns[3 * i + 1], ns[3 * i + 2], r[i]];
            for (g, e) in got.iter().zip(w) {
                assert!((g - e).abs() < 1e-5, "{path} row {i}: {g} vs {e}");
            }
        }
    }
}

#[test]
fn each_output_takes_its_own_basis() {
    // States linear in the inputs, a reward that steps where s0 crosses 0: the states
    // take a fit, the reward reads its target whole.
    let m = model("tiny.safetensors");
    let step: Step = |s, a| (linear_step(s, a).0, if s[0] > 0.0 { 1.0 } else { 0.0 });
    let tr = transitions(step, 300, 12);
    let mixed = [Basis::Linear, Basis::Linear, Basis::Linear, Basis::None];
    let ctx = Context::encode_bases(&m, &tr, &mixed).unwrap();
    assert_eq!(ctx.baseline().bases(), mixed);
    assert_eq!(ctx.baseline().name(), "linear,linear,linear,none");
    let all_linear = Context::encode_with(&m, &tr, BaselineMode::Linear).unwrap();
    let (s, a) = queries(40, 13);
    let (ns_mixed, _) = predict(&m, &ctx, &s, &a);
    let (ns_linear, _) = predict(&m, &all_linear, &s, &a);
    // The states as the all-linear fit has them (the transformer reads every output's
    // target jointly, so only near)...
    for (x, y) in ns_mixed.iter().zip(&ns_linear) {
        assert!((x - y).abs() < 1e-3, "{x} vs {y}");
    }
    // ... and the fit leaves the reward (the last slot) alone: no term, no intercept.
    let f = m.config.features();
    let mut z = vec![0.0f32; f];
    z[..3].copy_from_slice(&[0.5, -0.5, 0.25]);
    let fitted = ctx.baseline().predict(&z, f);
    assert_eq!(fitted[f - 1], 0.0);
    assert!(fitted[0] != 0.0);
    assert!(all_linear.baseline().predict(&z, f)[f - 1] != 0.0);
    let bad = Context::encode_bases(&m, &tr, &[Basis::Linear; 3]).unwrap_err();
    assert_eq!(
        bad,
        Error::BaselineBases {
            expected: 4,
            found: 3
        }
    );
    // A snapshot keeps the bases.
    let back = Context::from_snapshot(&m, &ctx.to_snapshot()).unwrap();
    assert_eq!(back.baseline(), ctx.baseline());
}

#[test]
fn a_rollout_of_an_unstable_fit_stays_finite() {
    // s' = 1.5 s: the linear fit is exact, and a rollout inside the model would reach
    // 1.5^500 ≈ 1e88 (past f32) without the linear terms' clip far off the context.
    let m = model("tiny.safetensors");
    let unstable: Step = |s, a| ([1.5 * s[0], 1.5 * s[1] + 0.1 * a, 1.5 * s[2]], s[0]);
    let ctx =
        Context::encode_with(&m, &transitions(unstable, 200, 14), BaselineMode::Linear).unwrap();
    let options = SimulatorOptions {
        max_steps: 500,
        round_states: false,
    };
    let mut sim = Simulator::new(&m, &ctx, NeverTerminates, options).unwrap();
    sim.reset(&[0.5, -0.5, 0.25]).unwrap();
    let mut largest = 0.0f32;
    for t in 0..499 {
        let step = sim.step(&[0.5]).unwrap_or_else(|e| panic!("step {t}: {e}"));
        assert!(step.reward.is_finite());
        largest = sim.state().iter().fold(largest, |a, v| a.max(v.abs()));
    }
    // Bounded by the fit at the clip's edge (about 1.5 x 21 times the context's range).
    assert!(largest < 1e3, "{largest}");
}

#[test]
fn a_per_output_mixture_is_taken_only_where_it_wins_as_a_whole() {
    // Two outputs on four blocks: the first output's error is lowest under `linear`,
    // the second's under `none`, and over both `linear` is best: the candidate mixture is
    // [linear, none], the single basis `linear` (geometric mean over the outputs
    // sqrt(0.1 * 0.5) = 0.224, against none's 0.632 and quadratic's 0.346).
    let fold = |first: [f64; 3], second: [f64; 3]| FoldScore {
        rows: 40,
        errors: vec![first, second],
    };
    let folds = vec![fold([1.0, 0.1, 0.2], [0.4, 0.5, 0.6]); 4];
    let scores = |mixture: Option<f64>| BasisScores {
        folds: folds.clone(),
        outputs: 2,
        terms: [0, 3, 6],
        mixture: mixture.map(|e| (vec![Basis::Linear, Basis::None], vec![e; 4])),
    };
    let s = scores(None);
    assert_eq!(s.uniform(), Basis::Linear);
    assert_eq!(s.per_output(), [Basis::Linear, Basis::None]);
    // Without the mixture's own score, one basis for every output.
    assert_eq!(s.choice(), [Basis::Linear; 2]);
    // Scored whole, the mixture is taken where it beats `linear`'s 0.224, not otherwise.
    assert_eq!(scores(Some(0.2)).choice(), [Basis::Linear, Basis::None]);
    assert_eq!(scores(Some(0.25)).choice(), [Basis::Linear; 2]);
    // The geometric mean, not the arithmetic one: an output fitted 1e6x better decides
    // where the arithmetic mean cannot see it (by the latter `none`, 0.255, would beat
    // `linear`, 0.3).
    let fitted = BasisScores {
        folds: vec![fold([1e-2, 1e-8, 1e-8], [0.5, 0.6, 0.9]); 4],
        ..scores(None)
    };
    assert_eq!(fitted.uniform(), Basis::Linear);
    // A context too small to judge: no blocks, `none`.
    let empty = BasisScores {
        folds: Vec::new(),
        outputs: 2,
        terms: [0; 3],
        mixture: None,
    };
    assert_eq!(empty.choice(), [Basis::None; 2]);
}

#[test]
fn auto_scores_the_mixture_it_considers_on_every_block() {
    // States linear in the inputs, a reward of 1 where |s0| > 0.5 (even in s0, so no
    // linear fit explains any of it): the per-output candidate differs between the
    // outputs, so it is encoded and scored on each block.
    let m = model("tiny.safetensors");
    let step: Step = |s, a| {
        (
            linear_step(s, a).0,
            if s[0].abs() > 0.5 { 1.0 } else { 0.0 },
        )
    };
    let tr = transitions(step, 300, 12);
    let scores = Context::basis_scores(&m, &tr).unwrap();
    let per_output = scores.per_output();
    match &scores.mixture {
        Some((bases, errors)) => {
            assert_eq!(bases, &per_output);
            assert_eq!(errors.len(), scores.folds.len());
            assert!(
                errors.iter().all(|e| e.is_finite() && *e >= 0.0),
                "{errors:?}"
            );
        }
        None => assert!(
            per_output.iter().all(|b| *b == per_output[0]),
            "{per_output:?}"
        ),
    }
    assert!(
        per_output.iter().any(|b| *b != per_output[0]),
        "{per_output:?}"
    );
}
