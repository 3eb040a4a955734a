//! Gradient check: every parameter tensor's analytic gradient against central finite
//! differences of the loss, on a tiny model with every tensor non-zero.
//!
//! Tolerance: per tensor, `|g_fd - g|_2 <= 3e-2 * |g|_2 + 1e-5`. The forward runs in f32,
//! so a central difference with step 1e-2 carries rounding noise of about 1e-5 / 1e-2 and
//! a truncation error of order h^2 = 1e-4 relative; a wrong term (a dropped softmax
//! Jacobian term or LayerNorm's xhat term was measured at 8 % and 30 %) lies outside 3 %.

use oswm_infer::config::{Activation, BranchConfig, ModelConfig};
use oswm_matmul::MatmulPath;
use oswm_rng::Rng;
use oswm_train::network::Network;
use oswm_train::params::{init_params, Init};

fn tiny(act: Activation) -> ModelConfig {
    ModelConfig {
        max_state_dims: 3,
        max_action_dims: 2,
        emsize: 8,
        nhead: 2,
        nlayers: 2,
        nhid: 12,
        layer_norm_eps: 1e-5,
        encoder: BranchConfig {
            width: 6,
            depth: 2,
            activation: Activation::Gelu,
            bias: true,
            residual: true,
        },
        decoder: BranchConfig {
            width: 5,
            depth: 2,
            activation: act,
            bias: false,
            residual: true,
        },
        target: oswm_infer::Target::NextState,
        baseline: oswm_infer::BaselineMode::None,
    }
}

fn check(config: ModelConfig) {
    check_network(Network::new(config));
}

fn check_network(net: Network) {
    let config = net.config;
    let p = init_params(&net, Init::NonZero, 7);
    let (t, pos) = (9, 5);
    let f = config.features();
    let mut rng = Rng::new(3, &[]);
    let x: Vec<f32> = (0..t * f).map(|_| rng.range_f32(-1.5, 1.5)).collect();
    let y: Vec<f32> = (0..t * f).map(|_| rng.range_f32(-1.5, 1.5)).collect();
    let scale = 1.0;
    let mut g = vec![0.0; net.n_params];
    net.sequence_loss(&net.prepare(&p), Some(&mut g), (&x, &y), t, pos, scale);
    let h = 1e-2f32;
    for (i, spec) in net.layout.iter().enumerate() {
        let off = net.offsets[i];
        let (mut num, mut den) = (0.0f64, 0.0f64);
        for j in off..off + spec.numel() {
            let mut pp = p.clone();
            pp[j] = p[j] + h;
            let lp = net.sequence_loss(&net.prepare(&pp), None, (&x, &y), t, pos, scale);
            pp[j] = p[j] - h;
            let lm = net.sequence_loss(&net.prepare(&pp), None, (&x, &y), t, pos, scale);
            let fd = (lp - lm) / (2.0 * h as f64);
            num += (fd - g[j] as f64).powi(2);
            den += (g[j] as f64).powi(2);
        }
        let (num, den) = (num.sqrt(), den.sqrt());
        assert!(
            num <= 3e-2 * den + 1e-5,
            "{}: |fd - analytic| = {num:.3e}, |analytic| = {den:.3e}",
            spec.name
        );
        assert!(den > 0.0, "{}: zero gradient cannot be checked", spec.name);
    }
}

#[test]
fn every_tensor_matches_finite_differences_sigmoid_decoder() {
    check(tiny(Activation::Sigmoid));
}

#[test]
fn every_tensor_matches_finite_differences_tanh_decoder() {
    check(tiny(Activation::Tanh));
}

#[test]
fn attention_in_several_query_tiles_matches_finite_differences() {
    // Tiles of 4 rows over 9 tokens with 5 context tokens: a tile of context rows, one
    // that straddles the eval position, and a partial tile of one query row.
    let mut net = Network::new(tiny(Activation::Sigmoid));
    net.query_tile = 4;
    check_network(net);
}

fn loss_and_gradient(net: &Network, t: usize, pos: usize) -> (f64, Vec<f32>) {
    let p = init_params(net, Init::NonZero, 11);
    let f = net.config.features();
    let mut rng = Rng::new(5, &[]);
    let x: Vec<f32> = (0..t * f).map(|_| rng.range_f32(-1.5, 1.5)).collect();
    let y: Vec<f32> = (0..t * f).map(|_| rng.range_f32(-1.5, 1.5)).collect();
    let mut g = vec![0.0; net.n_params];
    let loss = net.sequence_loss(&net.prepare(&p), Some(&mut g), (&x, &y), t, pos, 1.0);
    (loss, g)
}

#[test]
fn tiled_attention_equals_one_tile() {
    let whole = Network::new(tiny(Activation::Tanh));
    let (l1, g1) = loss_and_gradient(&whole, 40, 27);
    for tile in [1, 3, 16] {
        let mut tiled = whole.clone();
        tiled.query_tile = tile;
        let (l2, g2) = loss_and_gradient(&tiled, 40, 27);
        assert!(
            (l1 - l2).abs() <= 1e-6 * l1.abs(),
            "tile {tile}: loss {l1} vs {l2}"
        );
        for (j, (a, b)) in g1.iter().zip(&g2).enumerate() {
            assert!(
                (a - b).abs() <= 1e-5 * (1.0 + a.abs()),
                "tile {tile}: grad[{j}] {a} vs {b}"
            );
        }
    }
}

#[test]
fn bf16_gradients_follow_the_f32_ones() {
    // bf16 inputs carry a relative error of 2^-9 each; through two layers and the
    // decoders the gradient of each tensor stays within a few percent of the f32 one.
    let f32_net = Network::new(tiny(Activation::Sigmoid));
    let (l32, g32) = loss_and_gradient(&f32_net, 40, 27);
    for path in MatmulPath::ALL
        .into_iter()
        .filter(|p| p.is_bf16() && p.available())
    {
        let mut net = f32_net.clone();
        net.matmul = path;
        net.query_tile = 16;
        let (l, g) = loss_and_gradient(&net, 40, 27);
        assert!(
            (l - l32).abs() <= 1e-2 * l32,
            "{path:?}: loss {l} vs f32 {l32}"
        );
        for (i, spec) in net.layout.iter().enumerate() {
            let r = net.offsets[i]..net.offsets[i] + spec.numel();
            let num: f64 = g[r.clone()]
                .iter()
                .zip(&g32[r.clone()])
                .map(|(a, b)| ((a - b) as f64).powi(2))
                .sum();
            let den: f64 = g32[r].iter().map(|b| (*b as f64).powi(2)).sum();
            assert!(
                num.sqrt() <= 5e-2 * den.sqrt() + 1e-6,
                "{path:?} {}: |bf16 - f32| = {:.3e}, |f32| = {:.3e}",
                spec.name,
                num.sqrt(),
                den.sqrt()
            );
        }
    }
}

#[test]
fn a_reused_workspace_gives_what_a_fresh_one_gives() {
    // Each thread keeps one workspace: a short sequence after a longer one, or a longer
    // context after a shorter one, must not read what the earlier sequence left there.
    let net = Network::new(tiny(Activation::Sigmoid));
    let fresh = |t: usize, pos: usize| {
        let net = net.clone();
        std::thread::spawn(move || loss_and_gradient(&net, t, pos))
            .join()
            .unwrap()
    };
    for (t, pos) in [(9, 5), (40, 27), (40, 12), (9, 3)] {
        let (l, g) = loss_and_gradient(&net, t, pos);
        let (lf, gf) = fresh(t, pos);
        assert_eq!(l.to_bits(), lf.to_bits(), "t {t} pos {pos}");
        assert!(
            g.iter().zip(&gf).all(|(a, b)| a.to_bits() == b.to_bits()),
            "t {t} pos {pos}"
        );
    }
}

#[test]
fn a_batch_gradient_is_the_sum_of_its_sequences_gradients_on_any_thread_count() {
    use oswm_train::prior::Batch;
    use oswm_train::train::{batch_loss, Gradients};
    let net = Network::new(tiny(Activation::Sigmoid));
    let p = init_params(&net, Init::NonZero, 3);
    let (t, pos, f) = (20, 13, net.config.features());
    // Odd sizes leave a last buffer with one sequence.
    for size in [1, 3, 4, 5] {
        let mut rng = Rng::new(8, &[size as u64]);
        let mut draw = || {
            (0..size * t * f)
                .map(|_| rng.range_f32(-1.5, 1.5))
                .collect()
        };
        let batch = Batch {
            size,
            seq_len: t,
            features: f,
            x: draw(),
            y: draw(),
        };
        let scale = 1.0 / (size * (t - pos) * f) as f32;
        // Each sequence alone, into a zeroed buffer; summed in f64.
        let mut want = vec![0.0f64; net.n_params];
        let mut want_loss = 0.0;
        for b in 0..size {
            let mut g = vec![0.0; net.n_params];
            let seq = (batch.x(b), batch.y(b));
            want_loss += net.sequence_loss(&net.prepare(&p), Some(&mut g), seq, t, pos, scale);
            want.iter_mut().zip(&g).for_each(|(w, g)| *w += *g as f64);
        }
        let mut runs = Vec::new();
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut grad = Gradients::default();
            let loss = pool.install(|| batch_loss(&net, &p, &batch, pos, Some(&mut grad)));
            assert!(
                (loss - want_loss).abs() <= 1e-9 * want_loss.abs(),
                "size {size}: loss"
            );
            for (j, (g, w)) in grad.total.iter().zip(&want).enumerate() {
                assert!(
                    (*g as f64 - w).abs() <= 1e-6 * (1.0 + w.abs()),
                    "size {size}: grad[{j}]"
                );
            }
            runs.push((
                loss.to_bits(),
                grad.total.iter().map(|g| g.to_bits()).collect::<Vec<_>>(),
            ));
        }
        assert!(
            runs.windows(2).all(|w| w[0] == w[1]),
            "size {size}: thread counts differ"
        );
    }
}
