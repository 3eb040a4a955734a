//! Running the `oswm` binary from an integration test.

/// Runs `oswm ARGS...` to completion and returns its status and output.
pub fn oswm(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_oswm"))
        .args(args)
        .output()
        .unwrap()
}
