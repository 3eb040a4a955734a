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

/// The line a run closes with on stderr: which closed-form baseline encoded its context
/// (what `auto` chose) and the model's setting, after `label`.
pub fn context_baseline(label: &str, model: &oswm_infer::Model, ctx: &oswm_infer::Context) {
    crate::errln!(
        "{label}the context of {} transitions was encoded with the {} baseline ({})",
        ctx.len(),
        ctx.baseline().name(),
        model.config.baseline.name()
    );
}
