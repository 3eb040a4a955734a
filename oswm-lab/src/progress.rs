//! Progress lines on standard error, best effort: a run's progress is never worth failing
//! the run for, and when stderr itself fails there is nowhere to report it. Results go to
//! files or to the caller, never here.

use std::io::Write;

/// Writes `text` to stderr and flushes it, ignoring failure.
pub fn stderr(text: &str) {
    let mut err = std::io::stderr().lock();
    let _ = err.write_all(text.as_bytes()).and_then(|_| err.flush());
}

/// `eprintln!` without the panic (best effort).
#[macro_export]
macro_rules! errln {
    () => { $crate::progress::stderr("\n") };
    ($($t:tt)*) => { $crate::progress::stderr(&format!("{}\n", format_args!($($t)*))) };
}

/// `eprint!` without the panic (best effort).
#[macro_export]
macro_rules! err {
    ($($t:tt)*) => { $crate::progress::stderr(&format!($($t)*)) };
}
