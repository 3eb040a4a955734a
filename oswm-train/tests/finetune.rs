//! Fine-tuning on a context: it lowers the error on unseen transitions of a system with
//! known dynamics, and its limits (no steps, an infinitely strong pull) return the
//! pretrained model bit for bit.

use oswm_infer::config::{Activation, BranchConfig, ModelConfig, Target};
use oswm_infer::{ActionSpace, Model, Transitions};
use oswm_rng::Rng;
use oswm_train::export::{from_safetensors, to_safetensors, to_safetensors_with, ExportDtype};
use oswm_train::finetune::{finetune, FinetuneOptions, Trainable};
use oswm_train::network::Network;
use oswm_train::params::{init_params, Init};

fn tiny() -> ModelConfig {
    let branch = |width, activation, bias| BranchConfig {
        width,
        depth: 1,
        activation,
        bias,
        residual: true,
    };
    ModelConfig {
        max_state_dims: 4,
        max_action_dims: 2,
        emsize: 16,
        nhead: 2,
        nlayers: 2,
        nhid: 24,
        layer_norm_eps: 1e-5,
        encoder: branch(12, Activation::Gelu, true),
        decoder: branch(8, Activation::Sigmoid, false),
        target: Target::NextState,
        baseline: oswm_infer::BaselineMode::None,
    }
}

/// A damped oscillator pushed by the action; reward the negative squared position.
fn system(s: &[f32], a: f32) -> ([f32; 2], f32) {
    let v = 0.9 * s[1] - 0.2 * s[0] + 0.3 * a;
    let x = s[0] + 0.5 * v;
    ([x, v], -x * x)
}

fn transitions(n: usize, seed: u64) -> Transitions {
    let mut rng = Rng::new(seed, &[]);
    let mut tr = Transitions::new(2, ActionSpace::Continuous { dims: 1 }).unwrap();
    let mut s = [0.0f32; 2];
    for i in 0..n {
        if i % 20 == 0 {
            s = [rng.range_f32(-1.0, 1.0), rng.range_f32(-1.0, 1.0)];
        }
        let a = rng.range_f32(-1.0, 1.0);
        let (ns, r) = system(&s, a);
        tr.push(&s, &[a], &ns, r, i % 20 == 0).unwrap();
        s = ns;
    }
    tr
}

/// Mean squared error of the next state and reward on `test`, with `ctx` as context.
fn error(net: &Network, p: &[f32], ctx: &Transitions, test: &Transitions) -> f64 {
    let qs: Vec<f32> = (0..test.len())
        .flat_map(|i| test.state(i).to_vec())
        .collect();
    let qa: Vec<f32> = (0..test.len())
        .flat_map(|i| test.action(i).to_vec())
        .collect();
    let (ns, r) = net.predict_raw(p, ctx, &qs, &qa);
    let mut se = 0.0;
    for i in 0..test.len() {
        for j in 0..2 {
            se += ((ns[2 * i + j] - test.next_state(i)[j]) as f64).powi(2);
        }
        se += ((r[i] - test.reward(i)) as f64).powi(2);
    }
    se / (3 * test.len()) as f64
}

fn options(steps: u64) -> FinetuneOptions {
    FinetuneOptions {
        steps,
        seconds: f64::INFINITY,
        lr: 3e-3,
        split_rows: 64,
        eval_every: 5,
        ..FinetuneOptions::default()
    }
}

fn start() -> (Network, Vec<f32>) {
    let net = Network::new(tiny());
    let p = init_params(&net, Init::NonZero, 3);
    (net, p)
}

#[test]
fn fine_tuning_lowers_the_error_on_unseen_transitions() {
    let (net, p0) = start();
    let (ctx, test) = (transitions(80, 1), transitions(60, 2));
    let (p, report) = finetune(&net, &p0, &ctx, &options(60), &mut |_| {}).unwrap();
    let (before, after) = (error(&net, &p0, &ctx, &test), error(&net, &p, &ctx, &test));
    assert!(after < 0.5 * before, "error {before} -> {after}");
    assert_eq!(report.steps, 60);
    assert_eq!(report.transitions, 80);
    assert_eq!(report.held_out, 8);
    assert!(report.best_step > 0);
    let h = |s: u64| {
        report
            .history
            .iter()
            .find(|r| r.step == s)
            .unwrap()
            .holdout_loss
            .unwrap()
    };
    assert!(h(report.best_step) < h(0));
}

#[test]
fn zero_steps_and_an_infinite_pull_return_the_pretrained_model() {
    let (net, p0) = start();
    let ctx = transitions(50, 4);
    let (p, report) = finetune(&net, &p0, &ctx, &options(0), &mut |_| {}).unwrap();
    assert!(p == p0);
    assert_eq!((report.steps, report.best_step), (0, 0));
    let stiff = FinetuneOptions {
        l2_to_start: f64::INFINITY,
        holdout_fraction: 0.0,
        ..options(5)
    };
    let (p, report) = finetune(&net, &p0, &ctx, &stiff, &mut |_| {}).unwrap();
    assert_eq!(report.steps, 5);
    assert!(
        p == p0,
        "an infinitely strong pull keeps the pretrained weights"
    );
    // A finite pull keeps the weights nearer than none.
    let free = FinetuneOptions {
        holdout_fraction: 0.0,
        ..options(5)
    };
    let pulled = FinetuneOptions {
        l2_to_start: 300.0,
        ..free
    };
    let dist = |q: &[f32]| -> f64 {
        q.iter()
            .zip(&p0)
            .map(|(a, b)| ((a - b) as f64).powi(2))
            .sum()
    };
    let (pf, _) = finetune(&net, &p0, &ctx, &free, &mut |_| {}).unwrap();
    let (pp, _) = finetune(&net, &p0, &ctx, &pulled, &mut |_| {}).unwrap();
    assert!(
        dist(&pp) < 0.5 * dist(&pf),
        "{} vs {}",
        dist(&pp),
        dist(&pf)
    );
}

#[test]
fn fine_tuning_is_deterministic_and_freezes_what_it_is_told() {
    let (net, p0) = start();
    let ctx = transitions(50, 5);
    let o = options(4);
    let (a, _) = finetune(&net, &p0, &ctx, &o, &mut |_| {}).unwrap();
    let (b, _) = finetune(&net, &p0, &ctx, &o, &mut |_| {}).unwrap();
    assert!(a == b);
    let other = FinetuneOptions { seed: 9, ..o };
    let (c, _) = finetune(&net, &p0, &ctx, &other, &mut |_| {}).unwrap();
    assert!(a != c, "another seed draws other splits");
    let dec = FinetuneOptions {
        trainable: Trainable::Decoders,
        holdout_fraction: 0.0,
        ..o
    };
    let (d, _) = finetune(&net, &p0, &ctx, &dec, &mut |_| {}).unwrap();
    for (i, spec) in net.layout.iter().enumerate() {
        let same = net.tensor(&d, i) == net.tensor(&p0, i);
        assert_eq!(same, !spec.name.starts_with("decoder."), "{}", spec.name);
    }
    // The last layer and the decoders, told by the names (the code under test goes by the
    // layout's modules).
    let last = FinetuneOptions {
        trainable: Trainable::LastLayer,
        ..dec
    };
    let (e, _) = finetune(&net, &p0, &ctx, &last, &mut |_| {}).unwrap();
    let last_layer = format!("transformer.layers.{}.", net.config.nlayers - 1);
    for (i, spec) in net.layout.iter().enumerate() {
        let trained = spec.name.starts_with("decoder.") || spec.name.starts_with(&last_layer);
        let same = net.tensor(&e, i) == net.tensor(&p0, i);
        assert_eq!(same, !trained, "{}", spec.name);
    }
}

#[test]
fn the_fine_tuned_file_round_trips_through_the_loader() {
    let (net, p0) = start();
    let ctx = transitions(50, 6);
    let o = options(3);
    let (p, report) = finetune(&net, &p0, &ctx, &o, &mut |_| {}).unwrap();
    let bytes = to_safetensors_with(&net, &p, ExportDtype::F32, &report.metadata(&o));
    let model = Model::from_safetensors(&bytes).unwrap();
    assert_eq!(model.config, net.config);
    let (net2, p2) = from_safetensors(&bytes).unwrap();
    assert_eq!(net2.config, net.config);
    assert!(p2 == p);
    let (_, md) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let meta = md.metadata().clone().unwrap();
    assert_eq!(meta["oswm.finetuned"], "true");
    assert_eq!(meta["oswm.finetune_transitions"], "50");
    assert_eq!(meta["oswm.finetune_steps"], "3");
    // The plain export reads back bit for bit too.
    let (_, p3) = from_safetensors(&to_safetensors(&net, &p0, ExportDtype::F32)).unwrap();
    assert!(p3 == p0);
}

#[test]
fn bad_options_and_too_few_transitions_are_refused() {
    let (net, p0) = start();
    let ctx = transitions(50, 7);
    for bad in [
        FinetuneOptions {
            lr: f64::NAN,
            ..options(1)
        },
        FinetuneOptions {
            lr: 0.0,
            ..options(1)
        },
        FinetuneOptions {
            l2_to_start: -1.0,
            ..options(1)
        },
        FinetuneOptions {
            seconds: f64::NAN,
            ..options(1)
        },
        FinetuneOptions {
            splits_per_step: 0,
            ..options(1)
        },
        FinetuneOptions {
            holdout_fraction: 0.5,
            ..options(1)
        },
        FinetuneOptions {
            split_rows: 2,
            ..options(1)
        },
        FinetuneOptions {
            eval_every: 0,
            ..options(1)
        },
    ] {
        assert!(
            finetune(&net, &p0, &ctx, &bad, &mut |_| {}).is_err(),
            "{bad:?}"
        );
    }
    assert!(finetune(&net, &p0, &transitions(8, 1), &options(1), &mut |_| {}).is_err());
}
