//! Reading the weight format: a safetensors file whose tensors are named and shaped as
//! [`ModelConfig::tensor_layout`] lists and whose metadata holds the configuration
//! ([`ModelConfig::to_metadata`]). F32, F16 and BF16 tensors load; compute is f32. Weight
//! matrices of an F16 file stay f16 in memory (converted to f32 inside the kernels).
//!
//! A version-3 file may hold its weight matrices as int8 (dtype I8, values in -127..=127,
//! all matrices or none): each such `[rows, cols]` tensor comes with an F32 tensor of
//! `rows` scales ([`TensorSpec::scale_name`]), finite and > 0, and the weight is
//! `value * scale` of its row (its output channel). Vectors stay F32. An int8 model keeps
//! its context cache in f16, so its step streams a quarter of the f32 weight bytes and
//! half of the cache bytes.
//!
//! Every check runs before any arithmetic, and every failure is an [`Error`]: the loader
//! never panics, whatever the bytes (see the property tests of `oswm-infer/tests/format.rs`).

use crate::config::{ModelConfig, TensorSpec, INT8_FORMAT_VERSION};
use crate::error::Error;
use crate::matmul::{Packed, WeightDtype, INT8_MAX};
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
    read_header(bytes).map(|(config, _)| config)
}

/// The configuration and the format version from one parse of the header.
fn read_header(bytes: &[u8]) -> Result<(ModelConfig, Option<u32>), Error> {
    let (n, meta) = SafeTensors::read_metadata(bytes).map_err(|e| Error::Format(e.to_string()))?;
    // read_metadata checked that the 8-byte length prefix and its n header bytes exist.
    check_unique_keys(&bytes[8..8 + n])?;
    let md = meta.metadata().as_ref();
    let get = |k: &str| md.and_then(|m| m.get(k)).map(String::as_str);
    let version = get("oswm.format_version").and_then(|v| v.parse::<u32>().ok());
    check_checksum(bytes, n, get(CHECKSUM_KEY))?;
    Ok((ModelConfig::from_metadata(get)?, version))
}

/// Checks the checksum of a safetensors file written by this project (a model file or a
/// training checkpoint), if it carries one ([`CHECKSUM_KEY`]); a file without one passes.
pub fn verify_checksum(bytes: &[u8]) -> Result<(), Error> {
    let (n, meta) = SafeTensors::read_metadata(bytes).map_err(|e| Error::Format(e.to_string()))?;
    let value = meta.metadata().as_ref().and_then(|m| m.get(CHECKSUM_KEY));
    check_checksum(bytes, n, value.map(String::as_str))
}

/// `value` (the checksum entry, if any) against the bytes after the `n`-byte header.
fn check_checksum(bytes: &[u8], n: usize, value: Option<&str>) -> Result<(), Error> {
    let Some(v) = value else {
        return Ok(());
    };
    let expected = parse_checksum(v).ok_or_else(|| Error::BadMetadata {
        key: CHECKSUM_KEY,
        value: v.into(),
    })?;
    let found = crc32fast::hash(&bytes[8 + n..]);
    if found == expected {
        Ok(())
    } else {
        Err(Error::Checksum { expected, found })
    }
}

/// The metadata key of a weight file's checksum: `crc32:` and 8 lowercase hex digits, the
/// CRC-32 (IEEE, as zlib's) of every byte after the header (the tensors' data). Files
/// this project writes carry it; a file without it (an older one, another writer's) loads
/// unchecked.
pub const CHECKSUM_KEY: &str = "oswm.checksum";

/// The CRC of a checksum value `crc32:xxxxxxxx`.
fn parse_checksum(v: &str) -> Option<u32> {
    let hex = v.strip_prefix("crc32:")?;
    let lower = hex.len() == 8 && hex.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'));
    lower.then(|| u32::from_str_radix(hex, 16).ok()).flatten()
}

/// The scales of an int8 matrix, checked: an F32 tensor of `spec.rows` values, each
/// finite and > 0.
fn int8_scales(st: &SafeTensors, spec: &TensorSpec) -> Result<Vec<f32>, Error> {
    let name = spec.scale_name();
    let view = st
        .tensor(&name)
        .map_err(|_| Error::MissingTensor(name.clone()))?;
    if view.shape() != [spec.rows] {
        return Err(Error::WrongShape {
            name,
            expected: alloc::vec![spec.rows],
            found: view.shape().to_vec(),
        });
    }
    if view.dtype() != Dtype::F32 {
        return Err(Error::UnsupportedDtype {
            name,
            dtype: alloc::format!("{:?} (int8 scales are F32)", view.dtype()),
        });
    }
    let mut scales = alloc::vec![0.0f32; spec.rows];
    decode_f32(&name, Dtype::F32, view.data(), &mut scales)?;
    if scales.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(Error::BadScale(name));
    }
    Ok(scales)
}

/// The values of an int8 tensor, checked to lie in -127..=127.
fn int8_values(name: &str, bytes: &[u8]) -> Result<Vec<i8>, Error> {
    let q: Vec<i8> = bytes.iter().map(|b| *b as i8).collect();
    if q.iter().any(|v| *v < -INT8_MAX) {
        return Err(Error::Format(alloc::format!(
            "int8 tensor `{name}` holds -128 (the range is symmetric, -127..=127)"
        )));
    }
    Ok(q)
}

/// Decodes any tensor of the format to f32, dequantising an int8 matrix with its scales
/// (the trainer and the exporter read files through this).
pub fn tensor_f32(st: &SafeTensors, spec: &TensorSpec, out: &mut [f32]) -> Result<(), Error> {
    let view = st
        .tensor(&spec.name)
        .map_err(|_| Error::MissingTensor(spec.name.clone()))?;
    if view.dtype() == Dtype::I8 {
        let scales = int8_scales(st, spec)?;
        let q = int8_values(&spec.name, view.data())?;
        let cols = spec.cols.max(1);
        for (at, (o, v)) in out.iter_mut().zip(&q).enumerate() {
            *o = *v as f32 * scales[at / cols];
        }
        Ok(())
    } else {
        decode_f32(&spec.name, view.dtype(), view.data(), out)
    }
}

impl Model {
    /// Loads and validates a model from the bytes of a safetensors file. Anything that is
    /// not a model of this format is a typed error, never a panic:
    ///
    /// ```
    /// use oswm_infer::{Error, Model};
    /// let bytes = include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/tiny.safetensors"));
    /// let model = Model::from_safetensors(bytes).unwrap();
    /// assert!(model.config.parameter_count() > 0);
    /// assert!(matches!(Model::from_safetensors(b"not a model"), Err(Error::Format(_))));
    /// assert!(Model::from_safetensors(&bytes[..bytes.len() - 1]).is_err());
    /// ```
    pub fn from_safetensors(bytes: &[u8]) -> Result<Model, Error> {
        let (config, version) = read_header(bytes)?;
        let st = SafeTensors::deserialize(bytes).map_err(|e| Error::Format(e.to_string()))?;
        let layout = config.tensor_layout();
        let int8 = layout
            .iter()
            .any(|spec| st.tensor(&spec.name).is_ok_and(|v| v.dtype() == Dtype::I8));
        let scale_names: Vec<String> = if int8 {
            layout
                .iter()
                .filter(|t| t.cols > 0)
                .map(TensorSpec::scale_name)
                .collect()
        } else {
            Vec::new()
        };
        let known: BTreeSet<&str> = layout
            .iter()
            .map(|t| t.name.as_str())
            .chain(scale_names.iter().map(String::as_str))
            .collect();
        let mut names: Vec<&str> = st.names();
        names.sort_unstable();
        if let Some(extra) = names.iter().find(|n| !known.contains(*n)) {
            return Err(Error::UnexpectedTensor(extra.to_string()));
        }
        if int8 && version < Some(INT8_FORMAT_VERSION) {
            return Err(Error::Format(alloc::format!(
                "int8 tensors need format version {INT8_FORMAT_VERSION} or later"
            )));
        }
        // Shapes and dtypes of every tensor are checked before anything is allocated.
        for spec in &layout {
            let view = st
                .tensor(&spec.name)
                .map_err(|_| Error::MissingTensor(spec.name.clone()))?;
            if view.shape() != spec.shape().as_slice() {
                return Err(Error::WrongShape {
                    name: spec.name.clone(),
                    expected: spec.shape(),
                    found: view.shape().to_vec(),
                });
            }
            let is_matrix = spec.cols > 0;
            let why = match view.dtype() {
                Dtype::I8 if !is_matrix => " (only weight matrices may be int8)",
                Dtype::I8 => "",
                Dtype::F32 | Dtype::F16 | Dtype::BF16 if int8 && is_matrix => {
                    " (an int8 file has every weight matrix in I8)"
                }
                Dtype::F32 | Dtype::F16 | Dtype::BF16 => "",
                _ => " (F32, F16, BF16 or, for matrices, I8)",
            };
            if !why.is_empty() {
                return Err(Error::UnsupportedDtype {
                    name: spec.name.clone(),
                    dtype: alloc::format!("{:?}{why}", view.dtype()),
                });
            }
        }
        let mut model = Model::zeros(config);
        model.fingerprint = crate::model::fingerprint(bytes);
        let mut values = Vec::new();
        for (index, spec) in layout.iter().enumerate() {
            let view = st
                .tensor(&spec.name)
                .map_err(|_| Error::MissingTensor(spec.name.clone()))?;
            let dtype = match view.dtype() {
                Dtype::I8 => WeightDtype::Int8,
                Dtype::F16 if spec.cols > 0 => WeightDtype::F16,
                _ => WeightDtype::F32,
            };
            // Int8 matrices keep their integers and scales; float tensors decode to f32.
            let (q, scales) = if dtype == WeightDtype::Int8 {
                (
                    int8_values(&spec.name, view.data())?,
                    int8_scales(&st, spec)?,
                )
            } else {
                values.clear();
                values.resize(spec.numel(), 0.0);
                decode_f32(&spec.name, view.dtype(), view.data(), &mut values)?;
                if values.iter().any(|v| !v.is_finite()) {
                    return Err(Error::NonFiniteWeight(spec.name.clone()));
                }
                (Vec::new(), Vec::new())
            };
            if dtype != WeightDtype::F32 {
                model.weight_dtype = dtype;
                model.half_cache = true;
            }
            // PyTorch's [out, in] becomes the kernels' packed [in, out]; `first` is the
            // first of the `rows` output rows taken.
            let pack = |first: usize, rows: usize| {
                let cols = spec.cols;
                let src = first * cols..(first + rows) * cols;
                if dtype == WeightDtype::Int8 {
                    let mut t = alloc::vec![0i8; rows * cols];
                    for (at, v) in q[src].iter().enumerate() {
                        t[(at % cols) * rows + at / cols] = *v;
                    }
                    Packed::from_int8(cols, rows, &t, &scales[first..first + rows])
                } else {
                    let mut t = alloc::vec![0.0f32; rows * cols];
                    for (at, v) in values[src].iter().enumerate() {
                        t[(at % cols) * rows + at / cols] = *v;
                    }
                    Packed::new(cols, rows, &t, dtype == WeightDtype::F16)
                }
            };
            match model.parameter_at(index) {
                Some(Parameter::Matrix(m)) if (m.k, m.n) == (spec.cols, spec.rows) => {
                    *m = pack(0, spec.rows)
                }
                Some(Parameter::Vector(v)) if v.len() == values.len() => v.copy_from_slice(&values),
                Some(Parameter::InProjWeight(layer)) => {
                    let e = spec.cols;
                    layer.q_proj.weight = pack(0, e);
                    layer.k_proj.weight = pack(e, e);
                    layer.v_proj.weight = pack(2 * e, e);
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
