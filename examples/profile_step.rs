//! Profiling aid: repeats cached steps at a given batch size and prints the time they
//! took; `N` sets how many (default 2,000 / batch, at least 20), `MODEL` a model file
//! (default: the paper size with random weights), `ISA=avx2` or `ISA=portable` a lower
//! kernel level than this CPU's best.
//! `N=200 cargo run --release --example profile_step -- 64`
use oswm_infer::{config::ModelConfig, Context, Model, Workspace};
use oswm_infer::{Predictions, Queries};
use oswm_train::export::{to_safetensors, ExportDtype};
use oswm_train::network::Network;
use oswm_train::params::{init_params, Init};

fn main() {
    use oswm_infer::cpu::{set_ceiling, Isa};
    match std::env::var("ISA").as_deref() {
        Ok("avx2") => set_ceiling(Some(Isa::Avx2)),
        Ok("portable") => set_ceiling(Some(Isa::Portable)),
        _ => {}
    }
    let b: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(64);
    let model = match std::env::var_os("MODEL") {
        Some(path) => Model::from_safetensors(&std::fs::read(path).unwrap()).unwrap(),
        None => {
            let net = Network::new(ModelConfig::paper());
            let p = init_params(&net, Init::NonZero, 0);
            Model::from_safetensors(&to_safetensors(&net, &p, ExportDtype::F32)).unwrap()
        }
    };
    let ctx = Context::encode(&model, &oswm_lab::bench::transitions(1000, 1)).unwrap();
    let q = oswm_lab::bench::transitions(b, 2);
    let s: Vec<f32> = (0..b).flat_map(|i| q.state(i).to_vec()).collect();
    let a: Vec<f32> = (0..b).flat_map(|i| q.action(i).to_vec()).collect();
    let mut ws = Workspace::with_capacity(&model, &ctx, b);
    let (mut ns, mut r) = (vec![0.0; 4 * b], vec![0.0; b]);
    let t = std::time::Instant::now();
    for _ in 0..std::env::var("N")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or((2000 / b).max(20))
    {
        ws.predict(
            &model,
            &ctx,
            Queries::new(&s, &a),
            Predictions::new(&mut ns, &mut r),
        )
        .unwrap();
    }
    println!("{:?}", t.elapsed());
}
