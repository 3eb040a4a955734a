//! New models made from trained ones without a gradient step: the mean of two runs'
//! weights (a "model soup") and a deeper model warm-started by stacking a model's layers.
//! Both are starting points or candidates to be judged like any trained model, not
//! models that inherit their sources' measurements.

use crate::error::TrainError;
use crate::network::Network;
use oswm_infer::config::TensorModule;
use std::collections::HashMap;

/// The element-wise mean of two parameter vectors of one network: two continuations of
/// one run lie in one basin, and their mean often keeps what each gained.
///
/// Errors: `a` and `b` have other lengths than `net`'s parameters.
pub fn mean_of(net: &Network, a: &[f32], b: &[f32]) -> Result<Vec<f32>, TrainError> {
    if a.len() != net.n_params || b.len() != net.n_params {
        return Err(TrainError::Checkpoint(format!(
            "mean of {} and {} parameters for a network of {}",
            a.len(),
            b.len(),
            net.n_params
        )));
    }
    Ok(a.iter().zip(b).map(|(x, y)| 0.5 * (x + y)).collect())
}

/// A network of `nlayers` transformer layers and its parameters, warm-started from `net`'s
/// (`params`): layer `l` of the new one is layer `l mod L` of the old one's `L` (the stack
/// repeated, as progressive stacking trains deep transformers from shallow ones; a depth
/// that is not a multiple ends part-way through a repeat, one under `L` keeps the first
/// layers), every encoder and decoder tensor copied. The result is not the old function (a
/// post-norm layer is not the identity); training goes on from it.
///
/// Errors: `nlayers` is 0, or the new configuration is out of range (over 256 layers).
pub fn stack_layers(
    net: &Network,
    params: &[f32],
    nlayers: usize,
) -> Result<(Network, Vec<f32>), TrainError> {
    let old = net.config.nlayers;
    if nlayers == 0 {
        return Err(TrainError::Config(format!(
            "stacking {old} layers into 0: the new depth must be positive"
        )));
    }
    if params.len() != net.n_params {
        return Err(TrainError::Checkpoint(format!(
            "{} parameters for a network of {}",
            params.len(),
            net.n_params
        )));
    }
    let mut config = net.config;
    config.nlayers = nlayers;
    config.validate().map_err(TrainError::Model)?;
    let deep = Network::new(config);
    let by_name: HashMap<&str, usize> = net
        .layout
        .iter()
        .enumerate()
        .map(|(i, t)| (t.name.as_str(), i))
        .collect();
    let mut out = vec![0.0f32; deep.n_params];
    for (i, spec) in deep.layout.iter().enumerate() {
        let source = match spec.module {
            TensorModule::Layer(l) => {
                let prefix = format!("transformer.layers.{l}.");
                let suffix = spec.name.strip_prefix(&prefix).unwrap_or(&spec.name);
                format!("transformer.layers.{}.{suffix}", l % old)
            }
            _ => spec.name.clone(),
        };
        let j = *by_name.get(source.as_str()).ok_or_else(|| {
            TrainError::Checkpoint(format!("{}: no tensor {source} to copy", spec.name))
        })?;
        let dst = &mut out[deep.offsets[i]..deep.offsets[i] + spec.numel()];
        dst.copy_from_slice(net.tensor(params, j));
    }
    Ok((deep, out))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{init_params, Init};
    use oswm_infer::config::{Activation, BranchConfig, ModelConfig, Target};

    fn small() -> Network {
        let branch = |width, activation, bias| BranchConfig {
            width,
            depth: 1,
            activation,
            bias,
            residual: true,
        };
        Network::new(ModelConfig {
            max_state_dims: 3,
            max_action_dims: 1,
            emsize: 8,
            nhead: 2,
            nlayers: 2,
            nhid: 12,
            layer_norm_eps: 1e-5,
            encoder: branch(6, Activation::Gelu, true),
            decoder: branch(4, Activation::Sigmoid, false),
            target: Target::Delta,
            baseline: oswm_infer::BaselineMode::None,
        })
    }

    #[test]
    fn stacked_layers_repeat_the_stack_and_keep_the_rest() {
        let net = small();
        let params = init_params(&net, Init::NonZero, 7);
        let find = |n: &Network, name: &str| n.layout.iter().position(|t| t.name == name).unwrap();
        // Each depth with the source layer of each new layer, written out.
        for (depth, sources) in [(4, &[0, 1, 0, 1][..]), (3, &[0, 1, 0]), (1, &[0])] {
            let (deep, p) = stack_layers(&net, &params, depth).unwrap();
            assert_eq!(deep.config.nlayers, depth);
            for (i, spec) in deep.layout.iter().enumerate() {
                let source = match spec.module {
                    TensorModule::Layer(l) => spec
                        .name
                        .replace(&format!("layers.{l}."), &format!("layers.{}.", sources[l])),
                    _ => spec.name.clone(),
                };
                let want = net.tensor(&params, find(&net, &source));
                assert_eq!(deep.tensor(&p, i), want, "{depth}: {}", spec.name);
            }
        }
        let (deep, _) = stack_layers(&net, &params, 4).unwrap();
        assert!(deep.n_params > net.n_params);
        // Layers 0 and 1 differ, so a wrong mapping cannot pass by accident.
        let a = find(&net, "transformer.layers.0.linear1.weight");
        let b = find(&net, "transformer.layers.1.linear1.weight");
        assert_ne!(net.tensor(&params, a), net.tensor(&params, b));
    }

    #[test]
    fn stacking_refuses_no_layers_too_many_and_a_short_parameter_vector() {
        let net = small();
        let params = init_params(&net, Init::NonZero, 7);
        assert!(matches!(
            stack_layers(&net, &params, 0),
            Err(TrainError::Config(_))
        ));
        // Refused by the configuration's range before anything is allocated.
        assert!(matches!(
            stack_layers(&net, &params, 1 << 40),
            Err(TrainError::Model(_))
        ));
        assert!(stack_layers(&net, &params[1..], 4).is_err());
    }

    #[test]
    fn the_mean_is_halfway_and_checks_lengths() {
        let net = small();
        let a = init_params(&net, Init::NonZero, 1);
        let b = init_params(&net, Init::NonZero, 2);
        let m = mean_of(&net, &a, &b).unwrap();
        for ((x, y), z) in a.iter().zip(&b).zip(&m) {
            assert!((z - (x + y) / 2.0).abs() <= 1e-7 * (x.abs() + y.abs()));
        }
        assert!(mean_of(&net, &a, &b[1..]).is_err());
    }
}
