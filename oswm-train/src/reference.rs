//! Importing checkpoints of the reference implementation (automl/oswm, PyTorch): its
//! state dict, saved as safetensors (`tools/reference_to_safetensors.py`), renamed onto
//! this project's tensors (docs/design.md §9: same shapes, no transposes) with the configuration
//! read off the shapes, and written in the engine's format.

use crate::error::TrainError;
use oswm_files::safetensors_bytes_with_checksum;
use oswm_infer::config::{Activation, BranchConfig, ModelConfig, Target};
use safetensors::{Dtype, SafeTensors};
use std::collections::BTreeMap;

/// The reference's branch modules (`in_lin_N`, `layer_list_N.K.0`, `out_lin_N`) under
/// each prefix, and the branches `N = 1, 2` they hold here.
const BRANCH_PREFIXES: [(&str, [&str; 2]); 3] = [
    ("encoder.", ["encoder_x.state", "encoder_x.action"]),
    ("y_encoder.", ["encoder_y.state", "encoder_y.reward"]),
    (
        "decoder_dict.standard.",
        ["decoder.state", "decoder.reward"],
    ),
];

/// This project's name for a tensor of the reference's state dict, if it is one.
pub fn our_name(reference: &str) -> Option<String> {
    if let Some(rest) = reference.strip_prefix("transformer_encoder.layers.") {
        return Some(format!("transformer.layers.{rest}"));
    }
    for (prefix, branches) in BRANCH_PREFIXES {
        let Some(rest) = reference.strip_prefix(prefix) else {
            continue;
        };
        let pick = |n: &str| match n {
            "1" => Some(branches[0]),
            "2" => Some(branches[1]),
            _ => None,
        };
        let (module, param) = rest.rsplit_once('.')?;
        if !matches!(param, "weight" | "bias") {
            return None;
        }
        if let Some(n) = module.strip_prefix("in_lin_") {
            return Some(format!("{}.input.{param}", pick(n)?));
        }
        if let Some(n) = module.strip_prefix("out_lin_") {
            return Some(format!("{}.output.{param}", pick(n)?));
        }
        let hidden = module.strip_prefix("layer_list_")?;
        let (n, k) = hidden.split_once('.')?;
        let k = k.strip_suffix(".0")?;
        k.parse::<usize>().ok()?;
        return Some(format!("{}.hidden.{k}.{param}", pick(n)?));
    }
    None
}

fn bad(m: impl Into<String>) -> TrainError {
    TrainError::Checkpoint(format!("reference checkpoint: {}", m.into()))
}

/// The configuration the shapes imply; what a state dict does not hold is the
/// reference's (GELU encoders and sigmoid decoders, both residual, LayerNorm eps 1e-5,
/// next-state targets) and `nhead`.
fn infer_config(
    shapes: &BTreeMap<String, Vec<usize>>,
    nhead: usize,
) -> Result<ModelConfig, TrainError> {
    let shape = |name: &str| {
        shapes
            .get(name)
            .ok_or_else(|| bad(format!("it has no tensor that maps to `{name}`")))
    };
    let dim = |name: &str, axis: usize| -> Result<usize, TrainError> {
        shape(name)?
            .get(axis)
            .copied()
            .ok_or_else(|| bad(format!("`{name}` is not a matrix")))
    };
    let count = |prefix: &str| {
        (0..)
            .take_while(|k| shapes.contains_key(&format!("{prefix}.{k}.weight")))
            .count()
    };
    let branch = |name: &str, activation| -> Result<BranchConfig, TrainError> {
        Ok(BranchConfig {
            width: dim(&format!("{name}.input.weight"), 0)?,
            depth: count(&format!("{name}.hidden")),
            activation,
            bias: shapes.contains_key(&format!("{name}.input.bias")),
            residual: true,
        })
    };
    let nlayers = (0..)
        .take_while(|l| {
            shapes.contains_key(&format!("transformer.layers.{l}.self_attn.in_proj_weight"))
        })
        .count();
    Ok(ModelConfig {
        max_state_dims: dim("encoder_x.state.input.weight", 1)?,
        max_action_dims: dim("encoder_x.action.input.weight", 1)?,
        emsize: dim("transformer.layers.0.self_attn.in_proj_weight", 1)?,
        nhead,
        nlayers,
        nhid: dim("transformer.layers.0.linear1.weight", 0)?,
        layer_norm_eps: 1e-5,
        encoder: branch("encoder_x.state", Activation::Gelu)?,
        decoder: branch("decoder.state", Activation::Sigmoid)?,
        target: Target::NextState,
        baseline: oswm_infer::BaselineMode::None,
    })
}

/// The bytes of a model file in the engine's format (f32) holding the tensors of a
/// reference state dict saved as safetensors (`bytes`), with `nhead` heads (the state
/// dict does not say; the reference trained with 4). Every tensor must map and every
/// tensor of the inferred layout must be there with its shape; the result is loaded by
/// the engine before it is returned.
pub fn from_reference(bytes: &[u8], nhead: usize) -> Result<Vec<u8>, TrainError> {
    let st = SafeTensors::deserialize(bytes).map_err(|e| bad(e.to_string()))?;
    let mut renamed: BTreeMap<String, String> = BTreeMap::new();
    for name in st.names() {
        let ours = our_name(name).ok_or_else(|| bad(format!("unknown tensor `{name}`")))?;
        if let Some(first) = renamed.insert(ours.clone(), name.to_string()) {
            return Err(bad(format!("`{first}` and `{name}` both map to `{ours}`")));
        }
    }
    let shapes: BTreeMap<String, Vec<usize>> = renamed
        .iter()
        .map(|(ours, theirs)| {
            Ok((
                ours.clone(),
                st.tensor(theirs)
                    .map_err(|e| bad(e.to_string()))?
                    .shape()
                    .to_vec(),
            ))
        })
        .collect::<Result<_, TrainError>>()?;
    let config = infer_config(&shapes, nhead)?;
    config
        .validate()
        .map_err(|e| bad(format!("the shapes imply no valid configuration: {e}")))?;
    let layout = config.tensor_layout();
    if let Some(extra) = renamed
        .keys()
        .find(|n| !layout.iter().any(|t| &t.name == *n))
    {
        return Err(bad(format!(
            "`{}` does not fit the configuration its shapes imply",
            renamed[extra]
        )));
    }
    let mut tensors = Vec::with_capacity(layout.len());
    for spec in &layout {
        let theirs = renamed
            .get(&spec.name)
            .ok_or_else(|| bad(format!("it has no tensor for `{}`", spec.name)))?;
        let view = st.tensor(theirs).map_err(|e| bad(e.to_string()))?;
        if view.shape() != spec.shape().as_slice() {
            return Err(bad(format!(
                "`{theirs}` has shape {:?}, the configuration needs {:?}",
                view.shape(),
                spec.shape()
            )));
        }
        let mut values = vec![0.0f32; spec.numel()];
        oswm_infer::format::decode_f32(theirs, view.dtype(), view.data(), &mut values)
            .map_err(TrainError::Model)?;
        let le: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        tensors.push((spec.name.clone(), Dtype::F32, spec.shape(), le));
    }
    let mut meta = config.to_metadata();
    meta.push((
        "oswm.converted_from".into(),
        "automl/oswm state dict".into(),
    ));
    let out = safetensors_bytes_with_checksum(&tensors, &meta, oswm_infer::format::CHECKSUM_KEY);
    oswm_infer::Model::from_safetensors(&out).map_err(TrainError::Model)?;
    Ok(out)
}
