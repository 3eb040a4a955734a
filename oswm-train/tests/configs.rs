//! The shipped configuration files parse and say what they claim.

use oswm_train::prior::PriorConfig;
use oswm_train::train::{ModelSpec, TrainConfig};

fn read(name: &str) -> String {
    std::fs::read_to_string(format!("{}/../configs/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

#[test]
fn prior_configs_are_the_default_and_the_nn_only_prior() {
    assert_eq!(
        PriorConfig::from_toml(&read("prior-default.toml")).unwrap(),
        PriorConfig::default()
    );
    assert_eq!(
        PriorConfig::from_toml(&read("prior-nn-only.toml")).unwrap(),
        PriorConfig::nn_only()
    );
}

#[test]
fn training_configs_parse_and_paper_has_the_spec_sizes() {
    let paper = TrainConfig::from_toml(&read("paper.toml")).unwrap();
    assert_eq!(paper.model, ModelSpec::paper());
    assert_eq!(paper.batch_size, 8);
    assert_eq!(
        (paper.lr, paper.weight_decay, paper.clip_norm),
        (5e-5, 0.0, 1.0)
    );
    assert_eq!(paper.prior, PriorConfig::default());
    let default = TrainConfig::from_toml(&read("default.toml")).unwrap();
    assert!(default.steps >= 5000);
}
