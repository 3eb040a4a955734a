//! Writing the weight format of `oswm-infer` (defined in `oswm_infer::config`).

use crate::network::Network;
use safetensors::Dtype;
use std::io::Write;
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

/// Serialises named tensors and metadata as a safetensors file, deterministically: the
/// header lists metadata keys in sorted order and tensors in the given order, so the same
/// model always gives the same bytes.
pub fn safetensors_bytes(
    tensors: &[(String, Dtype, Vec<usize>, Vec<u8>)],
    metadata: &[(String, String)],
) -> Vec<u8> {
    fn esc(s: &str) -> String {
        let mut o = String::with_capacity(s.len() + 2);
        o.push('"');
        for c in s.chars() {
            match c {
                '"' => o.push_str("\\\""),
                '\\' => o.push_str("\\\\"),
                '\n' => o.push_str("\\n"),
                c if (c as u32) < 0x20 => o.push_str(&format!("\\u{:04x}", c as u32)),
                c => o.push(c),
            }
        }
        o.push('"');
        o
    }
    let mut meta: Vec<&(String, String)> = metadata.iter().collect();
    meta.sort();
    let mut header = String::from("{");
    if !meta.is_empty() {
        header.push_str("\"__metadata__\":{");
        let items: Vec<String> = meta
            .iter()
            .map(|(k, v)| format!("{}:{}", esc(k), esc(v)))
            .collect();
        header.push_str(&items.join(","));
        header.push('}');
    }
    let mut at = 0usize;
    for (name, dtype, shape, bytes) in tensors {
        if header.len() > 1 {
            header.push(',');
        }
        let dt = match dtype {
            Dtype::F64 => "F64",
            Dtype::F32 => "F32",
            Dtype::F16 => "F16",
            Dtype::BF16 => "BF16",
            Dtype::I8 => "I8",
            other => panic!("unsupported dtype {other:?}"),
        };
        let shape: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
        header.push_str(&format!(
            "{}:{{\"dtype\":\"{dt}\",\"shape\":[{}],\"data_offsets\":[{at},{}]}}",
            esc(name),
            shape.join(","),
            at + bytes.len()
        ));
        at += bytes.len();
    }
    header.push('}');
    while header.len() % 8 != 0 {
        header.push(' ');
    }
    let mut out = Vec::with_capacity(8 + header.len() + at);
    out.extend_from_slice(&(header.len() as u64).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for (_, _, _, bytes) in tensors {
        out.extend_from_slice(bytes);
    }
    out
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
    safetensors_bytes(&tensors, &meta)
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

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, synced,
/// then renamed over the target, so a reader sees the old file or the new one and never
/// half of one. The temporary file is removed on every failure path (a full disk
/// included). A symlink is written through: its target is replaced and the link stays.
/// Anything that exists and is not a regular file (a directory, a FIFO, a device node,
/// or a link to one) is refused with `InvalidInput`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let target = match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => {
            let resolved = std::fs::canonicalize(path).or_else(|_| {
                // A dangling link: write the file it names.
                let link = std::fs::read_link(path)?;
                Ok::<_, std::io::Error>(match path.parent() {
                    Some(dir) if link.is_relative() => dir.join(link),
                    _ => link,
                })
            })?;
            match std::fs::metadata(&resolved) {
                Ok(m) if !m.is_file() => return Err(not_a_file(path)),
                _ => resolved,
            }
        }
        Ok(m) if !m.is_file() => return Err(not_a_file(path)),
        _ => path.to_path_buf(),
    };
    let dir = target
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, &target)
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

fn not_a_file(path: &Path) -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::InvalidInput,
        format!(
            "{} exists and is not a regular file; refusing to replace it",
            path.display()
        ),
    )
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
