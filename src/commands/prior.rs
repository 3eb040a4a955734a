#[derive(Debug, clap::Subcommand)]
pub enum PriorCommand {
    Sample,
}
pub fn run(_: PriorCommand) -> Result<(), String> {
    Err("todo".into())
}
