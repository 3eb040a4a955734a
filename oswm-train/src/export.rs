//! Writing the weight format of `oswm-infer` (defined in `oswm_infer::config`).

use crate::network::Network;
use safetensors::Dtype;
use std::collections::HashMap;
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
}

impl ExportDtype {
    /// Parses `f32`, `f16` or `bf16`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "f32" => Some(Self::F32),
            "f16" => Some(Self::F16),
            "bf16" => Some(Self::Bf16),
            _ => None,
        }
    }
}

struct Tensor {
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl safetensors::View for &Tensor {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> std::borrow::Cow<'_, [u8]> {
        std::borrow::Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

/// The bytes of a safetensors file holding `params` of `net`.
pub fn to_safetensors(net: &Network, params: &[f32], dtype: ExportDtype) -> Vec<u8> {
    let mut tensors = Vec::with_capacity(net.layout.len());
    for (i, spec) in net.layout.iter().enumerate() {
        let data = net.tensor(params, i);
        let (dt, bytes): (Dtype, Vec<u8>) = match dtype {
            ExportDtype::F32 => (Dtype::F32, data.iter().flat_map(|v| v.to_le_bytes()).collect()),
            ExportDtype::F16 => {
                (Dtype::F16, data.iter().flat_map(|v| half::f16::from_f32(*v).to_bits().to_le_bytes()).collect())
            }
            ExportDtype::Bf16 => {
                (Dtype::BF16, data.iter().flat_map(|v| half::bf16::from_f32(*v).to_bits().to_le_bytes()).collect())
            }
        };
        tensors.push((spec.name.clone(), Tensor { dtype: dt, shape: spec.shape(), bytes }));
    }
    let meta: HashMap<String, String> = net.config.to_metadata().into_iter().collect();
    let views: Vec<(String, &Tensor)> = tensors.iter().map(|(n, t)| (n.clone(), t)).collect();
    safetensors::serialize(views, Some(meta)).expect("tensor shapes match their data by construction")
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, then a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path).inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}

/// Exports `params` of `net` to `path` in the engine's format.
pub fn export(net: &Network, params: &[f32], dtype: ExportDtype, path: &Path) -> std::io::Result<()> {
    write_atomic(path, &to_safetensors(net, params, dtype))
}
