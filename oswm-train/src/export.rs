//! Writing the weight format of `oswm-infer` (defined in `oswm_infer::config`).

use crate::network::Network;
use oswm_files::{safetensors_bytes_with_checksum, write_atomic};
use safetensors::Dtype;
use std::path::Path;

/// Element type of an exported model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExportDtype {
    /// 32-bit floats, bit-exact with the trainer.
    F32,
    /// IEEE half precision.
    F16,
    /// bfloat16.
    Bf16,
    /// Symmetric int8 weight matrices with an f32 scale per output row (format version
    /// 3); biases and LayerNorms stay f32.
    Int8,
}

impl ExportDtype {
    /// Parses `f32`, `f16`, `bf16` or `int8`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "f32" => Some(Self::F32),
            "f16" => Some(Self::F16),
            "bf16" => Some(Self::Bf16),
            "int8" => Some(Self::Int8),
            _ => None,
        }
    }
}

/// The bytes of a safetensors file holding `params` of `net`.
pub fn to_safetensors(net: &Network, params: &[f32], dtype: ExportDtype) -> Vec<u8> {
    to_safetensors_with(net, params, dtype, &[])
}

/// [`to_safetensors`] with `extra` metadata entries beside the configuration's (their keys
/// must not be the configuration's).
pub fn to_safetensors_with(
    net: &Network,
    params: &[f32],
    dtype: ExportDtype,
    extra: &[(String, String)],
) -> Vec<u8> {
    let mut tensors: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = Vec::new();
    for (i, spec) in net.layout.iter().enumerate() {
        let data = net.tensor(params, i);
        if dtype == ExportDtype::Int8 && spec.cols > 0 {
            tensors.extend(int8_matrix(spec, data));
            continue;
        }
        let (dt, bytes): (Dtype, Vec<u8>) = match dtype {
            // Int8 keeps vectors (biases, LayerNorms) in f32.
            ExportDtype::F32 | ExportDtype::Int8 => (
                Dtype::F32,
                data.iter().flat_map(|v| v.to_le_bytes()).collect(),
            ),
            ExportDtype::F16 => (
                Dtype::F16,
                data.iter()
                    .flat_map(|v| half::f16::from_f32(*v).to_bits().to_le_bytes())
                    .collect(),
            ),
            ExportDtype::Bf16 => (
                Dtype::BF16,
                data.iter()
                    .flat_map(|v| half::bf16::from_f32(*v).to_bits().to_le_bytes())
                    .collect(),
            ),
        };
        tensors.push((spec.name.clone(), dt, spec.shape(), bytes));
    }
    let mut meta = net.config.to_metadata();
    if dtype == ExportDtype::Int8 {
        for (k, v) in &mut meta {
            if k == "oswm.format_version" {
                *v = oswm_infer::config::INT8_FORMAT_VERSION.to_string();
            }
        }
    }
    meta.extend(extra.iter().cloned());
    safetensors_bytes_with_checksum(&tensors, &meta, oswm_infer::format::CHECKSUM_KEY)
}

/// A `[rows, cols]` matrix as int8 with one scale per row (its output channel): the I8
/// tensor and its F32 scales, named as the format says.
fn int8_matrix(
    spec: &oswm_infer::config::TensorSpec,
    data: &[f32],
) -> [(String, Dtype, Vec<usize>, Vec<u8>); 2] {
    use oswm_infer::matmul::{int8_scale, quantize_int8};
    let rows: Vec<&[f32]> = data.chunks(spec.cols).collect();
    let scales: Vec<f32> = rows.iter().map(|r| int8_scale(r.iter().copied())).collect();
    let q: Vec<u8> = rows
        .iter()
        .zip(&scales)
        .flat_map(|(r, s)| r.iter().map(move |v| quantize_int8(*v, *s) as u8))
        .collect();
    [
        (spec.name.clone(), Dtype::I8, spec.shape(), q),
        (
            spec.scale_name(),
            Dtype::F32,
            vec![spec.rows],
            scales.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ),
    ]
}

/// The network and its parameters (as f32) from a model file in the engine's format,
/// which the engine's loader validates first; the inverse of [`to_safetensors`].
pub fn from_safetensors(bytes: &[u8]) -> Result<(Network, Vec<f32>), crate::error::TrainError> {
    use crate::error::TrainError;
    let model = oswm_infer::Model::from_safetensors(bytes).map_err(TrainError::Model)?;
    let net = Network::new(model.config);
    let st = safetensors::SafeTensors::deserialize(bytes)
        .map_err(|e| TrainError::Checkpoint(e.to_string()))?;
    let mut params = vec![0.0f32; net.n_params];
    for (i, spec) in net.layout.iter().enumerate() {
        let out = &mut params[net.offsets[i]..net.offsets[i] + spec.numel()];
        oswm_infer::format::tensor_f32(&st, spec, out).map_err(TrainError::Model)?;
    }
    Ok((net, params))
}

/// Exports `params` of `net` to `path` in the engine's format.
pub fn export(
    net: &Network,
    params: &[f32],
    dtype: ExportDtype,
    path: &Path,
) -> std::io::Result<()> {
    write_atomic(path, &to_safetensors(net, params, dtype))
}
