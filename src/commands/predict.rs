pub fn run(
    _: &std::path::Path,
    _: &std::path::Path,
    _: &std::path::Path,
    _: Option<&std::path::Path>,
    _: Option<usize>,
) -> Result<(), String> {
    Err("todo".into())
}
