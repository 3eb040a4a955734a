//! Gradient check: every parameter tensor's analytic gradient against central finite
//! differences of the loss, on a tiny model with every tensor non-zero.
//!
//! Tolerance: per tensor, `|g_fd - g|_2 <= 3e-2 * |g|_2 + 1e-5`. The forward runs in f32,
//! so a central difference with step 1e-2 carries rounding noise of about 1e-5 / 1e-2 and
//! a truncation error of order h^2 = 1e-4 relative; a wrong term (a dropped softmax
//! Jacobian term or LayerNorm's xhat term was measured at 8 % and 30 %) lies outside 3 %.

use oswm_infer::config::{Activation, BranchConfig, ModelConfig};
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
    }
}

fn check(config: ModelConfig) {
    let net = Network::new(config);
    let p = init_params(&net, Init::NonZero, 7);
    let (t, pos) = (9, 5);
    let f = config.features();
    let mut rng = Rng::new(3, &[]);
    let x: Vec<f32> = (0..t * f).map(|_| rng.range_f32(-1.5, 1.5)).collect();
    let y: Vec<f32> = (0..t * f).map(|_| rng.range_f32(-1.5, 1.5)).collect();
    let scale = 1.0;
    let mut g = vec![0.0; net.n_params];
    net.sequence_loss(&p, Some(&mut g), &x, &y, t, pos, scale);
    let h = 1e-2f32;
    for (i, spec) in net.layout.iter().enumerate() {
        let off = net.offsets[i];
        let (mut num, mut den) = (0.0f64, 0.0f64);
        for j in off..off + spec.numel() {
            let mut pp = p.clone();
            pp[j] = p[j] + h;
            let lp = net.sequence_loss(&pp, None, &x, &y, t, pos, scale);
            pp[j] = p[j] - h;
            let lm = net.sequence_loss(&pp, None, &x, &y, t, pos, scale);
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
