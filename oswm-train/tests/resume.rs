//! A resumed run continues as if it had never stopped, bit for bit.

use oswm_train::train::{run, TrainConfig};

const CONFIG: &str = r#"
seed = 4
steps = 6
batch_size = 3
eval_every = 2
val_batch_size = 2
checkpoint_every = 3

[model]
emsize = 16
nhead = 2
nlayers = 2
nhid = 24
encoder = { width = 12, depth = 1, activation = "gelu", bias = true, residual = true }
decoder = { width = 8, depth = 1, activation = "sigmoid", bias = false, residual = true }

[prior]
seq_len = 41
episode_length = 11
"#;

#[test]
fn straight_equals_stop_resume_continue() {
    let cfg = TrainConfig::from_toml(CONFIG).unwrap();
    let dir = std::env::temp_dir().join(format!("oswm-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let straight = run(cfg.clone(), &dir.join("a"), false, None).unwrap();
    let first = run(cfg.clone(), &dir.join("b"), false, Some(3)).unwrap();
    assert_eq!(first.step, 3);
    // A fresh run refuses to overwrite a run directory.
    assert!(matches!(
        run(cfg.clone(), &dir.join("b"), false, None),
        Err(oswm_train::error::TrainError::RunExists(_))
    ));
    // Another configuration cannot resume it.
    let mut other = cfg.clone();
    other.seed += 1;
    assert!(matches!(
        run(other, &dir.join("b"), true, None),
        Err(oswm_train::error::TrainError::ConfigMismatch)
    ));
    let resumed = run(cfg, &dir.join("b"), true, None).unwrap();
    assert_eq!(resumed.step, 6);
    assert_eq!(straight.params, resumed.params);
    assert_eq!(straight.adam, resumed.adam);
    assert_eq!(straight.history, resumed.history);
    assert!(straight.history.iter().all(|h| h.train_loss.is_finite()));
    let a = std::fs::read(dir.join("a/model.safetensors")).unwrap();
    let b = std::fs::read(dir.join("b/model.safetensors")).unwrap();
    assert!(a == b, "exported models differ");
    let model = oswm_infer::Model::from_safetensors(&a).unwrap();
    assert_eq!(model.config.parameter_count(), straight.net.n_params);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A finished run, continued with more steps and a restart at its last step, ends where a
/// run planned with that schedule from the start ends; a schedule that would have changed
/// the steps already taken cannot continue it.
#[test]
fn a_finished_run_extends_with_a_warm_restart() {
    let cfg = TrainConfig::from_toml(CONFIG).unwrap();
    let mut longer = cfg.clone();
    longer.steps = 10;
    longer.restarts = vec![6];
    let dir = std::env::temp_dir().join(format!("oswm-extend-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let planned = run(longer.clone(), &dir.join("a"), false, None).unwrap();
    run(cfg.clone(), &dir.join("b"), false, None).unwrap();
    let mut rescheduled = cfg.clone();
    rescheduled.steps = 10;
    assert!(matches!(
        run(rescheduled, &dir.join("b"), true, None),
        Err(oswm_train::error::TrainError::ConfigMismatch)
    ));
    let extended = run(longer.clone(), &dir.join("b"), true, None).unwrap();
    assert_eq!(extended.step, 10);
    assert_eq!(planned.params, extended.params);
    assert_eq!(planned.history, extended.history);
    // The schedule restarts: warm-up from 0 again at step 6.
    assert_eq!(longer.learning_rate(6), 0.0);
    assert!(longer.learning_rate(7) > 0.0);
    assert_eq!(longer.learning_rate(5), cfg.learning_rate(5));
    let a = std::fs::read(dir.join("a/model.safetensors")).unwrap();
    let b = std::fs::read(dir.join("b/model.safetensors")).unwrap();
    assert!(a == b, "exported models differ");
    for bad in [vec![0], vec![10], vec![4, 4]] {
        let mut c = longer.clone();
        c.restarts = bad;
        assert!(TrainConfig::from_toml(&c.to_toml()).is_err());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
