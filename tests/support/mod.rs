//! Helpers shared by the integration tests that rebuild altered model files.

use safetensors::Dtype;

/// A model file's tensors (name, dtype, shape, bytes) in file order, and its metadata.
pub type Parts = (
    Vec<(String, Dtype, Vec<usize>, Vec<u8>)>,
    Vec<(String, String)>,
);

/// The parts of the model file at `path` (relative to the crate root).
pub fn parts_of(path: &str) -> Parts {
    let bytes = std::fs::read(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path)).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let (_, md) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let meta = md.metadata().clone().unwrap().into_iter().collect();
    let mut names: Vec<(String, usize)> = md
        .offset_keys()
        .into_iter()
        .enumerate()
        .map(|(i, n)| (n, i))
        .collect();
    names.sort_by_key(|(_, i)| *i);
    let tensors = names
        .into_iter()
        .map(|(n, _)| {
            let v = st.tensor(&n).unwrap();
            (n, v.dtype(), v.shape().to_vec(), v.data().to_vec())
        })
        .collect();
    (tensors, meta)
}
