//! The shipped configuration files parse and say what they claim.

use oswm_matmul::MatmulPath;
use oswm_train::prior::PriorConfig;
use oswm_train::train::{ModelSpec, Precision, TrainConfig};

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

#[test]
fn matmul_precision_is_a_key_that_a_run_may_change() {
    let base = read("default-delta.toml");
    let auto = TrainConfig::from_toml(&base).unwrap();
    assert_eq!(auto.matmul, Precision::Auto);
    assert!(
        !auto.to_toml().contains("matmul"),
        "auto is not written out"
    );
    let f32 = TrainConfig::from_toml(&format!("matmul = \"f32\"\n{base}")).unwrap();
    assert_eq!(f32.matmul, Precision::F32);
    assert_eq!(f32.matmul.path().unwrap(), MatmulPath::F32);
    assert!(f32.continues(&auto, 100) && auto.continues(&f32, 100));
    let err = TrainConfig::from_toml(&format!("matmul = \"fp8\"\n{base}")).unwrap_err();
    assert!(err.to_string().contains("fp8"), "{err}");
    match MatmulPath::fastest_bf16() {
        Some(p) => assert_eq!(Precision::Bf16.path().unwrap(), p),
        None => assert!(Precision::Bf16
            .path()
            .unwrap_err()
            .to_string()
            .contains("neither AMX-BF16 nor AVX512-BF16")),
    }
    let bf16 = TrainConfig::from_toml(&read("bf16-check.toml")).unwrap();
    assert_eq!(bf16.model, auto.model, "the check trains the default shape");
}

#[test]
fn the_angles_run_warm_starts_the_long_runs_model_under_the_extended_prior() {
    let angles = TrainConfig::from_toml(&read("default-delta-angles.toml")).unwrap();
    let long = TrainConfig::from_toml(&read("default-delta.toml")).unwrap();
    assert_eq!(angles.model, long.model);
    assert_eq!(
        angles.init_from.as_deref(),
        Some("runs/default-delta/model.safetensors")
    );
    assert_eq!(angles.prior.momentum.p_angle_both, 0.5);
    assert_eq!(angles.prior.momentum.dt_max, Some(0.05));
    // Everything else in the prior is the paper's.
    let mut rest = angles.prior.clone();
    rest.momentum.p_angle_both = 0.0;
    rest.momentum.dt_max = None;
    assert_eq!(rest, PriorConfig::default());
}

#[test]
fn the_small_model_trains_short_and_long_contexts_for_the_baseline() {
    let small = TrainConfig::from_toml(&read("small.toml")).unwrap();
    assert_eq!(small.model.baseline, "auto");
    assert_eq!(small.min_context_rows, Some(20));
    let positions: Vec<usize> = (0..2000).map(|s| small.eval_pos(s)).collect();
    assert!(positions.iter().all(|&p| (20..1000).contains(&p)));
    // Log-uniform over 20..1000: about 41 % below 100 rows and 18 % above 500, where the
    // paper's positions are never below 500.
    let below_100 = positions.iter().filter(|&&p| p < 100).count();
    let above_500 = positions.iter().filter(|&&p| p >= 500).count();
    assert!(
        (700..950).contains(&below_100),
        "{below_100} of 2000 below 100"
    );
    assert!(
        (250..480).contains(&above_500),
        "{above_500} of 2000 from 500"
    );
    let paper = TrainConfig::from_toml(&read("paper.toml")).unwrap();
    assert!((0..200).all(|s| paper.eval_pos(s) >= 500));
    let bad = read("small.toml").replace("min_context_rows = 20", "min_context_rows = 1000");
    let err = TrainConfig::from_toml(&bad).unwrap_err().to_string();
    assert!(err.contains("min_context_rows"), "{err}");
}

/// The distilled small-model candidates start from the shipped small model and learn
/// from the shipped default, which is a teacher their configuration accepts.
#[test]
fn the_distilled_candidates_teacher_is_the_default_and_fits_them() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    for (name, weight) in [
        ("small-e96-l3-distilled.toml", 1.0),
        ("small-e96-l3-distilled-half.toml", 0.5),
    ] {
        let cfg = TrainConfig::from_toml(&read(name)).unwrap();
        let spec = cfg.distill.clone().unwrap();
        assert_eq!(spec.teacher, "models/default/model.safetensors");
        assert_eq!(spec.weight, weight);
        assert_eq!(
            cfg.init_from.as_deref(),
            Some("models/small/model.safetensors")
        );
        let spec = oswm_train::train::DistillSpec {
            teacher: format!("{root}/{}", spec.teacher),
            ..spec
        };
        oswm_train::train::Teacher::load(&spec, &cfg).unwrap();
    }
}
