//! `oswm`: the command line of One-Shot World Models.

use clap::Parser;

// Counts heap bytes for `oswm bench`'s memory figures.
#[global_allocator]
static ALLOCATOR: oswm_lab::memory::PeakAlloc = oswm_lab::memory::PeakAlloc;

fn main() {
    let cli = oswm::commands::Cli::parse();
    if let Err(e) = oswm::commands::run(cli) {
        oswm_lab::errln!("oswm: {e}");
        std::process::exit(1);
    }
}
