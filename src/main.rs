//! `oswm`: the command line of One-Shot World Models.

use clap::Parser;

fn main() {
    let cli = oswm::commands::Cli::parse();
    if let Err(e) = oswm::commands::run(cli) {
        oswm::errln!("oswm: {e}");
        std::process::exit(1);
    }
}
