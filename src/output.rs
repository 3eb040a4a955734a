//! Writing to standard output and standard error without panicking. `println!` panics
//! when stdout is a closed pipe (`oswm predict ... | head -1`) or a full disk; here a
//! closed pipe ends the process quietly, with the status a shell reports for SIGPIPE
//! (141), and any other failure is a one-line error. Progress and diagnostics on stderr
//! go through `oswm_lab::errln!`, best effort.

use std::io::Write;

/// Exit status after a closed stdout pipe: 128 + SIGPIPE, as a shell reports it.
pub const CLOSED_PIPE_STATUS: i32 = 141;

/// Writes `text` to stdout and flushes it.
pub fn stdout(text: &str) -> Result<(), crate::error::CliError> {
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|_| out.flush()) {
        Ok(()) => Ok(()),
        Err(e) => fail(e),
    }
}

/// The outcome of a failed write to stdout: a quiet exit for a closed pipe, else an error.
pub fn fail(e: std::io::Error) -> Result<(), crate::error::CliError> {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        std::process::exit(CLOSED_PIPE_STATUS);
    }
    Err(crate::error::CliError::Output(e))
}

/// `println!` to stdout without the panic; evaluates to `Result<(), crate::error::CliError>`.
#[macro_export]
macro_rules! outln {
    ($($t:tt)*) => { $crate::output::stdout(&format!("{}\n", format_args!($($t)*))) };
}

/// `print!` to stdout without the panic; evaluates to `Result<(), crate::error::CliError>`.
#[macro_export]
macro_rules! out {
    ($($t:tt)*) => { $crate::output::stdout(&format!($($t)*)) };
}
