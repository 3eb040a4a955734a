//! `oswm inspect`.

use std::path::Path;

pub fn run(path: &Path) -> Result<(), String> {
    let model = super::load_model(path)?;
    let c = &model.config;
    crate::outln!("{}", path.display())?;
    crate::outln!("  format version      {}", oswm_infer::FORMAT_VERSION)?;
    crate::outln!(
        "  state / action dims {} / {}",
        c.max_state_dims,
        c.max_action_dims
    )?;
    crate::outln!(
        "  transformer         E={} heads={} layers={} ffn={}",
        c.emsize,
        c.nhead,
        c.nlayers,
        c.nhid
    )?;
    for (name, b) in [("encoder", &c.encoder), ("decoder", &c.decoder)] {
        crate::outln!(
            "  {name:<19} width={} depth={} activation={} bias={} residual={}",
            b.width,
            b.depth,
            b.activation.name(),
            b.bias,
            b.residual
        )?;
    }
    crate::outln!("  parameters          {}", c.parameter_count())?;
    Ok(())
}
