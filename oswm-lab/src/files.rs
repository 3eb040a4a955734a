//! Reading and writing files with errors that name them: what every command and
//! experiment reads (models, contexts, configurations) and writes (results, models), the
//! writes atomic ([`oswm_files::write_atomic`]).

use crate::{Error, Result};
use std::path::Path;

/// Reads a file, naming it in the error.
pub fn read(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// Writes a file atomically (all or nothing), naming it in the error.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    oswm_files::write_atomic(path, bytes).map_err(|e| Error::io(path, e))
}
