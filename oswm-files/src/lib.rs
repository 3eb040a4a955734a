//! Writing files so that a reader never sees half of one, and the safetensors container
//! that the weight format, checkpoints, prior batches and experts are written in: shared
//! by the trainer and the command line, which each write both.

use safetensors::Dtype;
use std::io::Write;
use std::path::Path;

/// [`safetensors_bytes`] with one more metadata entry, `checksum_key`: `crc32:` and the
/// 8 lowercase hex digits of the CRC-32 (IEEE) of the tensors' bytes, all of them in file
/// order, which is everything after the header. A loader that finds the key checks it.
pub fn safetensors_bytes_with_checksum(
    tensors: &[(String, Dtype, Vec<usize>, Vec<u8>)],
    metadata: &[(String, String)],
    checksum_key: &str,
) -> Vec<u8> {
    let mut crc = crc32fast::Hasher::new();
    for (_, _, _, bytes) in tensors {
        crc.update(bytes);
    }
    let mut meta: Vec<(String, String)> = metadata
        .iter()
        .filter(|(k, _)| k != checksum_key)
        .cloned()
        .collect();
    meta.push((
        checksum_key.to_string(),
        format!("crc32:{:08x}", crc.finalize()),
    ));
    safetensors_bytes(tensors, &meta)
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

/// The first of `inputs` that is the same file as `out` (through any path or link), if
/// any: writing `out` would replace that input. An `out` that does not exist yet (or is a
/// dangling link) is none of the inputs, which exist.
pub fn output_among_inputs<'a>(out: &Path, inputs: &[&'a Path]) -> Option<&'a Path> {
    let target = std::fs::canonicalize(out).ok()?;
    inputs
        .iter()
        .copied()
        .find(|input| std::fs::canonicalize(input).is_ok_and(|p| p == target))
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
            let resolved = follow_links(path)?;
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

/// Links a path may pass through before it counts as a loop (Linux's own limit).
const MAX_LINKS: usize = 40;

/// The path a chain of symlinks ends at: an existing file, or the missing name a dangling
/// link points to (which is then created). A chain that loops, or is longer than
/// [`MAX_LINKS`], is an error and nothing on it is touched.
fn follow_links(path: &Path) -> std::io::Result<std::path::PathBuf> {
    let mut at = path.to_path_buf();
    for _ in 0..=MAX_LINKS {
        match std::fs::symlink_metadata(&at) {
            Ok(m) if m.file_type().is_symlink() => {
                let link = std::fs::read_link(&at)?;
                at = match at.parent() {
                    Some(dir) if link.is_relative() => dir.join(link),
                    _ => link,
                };
            }
            Ok(_) => return Ok(at),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(at),
            Err(e) => return Err(e),
        }
    }
    Err(std::io::Error::new(
        std::io::ErrorKind::InvalidInput,
        format!(
            "{}: a loop of symbolic links (or more than {MAX_LINKS}); refusing to write through it",
            path.display()
        ),
    ))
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
