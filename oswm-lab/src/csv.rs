//! The CSV files of `oswm predict`: a header row, then numbers. Errors name the file, the
//! line and the column (1-based).

use crate::{Error, Result};
use std::path::Path;

/// A parsed numeric table.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// Column names.
    pub header: Vec<String>,
    /// Rows of `header.len()` values.
    pub rows: Vec<Vec<f32>>,
    /// The 1-based line of the file each row came from (blank lines are skipped, so
    /// errors about row `i` must name `lines[i]`, not `i + 2`).
    pub lines: Vec<usize>,
}

/// At most this many characters of a bad cell are echoed in an error.
const ECHO: usize = 40;

/// `text` with its control characters (a raw CR, an escape) written as Rust escapes, so
/// that an error that quotes it stays one line of plain text.
fn printable(text: &str) -> String {
    text.chars()
        .map(|c| {
            if c.is_control() {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}

/// `cell`, cut to [`ECHO`] characters with an ellipsis, control characters escaped (an
/// error stays one line of plain text).
fn echo(cell: &str) -> String {
    let mut it = cell.chars();
    let head = printable(&it.by_ref().take(ECHO).collect::<String>());
    if it.next().is_some() {
        format!("{head}...")
    } else {
        head
    }
}

/// Parses CSV text; `name` labels errors (usually the file path).
pub fn parse(name: &str, text: &str) -> Result<Table> {
    // A UTF-8 byte-order mark (spreadsheets write one) is not part of the first name.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    // Lines ended by CR alone (classic Mac OS, some exporters): CR is their separator.
    let unified;
    let text = if text.contains('\r') && !text.contains('\n') {
        unified = text.replace('\r', "\n");
        unified.as_str()
    } else {
        text
    };
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, head) = lines.next().ok_or_else(|| {
        Error::Malformed(format!("{name}:1:1: empty file, expected a header row"))
    })?;
    let header: Vec<String> = head.split(',').map(|h| h.trim().to_string()).collect();
    let (mut rows, mut line_numbers) = (Vec::new(), Vec::new());
    for (i, line) in lines {
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != header.len() {
            return Err(Error::Malformed(format!(
                "{name}:{}:{}: {} fields, the header has {}",
                i + 1,
                fields.len().min(header.len()) + 1,
                fields.len(),
                header.len()
            )));
        }
        let mut row = Vec::with_capacity(fields.len());
        for (j, f) in fields.iter().enumerate() {
            let v: f32 = f.trim().parse().map_err(|_| {
                Error::Malformed(format!(
                    "{name}:{}:{}: `{}` in column {} is not a number",
                    i + 1,
                    j + 1,
                    echo(f.trim()),
                    echo(&header[j])
                ))
            })?;
            if !v.is_finite() {
                return Err(Error::Malformed(format!(
                    "{name}:{}:{}: value in column {} is not finite",
                    i + 1,
                    j + 1,
                    header[j]
                )));
            }
            row.push(v);
        }
        rows.push(row);
        line_numbers.push(i + 1);
    }
    Ok(Table {
        header,
        rows,
        lines: line_numbers,
    })
}

/// Reads and parses a CSV file; text that is not UTF-8 is an error naming the line and
/// column of the first bad byte.
pub fn read(path: &Path) -> Result<Table> {
    let name = path.display().to_string();
    let bytes = crate::files::read(path)?;
    let text = std::str::from_utf8(&bytes).map_err(|e| {
        let good = &bytes[..e.valid_up_to()];
        let line = good.iter().filter(|b| **b == b'\n').count() + 1;
        let start = good.iter().rposition(|b| *b == b'\n').map_or(0, |p| p + 1);
        let col = String::from_utf8_lossy(&good[start..]).chars().count() + 1;
        Error::Malformed(format!("{name}:{line}:{col}: not UTF-8 text"))
    })?;
    parse(&name, text)
}

/// Counts the consecutive columns `prefix0, prefix1, ...` starting at column `at`.
pub fn count_prefixed(header: &[String], at: usize, prefix: &str) -> usize {
    let mut n = 0;
    while at + n < header.len() && header[at + n] == format!("{prefix}{n}") {
        n += 1;
    }
    n
}

/// Checks that the header is exactly `expected`.
pub fn expect_header(name: &str, header: &[String], expected: &[String]) -> Result<()> {
    for (j, want) in expected.iter().enumerate() {
        match header.get(j) {
            Some(h) if h == want => {}
            Some(h) => {
                return Err(Error::Malformed(format!(
                    "{name}:1:{}: header `{}`, expected `{want}`",
                    j + 1,
                    printable(h)
                )))
            }
            None => {
                return Err(Error::Malformed(format!(
                    "{name}:1:{}: header ends, expected `{want}`",
                    j + 1
                )))
            }
        }
    }
    if header.len() > expected.len() {
        return Err(Error::Malformed(format!(
            "{name}:1:{}: unexpected column `{}`",
            expected.len() + 1,
            printable(&header[expected.len()])
        )));
    }
    Ok(())
}

/// The names `prefix0..prefix{n-1}`.
pub fn names(prefix: &str, n: usize) -> Vec<String> {
    (0..n).map(|i| format!("{prefix}{i}")).collect()
}
