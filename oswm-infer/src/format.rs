//! Reading the weight format: a safetensors file whose tensors are named and shaped as
//! [`ModelConfig::tensor_layout`] lists and whose metadata holds the configuration
//! ([`ModelConfig::to_metadata`]). F32, F16 and BF16 tensors load; compute is f32. Weight
//! matrices of an F16 file stay f16 in memory (converted to f32 inside the kernels).
//!
//! Every check runs before any arithmetic, and every failure is an [`Error`]: the loader
//! never panics, whatever the bytes (see the property tests of `tests/format.rs`).

use crate::config::ModelConfig;
use crate::error::Error;
use crate::matmul::Packed;
use crate::model::{Model, Parameter};
use alloc::collections::BTreeSet;
use alloc::string::{String, ToString};
use alloc::vec::Vec;
use safetensors::{Dtype, SafeTensors};

/// Decodes little-endian tensor bytes of a float dtype into f32 (any buffer alignment).
pub fn decode_f32(name: &str, dtype: Dtype, bytes: &[u8], out: &mut [f32]) -> Result<(), Error> {
    match dtype {
        Dtype::F32 => {
            for (o, c) in out.iter_mut().zip(bytes.chunks_exact(4)) {
                *o = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            }
        }
        Dtype::F16 => {
            for (o, c) in out.iter_mut().zip(bytes.chunks_exact(2)) {
                *o = half::f16::from_bits(u16::from_le_bytes([c[0], c[1]])).to_f32();
            }
        }
        Dtype::BF16 => {
            for (o, c) in out.iter_mut().zip(bytes.chunks_exact(2)) {
                *o = half::bf16::from_bits(u16::from_le_bytes([c[0], c[1]])).to_f32();
            }
        }
        other => {
            return Err(Error::UnsupportedDtype {
                name: name.to_string(),
                dtype: alloc::format!("{other:?}"),
            })
        }
    }
    Ok(())
}

/// Refuses a header that names a tensor twice or a metadata key twice: the safetensors
/// parser keeps the last of each silently, so a file could say two things at once.
/// `header` is the JSON text of a header the safetensors parser has accepted.
fn check_unique_keys(header: &[u8]) -> Result<(), Error> {
    use serde::de::{Deserializer, IgnoredAny, MapAccess, Visitor};

    /// An object whose keys must be unique; with `nested`, its `__metadata__` value is
    /// checked the same way.
    struct Unique {
        nested: bool,
    }
    impl<'de> Visitor<'de> for Unique {
        type Value = ();
        fn expecting(&self, f: &mut core::fmt::Formatter) -> core::fmt::Result {
            f.write_str("a JSON object")
        }
        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
            let mut seen = BTreeSet::new();
            while let Some(key) = map.next_key::<String>()? {
                if self.nested && key == "__metadata__" {
                    map.next_value_seed(UniqueSeed)?;
                } else {
                    map.next_value::<IgnoredAny>()?;
                }
                if !seen.insert(key.clone()) {
                    return Err(serde::de::Error::custom(alloc::format!(
                        "the header names `{key}` twice"
                    )));
                }
            }
            Ok(())
        }
    }
    struct UniqueSeed;
    impl<'de> serde::de::DeserializeSeed<'de> for UniqueSeed {
        type Value = ();
        fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
            d.deserialize_map(Unique { nested: false })
        }
    }
    let mut de = serde_json::Deserializer::from_slice(header);
    de.deserialize_map(Unique { nested: true })
        .map_err(|e| Error::Format(e.to_string()))
}

/// Reads only the configuration from a model file's metadata.
pub fn read_config(bytes: &[u8]) -> Result<ModelConfig, Error> {
    let (n, meta) = SafeTensors::read_metadata(bytes).map_err(|e| Error::Format(e.to_string()))?;
    // read_metadata checked that the 8-byte length prefix and its n header bytes exist.
    check_unique_keys(&bytes[8..8 + n])?;
    let md = meta.metadata().as_ref();
    ModelConfig::from_metadata(|k| md.and_then(|m| m.get(k)).map(String::as_str))
}

impl Model {
    /// Loads and validates a model from the bytes of a safetensors file.
    pub fn from_safetensors(bytes: &[u8]) -> Result<Model, Error> {
        let config = read_config(bytes)?;
        let st = SafeTensors::deserialize(bytes).map_err(|e| Error::Format(e.to_string()))?;
        let layout = config.tensor_layout();
        let known: BTreeSet<&str> = layout.iter().map(|t| t.name.as_str()).collect();
        let mut names: Vec<&str> = st.names();
        names.sort_unstable();
        if let Some(extra) = names.iter().find(|n| !known.contains(*n)) {
            return Err(Error::UnexpectedTensor(extra.to_string()));
        }
        // Shapes and dtypes of every tensor are checked before anything is allocated.
        for spec in &layout {
            let view = st
                .tensor(&spec.name)
                .map_err(|_| Error::MissingTensor(spec.name.clone()))?;
            if view.shape() != spec.shape().as_slice() {
                return Err(Error::WrongShape {
                    name: spec.name.clone(),
                    expected: [spec.rows, spec.cols],
                    found: view.shape().to_vec(),
                });
            }
            if !matches!(view.dtype(), Dtype::F32 | Dtype::F16 | Dtype::BF16) {
                return Err(Error::UnsupportedDtype {
                    name: spec.name.clone(),
                    dtype: alloc::format!("{:?}", view.dtype()),
                });
            }
        }
        let mut model = Model::zeros(config);
        model.fingerprint = crate::model::fingerprint(bytes);
        let mut values = Vec::new();
        for spec in &layout {
            let view = st
                .tensor(&spec.name)
                .map_err(|_| Error::MissingTensor(spec.name.clone()))?;
            values.clear();
            values.resize(spec.numel(), 0.0);
            decode_f32(&spec.name, view.dtype(), view.data(), &mut values)?;
            if values.iter().any(|v| !v.is_finite()) {
                return Err(Error::NonFiniteWeight(spec.name.clone()));
            }
            let f16 = view.dtype() == Dtype::F16;
            model.half_cache |= f16 && spec.cols > 0;
            // PyTorch's [out, in] becomes the kernels' packed [in, out].
            let pack = |rows: usize, cols: usize, vals: &[f32]| {
                let mut t = alloc::vec![0.0f32; rows * cols];
                for r in 0..rows {
                    for c in 0..cols {
                        t[c * rows + r] = vals[r * cols + c];
                    }
                }
                Packed::new(cols, rows, &t, f16)
            };
            match model.parameter_mut(&spec.name) {
                Some(Parameter::Matrix(m)) => *m = pack(spec.rows, spec.cols, &values),
                Some(Parameter::Vector(v)) if v.len() == values.len() => v.copy_from_slice(&values),
                Some(Parameter::InProjWeight(layer)) => {
                    let e = spec.cols;
                    layer.q_proj.weight = pack(e, e, &values[..e * e]);
                    layer.k_proj.weight = pack(e, e, &values[e * e..2 * e * e]);
                    layer.v_proj.weight = pack(e, e, &values[2 * e * e..]);
                }
                Some(Parameter::InProjBias(layer)) => {
                    let e = spec.rows / 3;
                    layer.q_proj.bias = Some(values[..e].to_vec());
                    layer.k_proj.bias = Some(values[e..2 * e].to_vec());
                    layer.v_proj.bias = Some(values[2 * e..].to_vec());
                }
                _ => {
                    return Err(Error::InconsistentConfig(
                        "tensor layout and model disagree",
                    ))
                }
            }
        }
        Ok(model)
    }
}
