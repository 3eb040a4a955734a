//! The engine's context, query and simulator behaviour.

use oswm_infer::config::ModelConfig;
use oswm_infer::{
    predict_naive, ActionSpace, Context, Error, Model, Simulator, SimulatorOptions, Transitions,
    Workspace,
};
use oswm_infer::{Predictions, Queries};
use oswm_rng::Rng;
use oswm_train::export::{to_safetensors, ExportDtype};
use oswm_train::network::Network;
use oswm_train::params::{init_params, Init};

fn fixture_model() -> Model {
    Model::from_safetensors(
        &std::fs::read(concat!(
            concat!(env!("CARGO_MANIFEST_DIR"), "/.."),
            "/fixtures/tiny.safetensors"
        ))
        .unwrap(),
    )
    .unwrap()
}

fn transitions(n: usize, ds: usize, space: ActionSpace, seed: u64) -> Transitions {
    let mut rng = Rng::new(seed, &[]);
    let mut tr = Transitions::new(ds, space).unwrap();
    for i in 0..n {
        let s: Vec<f32> = (0..ds).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let a: Vec<f32> = match space {
            ActionSpace::Discrete { n } => vec![rng.below(n) as f32],
            ActionSpace::Continuous { dims } => {
                (0..dims).map(|_| rng.range_f32(-1.0, 1.0)).collect()
            }
        };
        let ns: Vec<f32> = s.iter().map(|v| v + 0.1 * a[0]).collect();
        tr.push(&s, &a, &ns, s[0], i % 5 == 0).unwrap();
    }
    tr
}

#[test]
fn context_rejects_bad_input() {
    let model = fixture_model();
    let space = ActionSpace::Continuous { dims: 1 };
    assert_eq!(
        Context::encode(&model, &transitions(1, 2, space, 1)).unwrap_err(),
        Error::ContextTooSmall(1)
    );
    assert!(matches!(
        Context::encode(&model, &transitions(5, 12, space, 1)).unwrap_err(),
        Error::DimsOutOfRange { what: "state", .. }
    ));
    assert!(matches!(
        Context::encode(
            &model,
            &transitions(5, 2, ActionSpace::Continuous { dims: 4 }, 1)
        )
        .unwrap_err(),
        Error::DimsOutOfRange { what: "action", .. }
    ));
    let mut tr = Transitions::new(2, space).unwrap();
    assert!(matches!(
        tr.push(&[0.0], &[0.0], &[0.0, 0.0], 0.0, true),
        Err(Error::RowLength { .. })
    ));
    assert!(matches!(
        tr.push(&[0.0, 0.0], &[0.0, 1.0], &[0.0, 0.0], 0.0, true),
        Err(Error::RowLength { .. })
    ));
    assert!(matches!(
        tr.push(&[f32::NAN, 0.0], &[0.0], &[0.0, 0.0], 0.0, true),
        Err(Error::NonFinite { .. })
    ));
    assert!(matches!(
        tr.push(&[0.0, 0.0], &[0.0], &[0.0, 0.0], f32::INFINITY, true),
        Err(Error::NonFinite { .. })
    ));
    let mut d = Transitions::new(2, ActionSpace::Discrete { n: 3 }).unwrap();
    assert!(matches!(
        d.push(&[0.0, 0.0], &[1.5], &[0.0, 0.0], 0.0, true),
        Err(Error::BadDiscreteAction { .. })
    ));
    assert!(matches!(
        d.push(&[0.0, 0.0], &[3.0], &[0.0, 0.0], 0.0, true),
        Err(Error::BadDiscreteAction { .. })
    ));
    assert!(Transitions::new(0, space).is_err());
}

#[test]
fn a_constant_feature_normalises_to_zero_and_predicts_its_value() {
    let model = fixture_model();
    let mut tr = Transitions::new(2, ActionSpace::Continuous { dims: 1 }).unwrap();
    for i in 0..20 {
        // The second state dim never varies (the reference maps it to 3.4e38 when queried
        // off its constant).
        tr.push(
            &[i as f32, 5.0],
            &[1.0],
            &[i as f32 + 1.0, 5.0],
            2.0,
            i == 0,
        )
        .unwrap();
    }
    let ctx = Context::encode(&model, &tr).unwrap();
    assert_eq!(ctx.x_stats().std[1], 0.0);
    let (mut ns, mut r) = ([0.0; 2], [0.0]);
    Workspace::new()
        .predict(
            &model,
            &ctx,
            Queries::new(&[3.0, 7.0], &[0.0]),
            Predictions::new(&mut ns, &mut r),
        )
        .unwrap();
    assert_eq!(
        ns[1], 5.0,
        "a constant next-state feature predicts its constant"
    );
    assert_eq!(r[0], 2.0, "a constant reward predicts its constant");
    assert!(ns[0].is_finite());
}

#[test]
fn cached_equals_naive_for_many_shapes() {
    let model = fixture_model();
    for (k, (ds, space)) in [
        (1, ActionSpace::Continuous { dims: 1 }),
        (4, ActionSpace::Discrete { n: 4 }),
        (11, ActionSpace::Continuous { dims: 3 }),
    ]
    .into_iter()
    .enumerate()
    {
        let tr = transitions(30 + 7 * k, ds, space, k as u64);
        let ctx = Context::encode(&model, &tr).unwrap();
        let q = transitions(9, ds, space, 100 + k as u64);
        let qs: Vec<f32> = (0..q.len()).flat_map(|i| q.state(i).to_vec()).collect();
        let qa: Vec<f32> = (0..q.len()).flat_map(|i| q.action(i).to_vec()).collect();
        let (mut a, mut ra) = (vec![0.0; qs.len()], vec![0.0; 9]);
        let (mut b, mut rb) = (vec![0.0; qs.len()], vec![0.0; 9]);
        Workspace::new()
            .predict(
                &model,
                &ctx,
                Queries::new(&qs, &qa),
                Predictions::new(&mut a, &mut ra),
            )
            .unwrap();
        predict_naive(
            &model,
            &ctx,
            Queries::new(&qs, &qa),
            Predictions::new(&mut b, &mut rb),
        )
        .unwrap();
        for (x, y) in a.iter().chain(&ra).zip(b.iter().chain(&rb)) {
            assert!((x - y).abs() <= 1e-5, "{x} vs {y}");
        }
    }
}

#[test]
fn query_errors_are_typed() {
    let model = fixture_model();
    let ctx = Context::encode(
        &model,
        &transitions(10, 2, ActionSpace::Continuous { dims: 1 }, 3),
    )
    .unwrap();
    let mut ws = Workspace::new();
    let (mut ns, mut r) = ([0.0; 2], [0.0]);
    assert!(matches!(
        ws.predict(
            &model,
            &ctx,
            Queries::new(&[0.0, 0.0], &[0.0, 1.0]),
            Predictions::new(&mut ns, &mut r)
        ),
        Err(Error::RowLength { .. })
    ));
    assert!(matches!(
        ws.predict(
            &model,
            &ctx,
            Queries::new(&[0.0, 0.0], &[0.0]),
            Predictions::new(&mut ns[..1], &mut r)
        ),
        Err(Error::OutputLength { .. })
    ));
    assert!(matches!(
        ws.predict(
            &model,
            &ctx,
            Queries::new(&[0.0, f32::NAN], &[0.0]),
            Predictions::new(&mut ns, &mut r)
        ),
        Err(Error::NonFinite { .. })
    ));
    let other = {
        let mut c = model.config;
        c.nhid = 30;
        let net = Network::new(c);
        Model::from_safetensors(&to_safetensors(
            &net,
            &init_params(&net, Init::NonZero, 1),
            ExportDtype::F32,
        ))
        .unwrap()
    };
    assert_eq!(
        ws.predict(
            &other,
            &ctx,
            Queries::new(&[0.0, 0.0], &[0.0]),
            Predictions::new(&mut ns, &mut r)
        ),
        Err(Error::ContextModelMismatch)
    );
}

#[test]
fn simulator_resets_steps_terminates_truncates_and_rounds() {
    let model = fixture_model();
    let tr = transitions(40, 2, ActionSpace::Discrete { n: 2 }, 5);
    let ctx = Context::encode(&model, &tr).unwrap();
    let opts = SimulatorOptions {
        max_steps: 3,
        round_states: true,
    };
    let mut sim = Simulator::new(&model, &ctx, |_: &[f32], _: usize| false, opts).unwrap();
    assert_eq!(sim.step(&[0.0]).unwrap_err(), Error::NotReset);
    sim.reset(&[0.2, 0.4]).unwrap();
    for k in 1..=3 {
        let s = sim.step(&[1.0]).unwrap();
        assert!(
            sim.state().iter().all(|v| v.fract() == 0.0),
            "rounded states"
        );
        assert_eq!(s.truncated, k == 3);
        assert!(!s.terminated);
    }
    assert_eq!(sim.step(&[1.0]).unwrap_err(), Error::NotReset);
    assert!(sim.step(&[1.0]).is_err());

    let mut calls = Vec::new();
    let mut sim = Simulator::new(
        &model,
        &ctx,
        |s: &[f32], k: usize| {
            calls.push((s.to_vec(), k));
            k == 2
        },
        SimulatorOptions {
            max_steps: 10,
            round_states: false,
        },
    )
    .unwrap();
    let mut rng = Rng::new(1, &[]);
    let start = sim.reset_from_context(&mut rng).unwrap().to_vec();
    assert!(
        (0..tr.len()).any(|i| tr.state(i) == start.as_slice() && tr.episode_starts().contains(&i))
    );
    assert!(!sim.step(&[0.0]).unwrap().terminated);
    let s = sim.step(&[1.0]).unwrap();
    assert!(s.terminated && !s.truncated);
    assert_eq!(
        sim.step(&[0.0]).unwrap_err(),
        Error::NotReset,
        "the episode is over"
    );
    drop(sim);
    assert_eq!(calls.len(), 2);
    assert_eq!(calls[1].1, 2);
    // An action index outside 0..2 is refused as such in a running episode.
    let mut sim = Simulator::new(&model, &ctx, |_: &[f32], _: usize| false, opts).unwrap();
    sim.reset(&[0.2, 0.4]).unwrap();
    assert!(matches!(
        sim.step(&[2.0]).unwrap_err(),
        Error::BadDiscreteAction { value, n: 2, .. } if value == 2.0
    ));
    assert!(
        sim.step(&[1.0]).is_ok(),
        "a refused action leaves the episode running"
    );
}

#[test]
fn a_paper_size_model_loads_and_runs() {
    let config = ModelConfig::paper();
    let net = Network::new(config);
    let p = init_params(&net, Init::Reference, 0);
    let model = Model::from_safetensors(&to_safetensors(&net, &p, ExportDtype::F16)).unwrap();
    assert_eq!(model.config, config);
    let params = config.parameter_count();
    assert!(
        (15_000_000..17_000_000).contains(&params),
        "{params} parameters"
    );
    let tr = transitions(64, 4, ActionSpace::Continuous { dims: 1 }, 9);
    let ctx = Context::encode(&model, &tr).unwrap();
    let (mut ns, mut r) = ([0.0; 4], [0.0]);
    Workspace::new()
        .predict(
            &model,
            &ctx,
            Queries::new(&[0.1, 0.2, 0.3, 0.4], &[0.5]),
            Predictions::new(&mut ns, &mut r),
        )
        .unwrap();
    assert!(ns.iter().chain(&r).all(|v| v.is_finite()));
}

/// A context remembers the model that encoded it: other weights of the same shape are a
/// typed error, not silently wrong predictions.
#[test]
fn a_context_refuses_a_model_with_other_weights_of_the_same_shape() {
    let path = concat!(
        concat!(env!("CARGO_MANIFEST_DIR"), "/.."),
        "/fixtures/tiny.safetensors"
    );
    let bytes = std::fs::read(path).unwrap();
    let a = oswm_infer::Model::from_safetensors(&bytes).unwrap();
    let mut other = bytes.clone();
    let last = other.len() - 1;
    other[last] ^= 1; // the last weight's lowest exponent bit: it doubles or halves
    let b = oswm_infer::Model::from_safetensors(&other).unwrap();
    assert_eq!(a.config, b.config);
    assert_ne!(a.fingerprint, b.fingerprint);
    let again = oswm_infer::Model::from_safetensors(&bytes).unwrap();
    assert_eq!(a.fingerprint, again.fingerprint);
    let mut tr =
        oswm_infer::Transitions::new(1, oswm_infer::ActionSpace::Continuous { dims: 1 }).unwrap();
    for i in 0..10 {
        let s = i as f32 * 0.1;
        tr.push(&[s], &[0.5], &[s + 0.05], -s, i == 0).unwrap();
    }
    let ctx = oswm_infer::Context::encode(&a, &tr).unwrap();
    assert_eq!(ctx.model_fingerprint(), a.fingerprint);
    let (mut ns, mut r) = ([0.0f32], [0.0f32]);
    let mut ws = oswm_infer::Workspace::new();
    ws.predict(
        &again,
        &ctx,
        Queries::new(&[0.2], &[0.5]),
        Predictions::new(&mut ns, &mut r),
    )
    .unwrap();
    assert!(matches!(
        ws.predict(
            &b,
            &ctx,
            Queries::new(&[0.2], &[0.5]),
            Predictions::new(&mut ns, &mut r)
        ),
        Err(oswm_infer::Error::ContextModelMismatch)
    ));
}

#[test]
fn state_range_is_the_contexts_lowest_and_highest_state() {
    let model = fixture_model();
    let mut tr = transitions(60, 3, ActionSpace::Continuous { dims: 1 }, 9);
    // A constant dimension has the range of its one value.
    let mut c = Transitions::new(2, ActionSpace::Discrete { n: 2 }).unwrap();
    for i in 0..10 {
        c.push(&[0.25, i as f32], &[1.0], &[0.25, 1.0], 0.0, i == 0)
            .unwrap();
    }
    for (tr, ds) in [(&mut tr, 3), (&mut c, 2)] {
        let ctx = Context::encode(&model, tr).unwrap();
        for j in 0..ds {
            let values = (0..tr.len()).map(|i| tr.state(i)[j]);
            let lo = values.clone().fold(f32::INFINITY, f32::min);
            let hi = values.fold(f32::NEG_INFINITY, f32::max);
            let (l, h) = ctx.state_range(j).unwrap();
            let tol = 1e-5 * (1.0 + lo.abs().max(hi.abs()));
            assert!(
                (l - lo).abs() <= tol && (h - hi).abs() <= tol,
                "dim {j}: {l}..{h} vs {lo}..{hi}"
            );
        }
        assert_eq!(ctx.state_range(ds), None);
    }
}
