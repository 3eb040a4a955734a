//! Parameter initialisation (docs/design.md §3): PyTorch's defaults, then the reference's override.

use crate::network::Network;
use oswm_infer::config::TensorRole as R;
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
        let fan_in = if spec.cols > 0 {
            spec.cols
        } else {
            // A bias takes the fan-in of its weight, which precedes it in the layout.
            net.layout[i - 1].cols.max(1)
        };
        let bound = 1.0 / (fan_in as f64).sqrt();
        match (init, spec.role) {
            (Init::Reference, R::NormWeight) => dst.fill(1.0),
            (
                Init::Reference,
                R::NormBias | R::InProjBias | R::ZeroInitWeight | R::ZeroInitBias,
            ) => dst.fill(0.0),
            (Init::Reference, R::InProjWeight) => {
                // Xavier-uniform over the packed [3E, E] matrix.
                let b = (6.0 / (e + 3 * e) as f64).sqrt();
                dst.iter_mut().for_each(|v| *v = rng.range(-b, b) as f32);
            }
            (Init::NonZero, R::NormWeight) => {
                dst.iter_mut().for_each(|v| *v = rng.range_f32(0.5, 1.5));
            }
            (Init::NonZero, R::NormBias) => {
                dst.iter_mut().for_each(|v| *v = rng.range_f32(-0.5, 0.5));
            }
            _ => dst
                .iter_mut()
                .for_each(|v| *v = rng.range(-bound, bound) as f32),
        }
    }
    p
}
