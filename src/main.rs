//! `oswm`: the command line of One-Shot World Models.

use clap::error::ErrorKind;
use clap::Parser;

// Counts heap bytes for `oswm bench`'s memory figures.
#[global_allocator]
static ALLOCATOR: oswm_lab::memory::PeakAlloc = oswm_lab::memory::PeakAlloc;

fn main() {
    let cli = match oswm::commands::Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) => {
            // Help and version go to stdout, checked like every other output: a full
            // disk is an error, a closed pipe a quiet exit.
            let text = e.render().to_string();
            if let Err(e) = oswm::output::stdout(&text) {
                oswm_lab::errln!("oswm: {e}");
                std::process::exit(1);
            }
            return;
        }
        Err(e) => {
            oswm_lab::errln!("oswm: {}", usage_line(&e));
            std::process::exit(1);
        }
    };
    if let Err(e) = oswm::commands::run(cli) {
        oswm_lab::errln!("oswm: {e}");
        std::process::exit(1);
    }
}

/// A usage error of clap's on one line: its message and the values it would take,
/// without the usage block and the pointer to `--help` that clap prints below it.
fn usage_line(e: &clap::Error) -> String {
    let text = e.render().to_string();
    let parts: Vec<&str> = text
        .lines()
        .map(str::trim)
        .take_while(|l| !l.starts_with("Usage:") && !l.starts_with("For more information"))
        .filter(|l| !l.is_empty())
        .map(|l| l.strip_prefix("error: ").unwrap_or(l))
        .collect();
    parts.join(" ")
}
