//! Parity of independent implementations: the trainer's gemm-based training-layout
//! forward against the engine's hand-written kernels (cached and naive paths), through the
//! exported weight format.

use oswm_infer::config::{Activation, BranchConfig, ModelConfig, Target};
use oswm_infer::{predict_naive, ActionSpace, Context, Model, Transitions, Workspace};
use oswm_infer::{Predictions, Queries};
use oswm_rng::Rng;
use oswm_train::export::{to_safetensors, ExportDtype};
use oswm_train::network::Network;
use oswm_train::params::{init_params, Init};

fn small(target: Target) -> ModelConfig {
    ModelConfig {
        max_state_dims: 11,
        max_action_dims: 3,
        emsize: 32,
        nhead: 4,
        nlayers: 2,
        nhid: 48,
        layer_norm_eps: 1e-5,
        encoder: BranchConfig {
            width: 24,
            depth: 2,
            activation: Activation::Gelu,
            bias: true,
            residual: true,
        },
        decoder: BranchConfig {
            width: 16,
            depth: 2,
            activation: Activation::Sigmoid,
            bias: false,
            residual: true,
        },
        target,
        baseline: oswm_infer::BaselineMode::None,
    }
}

struct Case {
    transitions: Transitions,
    qs: Vec<f32>,
    qa: Vec<f32>,
    ds: usize,
    da: usize,
}

fn case(ds: usize, space: ActionSpace, n_ctx: usize, n_q: usize, seed: u64) -> Case {
    let mut rng = Rng::new(seed, &[]);
    let da = space.dims();
    let action = |rng: &mut Rng| -> Vec<f32> {
        match space {
            ActionSpace::Discrete { n } => vec![rng.below(n) as f32],
            ActionSpace::Continuous { dims } => {
                (0..dims).map(|_| rng.range_f32(-2.0, 2.0)).collect()
            }
        }
    };
    let mut tr = Transitions::new(ds, space).unwrap();
    for i in 0..n_ctx {
        let s: Vec<f32> = (0..ds)
            .map(|j| rng.range_f32(-1.0, 1.0) * (j + 1) as f32)
            .collect();
        let a = action(&mut rng);
        let ns: Vec<f32> = s.iter().map(|v| v * 0.9 + a[0] * 0.1).collect();
        tr.push(&s, &a, &ns, ns[0] - a[0], i % 10 == 0).unwrap();
    }
    let mut qs = Vec::new();
    let mut qa = Vec::new();
    for _ in 0..n_q {
        qs.extend((0..ds).map(|j| rng.range_f32(-1.0, 1.0) * (j + 1) as f32));
        qa.extend(action(&mut rng));
    }
    Case {
        transitions: tr,
        qs,
        qa,
        ds,
        da,
    }
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn check(c: Case) {
    for baseline in oswm_infer::BaselineMode::ALL {
        check_target(&c, Target::NextState, baseline);
        check_target(&c, Target::Delta, baseline);
    }
}

/// The engine's cached and naive paths against the trainer's forward, for a model whose
/// file names `baseline` (so that export, the metadata and the fit are all in the loop).
fn check_target(c: &Case, target: Target, baseline: oswm_infer::BaselineMode) {
    let net = Network::new(ModelConfig {
        baseline,
        ..small(target)
    });
    let p = init_params(&net, Init::NonZero, 21);
    let model = Model::from_safetensors(&to_safetensors(&net, &p, ExportDtype::F32)).unwrap();
    assert_eq!(model.config.baseline, baseline);
    let ctx = Context::encode(&model, &c.transitions).unwrap();
    let nq = c.qs.len() / c.ds;
    let (mut ns, mut r) = (vec![0.0; nq * c.ds], vec![0.0; nq]);
    Workspace::new()
        .predict(
            &model,
            &ctx,
            Queries::new(&c.qs, &c.qa),
            Predictions::new(&mut ns, &mut r),
        )
        .unwrap();
    let (mut ns2, mut r2) = (vec![0.0; nq * c.ds], vec![0.0; nq]);
    predict_naive(
        &model,
        &ctx,
        Queries::new(&c.qs, &c.qa),
        Predictions::new(&mut ns2, &mut r2),
    )
    .unwrap();
    let (tns, tr) = net.predict_raw(&p, &c.transitions, &c.qs, &c.qa);
    assert!(
        max_abs_diff(&ns, &ns2) <= 1e-5,
        "cached vs naive {}",
        max_abs_diff(&ns, &ns2)
    );
    assert!(max_abs_diff(&r, &r2) <= 1e-5);
    assert!(
        max_abs_diff(&ns, &tns) <= 1e-4,
        "engine vs trainer states {}",
        max_abs_diff(&ns, &tns)
    );
    assert!(
        max_abs_diff(&r, &tr) <= 1e-4,
        "engine vs trainer rewards {}",
        max_abs_diff(&r, &tr)
    );
    // Batch of one equals the same query inside a batch.
    let (mut one, mut r1) = (vec![0.0; c.ds], vec![0.0; 1]);
    Workspace::new()
        .predict(
            &model,
            &ctx,
            Queries::new(&c.qs[..c.ds], &c.qa[..c.da]),
            Predictions::new(&mut one, &mut r1),
        )
        .unwrap();
    assert!(max_abs_diff(&one, &ns[..c.ds]) <= 1e-6);
}

#[test]
fn continuous_actions_match() {
    check(case(3, ActionSpace::Continuous { dims: 2 }, 40, 7, 1));
}

#[test]
fn discrete_actions_match() {
    check(case(5, ActionSpace::Discrete { n: 3 }, 33, 5, 2));
}

#[test]
fn full_state_width_matches() {
    check(case(11, ActionSpace::Continuous { dims: 3 }, 25, 4, 3));
}

/// A delta model's prediction is the query state plus what the same weights predict as a
/// next-state model on a context whose next states are replaced by the deltas: the two
/// contexts' `y` rows are then identical. This checks the engine's delta handling
/// without going through its `Target` code twice.
#[test]
fn a_delta_model_predicts_state_plus_the_relabelled_next_state_model() {
    let c = case(4, ActionSpace::Continuous { dims: 2 }, 30, 6, 9);
    let net = Network::new(small(Target::NextState));
    let p = init_params(&net, Init::NonZero, 5);
    let delta_net = Network::new(small(Target::Delta));
    let load =
        |n: &Network| Model::from_safetensors(&to_safetensors(n, &p, ExportDtype::F32)).unwrap();
    let (plain, delta) = (load(&net), load(&delta_net));
    assert_eq!(delta.config.target, Target::Delta);
    let t = &c.transitions;
    let mut relabelled = Transitions::new(c.ds, t.action_space()).unwrap();
    for i in 0..t.len() {
        let d: Vec<f32> = t
            .next_state(i)
            .iter()
            .zip(t.state(i))
            .map(|(n, s)| n - s)
            .collect();
        let start = t.episode_starts().contains(&i);
        relabelled
            .push(t.state(i), t.action(i), &d, t.reward(i), start)
            .unwrap();
    }
    let nq = c.qs.len() / c.ds;
    let run = |m: &Model, tr: &Transitions| {
        let ctx = Context::encode(m, tr).unwrap();
        let (mut ns, mut r) = (vec![0.0; nq * c.ds], vec![0.0; nq]);
        Workspace::new()
            .predict(
                m,
                &ctx,
                Queries::new(&c.qs, &c.qa),
                Predictions::new(&mut ns, &mut r),
            )
            .unwrap();
        (ns, r)
    };
    let (dns, dr) = run(&delta, t);
    let (pns, pr) = run(&plain, &relabelled);
    let want: Vec<f32> = pns.iter().zip(&c.qs).map(|(d, s)| s + d).collect();
    assert!(
        max_abs_diff(&dns, &want) <= 1e-5,
        "{}",
        max_abs_diff(&dns, &want)
    );
    assert_eq!(dr, pr);
    // And it is not what the plain model predicts on the original context.
    let (ons, _) = run(&plain, t);
    assert!(max_abs_diff(&dns, &ons) > 1e-3);
}

/// A context longer than the attention's row tile (256): encoding runs attention a tile
/// of rows at a time, and still matches the trainer's untiled forward.
#[test]
fn a_context_of_several_attention_tiles_matches() {
    const { assert!(700 > oswm_infer::model::ATTENTION_ROW_TILE * 2) };
    check(case(3, ActionSpace::Continuous { dims: 1 }, 700, 5, 4));
}
