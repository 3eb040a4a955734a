//! Parameter initialisation (SPEC §3): PyTorch's defaults, then the reference's override.

use crate::network::Network;
use oswm_rng::Rng;

/// How to initialise a fresh model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Init {
    /// The reference's: Linear `U(±1/sqrt(fan_in))` for weight and bias, attention
    /// in-projection xavier-uniform with zero bias, LayerNorm 1 and 0, then the attention
    /// out-projection and `linear2` set to zero.
    Reference,
    /// Every tensor random and non-zero (LayerNorm weights in [0.5, 1.5]): for fixtures and
    /// gradient checks, where a zero tensor would hide a wrong term.
    NonZero,
}

/// A parameter vector for `net`, drawn from `seed`.
pub fn init_params(net: &Network, init: Init, seed: u64) -> Vec<f32> {
    let mut p = vec![0.0f32; net.n_params];
    let e = net.config.emsize;
    for (i, spec) in net.layout.iter().enumerate() {
        let mut rng = Rng::new(seed, &[i as u64]);
        let off = net.offsets[i];
        let dst = &mut p[off..off + spec.numel()];
        let name = spec.name.as_str();
        let fan_in = if spec.cols > 0 {
            spec.cols
        } else {
            // A bias takes the fan-in of its weight, which precedes it in the layout.
            net.layout[i - 1].cols.max(1)
        };
        let bound = 1.0 / (fan_in as f64).sqrt();
        let is_norm = name.contains(".norm");
        match (init, is_norm) {
            (Init::Reference, true) => {
                let one = if name.ends_with("weight") { 1.0 } else { 0.0 };
                dst.iter_mut().for_each(|v| *v = one);
            }
            (Init::NonZero, true) => {
                let (lo, hi) = if name.ends_with("weight") {
                    (0.5, 1.5)
                } else {
                    (-0.5, 0.5)
                };
                dst.iter_mut().for_each(|v| *v = rng.range_f32(lo, hi));
            }
            (Init::Reference, false) => {
                if name.ends_with("in_proj_weight") {
                    let b = (6.0 / (e + 3 * e) as f64).sqrt();
                    dst.iter_mut().for_each(|v| *v = rng.range(-b, b) as f32);
                } else if name.ends_with("in_proj_bias")
                    || name.contains("self_attn.out_proj.")
                    || name.contains(".linear2.")
                {
                    dst.iter_mut().for_each(|v| *v = 0.0);
                } else {
                    dst.iter_mut()
                        .for_each(|v| *v = rng.range(-bound, bound) as f32);
                }
            }
            (Init::NonZero, false) => {
                dst.iter_mut()
                    .for_each(|v| *v = rng.range(-bound, bound) as f32);
            }
        }
    }
    p
}
