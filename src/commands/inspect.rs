//! `oswm inspect`.

use std::path::Path;

pub fn run(path: &Path) -> Result<(), String> {
    let model = super::load_model(path)?;
    let c = &model.config;
    println!("{}", path.display());
    println!("  format version      {}", oswm_infer::FORMAT_VERSION);
    println!(
        "  state / action dims {} / {}",
        c.max_state_dims, c.max_action_dims
    );
    println!(
        "  transformer         E={} heads={} layers={} ffn={}",
        c.emsize, c.nhead, c.nlayers, c.nhid
    );
    for (name, b) in [("encoder", &c.encoder), ("decoder", &c.decoder)] {
        println!(
            "  {name:<19} width={} depth={} activation={} bias={} residual={}",
            b.width,
            b.depth,
            b.activation.name(),
            b.bias,
            b.residual
        );
    }
    println!("  parameters          {}", c.parameter_count());
    Ok(())
}
