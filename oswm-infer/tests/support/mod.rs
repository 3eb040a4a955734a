//! What the engine's integration tests share: the repository's fixtures, a reader of
//! their CSV files, and the parts of a model file to rebuild altered copies from.
#![allow(dead_code)] // each test file uses its own part of this

use safetensors::Dtype;
use std::path::{Path, PathBuf};

/// The repository root (the engine's fixtures live in `fixtures/` beside every crate).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A file of `fixtures/`.
pub fn fixture(name: &str) -> PathBuf {
    root().join("fixtures").join(name)
}

/// The fixtures' CSV files: a header, then rows of numbers. Only what the fixtures hold
/// (the CLI's reader, with its dialects and errors, is tested in the root crate).
pub mod csv {
    use std::path::Path;

    /// A CSV file's header and rows.
    pub struct Table {
        pub header: Vec<String>,
        pub rows: Vec<Vec<f32>>,
    }

    /// Reads a fixture CSV, failing with the file and line on anything unexpected.
    pub fn read(path: &Path) -> Result<Table, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        let header = lines
            .next()
            .ok_or_else(|| format!("{}: empty", path.display()))?
            .split(',')
            .map(|h| h.trim().to_string())
            .collect::<Vec<_>>();
        let rows = lines
            .enumerate()
            .map(|(i, l)| {
                let row = l
                    .split(',')
                    .map(|v| v.trim().parse::<f32>())
                    .collect::<Result<Vec<_>, _>>()
                    .map_err(|e| format!("{} row {}: {e}", path.display(), i + 1))?;
                if row.len() == header.len() {
                    Ok(row)
                } else {
                    Err(format!(
                        "{} row {}: {} values",
                        path.display(),
                        i + 1,
                        row.len()
                    ))
                }
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Table { header, rows })
    }
}

/// A model file's tensors (name, dtype, shape, bytes) in file order, and its metadata.
pub type Parts = (
    Vec<(String, Dtype, Vec<usize>, Vec<u8>)>,
    Vec<(String, String)>,
);

/// The parts of the model file at `path` (relative to the repository root).
pub fn parts_of(path: &str) -> Parts {
    let bytes = std::fs::read(root().join(path)).unwrap();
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
