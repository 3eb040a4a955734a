//! The context ensemble: its mean and standard deviation are those of its members'
//! predictions, computed here independently in f64; one member over the whole set is the
//! plain context.

use oswm_infer::{
    ActionSpace, Context, ContextEnsemble, EnsemblePrediction, EnsembleWorkspace, Error, Model,
    Resample, Transitions, Workspace,
};
use oswm_infer::{Predictions, Queries};
mod support;
use std::path::Path;
use support::csv;

fn fixture(name: &str) -> std::path::PathBuf {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .join("fixtures")
        .join(name)
}

fn setup() -> (Model, Transitions, Vec<f32>, Vec<f32>) {
    let model =
        Model::from_safetensors(&std::fs::read(fixture("tiny.safetensors")).unwrap()).unwrap();
    let t = csv::read(&fixture("context.csv")).unwrap();
    let mut tr = Transitions::new(3, ActionSpace::Continuous { dims: 1 }).unwrap();
    for (i, r) in t.rows.iter().enumerate() {
        tr.push(&r[0..3], &r[3..4], &r[4..7], r[7], i % 16 == 0)
            .unwrap();
    }
    let q = csv::read(&fixture("queries.csv")).unwrap();
    let qs = q.rows.iter().flat_map(|r| r[..3].to_vec()).collect();
    let qa = q.rows.iter().map(|r| r[3]).collect();
    (model, tr, qs, qa)
}

struct Out {
    ns: Vec<f32>,
    ns_std: Vec<f32>,
    r: Vec<f32>,
    r_std: Vec<f32>,
}

fn predict(model: &Model, ens: &ContextEnsemble, qs: &[f32], qa: &[f32]) -> Out {
    let b = qa.len();
    let mut o = Out {
        ns: vec![0.0; 3 * b],
        ns_std: vec![0.0; 3 * b],
        r: vec![0.0; b],
        r_std: vec![0.0; b],
    };
    let mut p = EnsemblePrediction {
        next_states: &mut o.ns,
        next_state_std: &mut o.ns_std,
        rewards: &mut o.r,
        reward_std: &mut o.r_std,
    };
    EnsembleWorkspace::with_capacity(model, ens, b)
        .predict(model, ens, Queries::new(qs, qa), &mut p)
        .unwrap();
    o
}

#[test]
fn mean_and_std_are_the_members_mean_and_sample_std() {
    let (model, tr, qs, qa) = setup();
    let mut rng = oswm_rng::Rng::new(3, &[]);
    let ens = ContextEnsemble::encode(&model, &tr, 4, Resample::Bootstrap, &mut rng).unwrap();
    assert_eq!(ens.members().len(), 4);
    let o = predict(&model, &ens, &qs, &qa);
    let b = qa.len();
    let mut per: Vec<(Vec<f32>, Vec<f32>)> = Vec::new();
    for ctx in ens.members() {
        let (mut ns, mut r) = (vec![0.0; 3 * b], vec![0.0; b]);
        Workspace::new()
            .predict(
                &model,
                ctx,
                Queries::new(&qs, &qa),
                Predictions::new(&mut ns, &mut r),
            )
            .unwrap();
        per.push((ns, r));
    }
    let stats = |vals: Vec<f64>| {
        let m = vals.iter().sum::<f64>() / vals.len() as f64;
        let v = vals.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (vals.len() - 1) as f64;
        (m, v.sqrt())
    };
    let mut spread_seen = 0.0f64;
    for i in 0..3 * b {
        let (m, s) = stats(per.iter().map(|p| p.0[i] as f64).collect());
        assert!((o.ns[i] as f64 - m).abs() <= 1e-5, "mean {i}");
        assert!((o.ns_std[i] as f64 - s).abs() <= 1e-5 + 1e-4 * s, "std {i}");
        spread_seen = spread_seen.max(s);
    }
    for i in 0..b {
        let (m, s) = stats(per.iter().map(|p| p.1[i] as f64).collect());
        assert!((o.r[i] as f64 - m).abs() <= 1e-5);
        assert!((o.r_std[i] as f64 - s).abs() <= 1e-5 + 1e-4 * s);
    }
    assert!(
        spread_seen > 1e-4,
        "bootstrap members should disagree somewhere"
    );
}

#[test]
fn one_member_over_the_whole_set_is_the_plain_context() {
    let (model, tr, qs, qa) = setup();
    let mut rng = oswm_rng::Rng::new(1, &[]);
    let ens = ContextEnsemble::encode(&model, &tr, 1, Resample::DisjointSplit, &mut rng).unwrap();
    let o = predict(&model, &ens, &qs, &qa);
    let ctx = Context::encode(&model, &tr).unwrap();
    let (mut ns, mut r) = (vec![0.0; qs.len()], vec![0.0; qa.len()]);
    Workspace::new()
        .predict(
            &model,
            &ctx,
            Queries::new(&qs, &qa),
            Predictions::new(&mut ns, &mut r),
        )
        .unwrap();
    // The member holds the same set in another order: a context is a set.
    for (a, b) in o.ns.iter().zip(&ns).chain(o.r.iter().zip(&r)) {
        assert!((a - b).abs() <= 1e-5, "{a} vs {b}");
    }
    assert!(o.ns_std.iter().chain(&o.r_std).all(|s| *s == 0.0));
}

#[test]
fn bad_sizes_are_typed_errors() {
    let (model, tr, qs, qa) = setup();
    let mut rng = oswm_rng::Rng::new(1, &[]);
    for k in [0, 65] {
        assert!(matches!(
            ContextEnsemble::encode(&model, &tr, k, Resample::Bootstrap, &mut rng),
            Err(Error::EnsembleSize(_))
        ));
    }
    // 64 transitions dealt into 40 parts leave parts of one: no std exists.
    assert!(matches!(
        ContextEnsemble::encode(&model, &tr, 40, Resample::DisjointSplit, &mut rng),
        Err(Error::ContextTooSmall(1))
    ));
    let ens = ContextEnsemble::encode(&model, &tr, 2, Resample::DisjointSplit, &mut rng).unwrap();
    let (mut a, mut b, mut c, mut d) = (vec![0.0; 5], vec![0.0; 6], vec![0.0; 2], vec![0.0; 2]);
    let mut p = EnsemblePrediction {
        next_states: &mut a,
        next_state_std: &mut b,
        rewards: &mut c,
        reward_std: &mut d,
    };
    assert!(matches!(
        EnsembleWorkspace::default().predict(
            &model,
            &ens,
            Queries::new(&qs[..6], &qa[..2]),
            &mut p
        ),
        Err(Error::OutputLength { .. })
    ));
}
