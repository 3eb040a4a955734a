use oswm_train::train::{TrainConfig, Trainer};
fn main() {
    let path = std::env::args().nth(1).unwrap();
    let c = TrainConfig::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap();
    let t0 = std::time::Instant::now();
    let b = oswm_train::prior::sample_batch(
        &c.prior,
        oswm_infer::Target::NextState,
        1,
        &[1],
        c.batch_size,
    );
    println!("prior batch {:?}", t0.elapsed());
    let _ = b;
    let mut t = Trainer::new(c).unwrap();
    println!("params {}", t.net.n_params);
    oswm_train::train::retain_freed_memory();
    let mut g = oswm_train::train::Gradients::default();
    for _ in 0..2 {
        let t0 = std::time::Instant::now();
        let r = t.train_step(&mut g).unwrap();
        println!("step {:?} loss {}", t0.elapsed(), r.train_loss);
    }
}
