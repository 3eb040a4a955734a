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
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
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
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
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
}

/// The `constant` schedule: warm-up, the peak held, a cosine decay over the last steps.
#[test]
fn the_constant_schedule_holds_the_peak_until_its_final_decay() {
    let text = CONFIG.replace(
        "steps = 6\n",
        "steps = 100\nschedule = \"constant\"\nwarmup_steps = 10\ndecay_steps = 20\nlr = 1e-3\n",
    );
    let c = TrainConfig::from_toml(&text).unwrap();
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12;
    assert!(close(c.learning_rate(0), 0.0));
    assert!(close(c.learning_rate(5), 5e-4));
    for s in [10, 40, 79] {
        assert!(close(c.learning_rate(s), 1e-3), "step {s}");
    }
    assert!(close(c.learning_rate(80), 1e-3));
    assert!(close(c.learning_rate(90), 5e-4));
    assert!(c.learning_rate(99) > 0.0 && c.learning_rate(99) < 1e-5);
    // The config round-trips through its TOML.
    assert_eq!(TrainConfig::from_toml(&c.to_toml()).unwrap(), c);
    // Raising `steps` continues a run that has not reached its decay, not one that has.
    let mut longer = c.clone();
    longer.steps = 300;
    // (the update at step 80, 0-based, is the decay's first and still at the peak).
    assert!(longer.continues(&c, 81));
    assert!(!longer.continues(&c, 82));
    // Its fields are checked.
    for bad in [
        text.replace("decay_steps = 20", "decay_steps = 95"),
        text.replace("steps = 100\n", "steps = 100\nrestarts = [50]\n"),
        CONFIG.replace("steps = 6\n", "steps = 6\nwarmup_steps = 2\n"),
        text.replace("\"constant\"", "\"linear\""),
    ] {
        assert!(TrainConfig::from_toml(&bad).is_err(), "{bad}");
    }
}

/// A kill after the checkpoint but before the export leaves an older model beside it;
/// `--resume` writes the model and the curves again from the checkpoint.
#[test]
fn resume_rewrites_a_stale_export_from_the_checkpoint() {
    let cfg = TrainConfig::from_toml(CONFIG).unwrap();
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    run(cfg.clone(), &dir, false, Some(3)).unwrap();
    let old_model = std::fs::read(dir.join("model.safetensors")).unwrap();
    let old_csv = std::fs::read(dir.join("loss.csv")).unwrap();
    run(cfg.clone(), &dir, true, None).unwrap();
    let model = std::fs::read(dir.join("model.safetensors")).unwrap();
    // The process "died" after writing step 6's checkpoint: the export is step 3's.
    std::fs::write(dir.join("model.safetensors"), &old_model).unwrap();
    std::fs::write(dir.join("loss.csv"), &old_csv).unwrap();
    let t = run(cfg, &dir, true, None).unwrap();
    assert_eq!(t.step, 6);
    assert!(std::fs::read(dir.join("model.safetensors")).unwrap() == model);
    let csv = std::fs::read_to_string(dir.join("loss.csv")).unwrap();
    assert_eq!(csv.lines().count(), 7, "header and six steps");
}

/// Every optimiser value and every size is checked, with the key named, before anything
/// is allocated (a config of `batch_size = 1e12` used to abort the process).
#[test]
fn out_of_range_config_values_are_refused_by_name() {
    for (edit, key) in [
        ("lr = nan", "lr"),
        ("lr = -1e-4", "lr"),
        ("beta1 = 2.0", "beta1"),
        ("beta2 = 1.0", "beta2"),
        ("eps = 0.0", "eps"),
        ("clip_norm = -1.0", "clip_norm"),
        ("warmup_fraction = -0.25", "warmup_fraction"),
        ("weight_decay = inf", "weight_decay"),
    ] {
        let text = CONFIG.replace("seed = 4\n", &format!("seed = 4\n{edit}\n"));
        let err = TrainConfig::from_toml(&text).unwrap_err().to_string();
        assert!(err.contains(key), "{edit}: {err}");
    }
    for (from, to, key) in [
        ("batch_size = 3", "batch_size = 1000000000000", "batch_size"),
        (
            "val_batch_size = 2",
            "val_batch_size = 1000000000000",
            "val_batch_size",
        ),
        ("seq_len = 41", "seq_len = 1000000000000", "seq_len"),
        (
            "episode_length = 11",
            "episode_length = 11\nnn_width = 1000000000000",
            "nn_width",
        ),
        (
            "episode_length = 11",
            "episode_length = 11\ndiscrete_actions = [2, 1000000000000]",
            "discrete_actions",
        ),
        ("emsize = 16", "emsize = 1000000000000", "65536"),
        ("seq_len = 41", "seq_len = 90000", "GiB"),
    ] {
        let text = CONFIG.replace(from, to);
        assert_ne!(text, CONFIG);
        let err = TrainConfig::from_toml(&text).unwrap_err().to_string();
        assert!(err.contains(key), "{to}: {err}");
    }
}

/// A step whose loss is not finite is an error and changes nothing.
#[test]
fn a_non_finite_loss_stops_training_without_applying_the_step() {
    let cfg = TrainConfig::from_toml(CONFIG).unwrap();
    let mut t = oswm_train::train::Trainer::new(cfg).unwrap();
    let mut g = oswm_train::train::Gradients::default();
    t.train_step(&mut g).unwrap();
    t.params[0] = f32::NAN;
    let (params, adam, step) = (t.params.clone(), t.adam.clone(), t.step);
    let err = t.train_step(&mut g).unwrap_err();
    assert!(matches!(
        err,
        oswm_train::error::TrainError::NonFiniteLoss { step: 1 }
    ));
    assert!(t.params.iter().skip(1).eq(params.iter().skip(1)));
    assert_eq!((t.adam.m.clone(), t.step), (adam.m, step));
    assert_eq!(t.history.len(), 1);
}

/// A checkpoint whose fields disagree (Adam's step count, the history, the step) is
/// refused, not resumed into a run that silently differs.
#[test]
fn a_checkpoint_whose_fields_disagree_is_refused() {
    let cfg = TrainConfig::from_toml(CONFIG).unwrap();
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    let t = run(cfg.clone(), &dir, false, Some(3)).unwrap();
    let bytes = t.checkpoint_bytes();
    oswm_train::train::Trainer::from_checkpoint(cfg.clone(), &bytes).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let (_, md) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let meta: Vec<(String, String)> = md.metadata().clone().unwrap().into_iter().collect();
    let tensors: Vec<_> = ["params", "adam_m", "adam_v", "history"]
        .iter()
        .map(|n| {
            let v = st.tensor(n).unwrap();
            (
                n.to_string(),
                v.dtype(),
                v.shape().to_vec(),
                v.data().to_vec(),
            )
        })
        .collect();
    let with = |key: &str, value: &str| {
        let m: Vec<(String, String)> = meta
            .iter()
            .map(|(k, v)| {
                (
                    k.clone(),
                    if k == key {
                        value.to_string()
                    } else {
                        v.clone()
                    },
                )
            })
            .collect();
        oswm_files::safetensors_bytes(&tensors, &m)
    };
    assert!(oswm_train::train::Trainer::from_checkpoint(cfg.clone(), &with("zzz", "0")).is_ok());
    for (key, value) in [("adam_t", "2"), ("step", "2")] {
        let r = oswm_train::train::Trainer::from_checkpoint(cfg.clone(), &with(key, value));
        assert!(
            matches!(r, Err(oswm_train::error::TrainError::Checkpoint(_))),
            "{key} = {value} accepted"
        );
    }
    // Garbage in its configuration: one line that names the checkpoint file.
    std::fs::write(
        dir.join("checkpoint.safetensors"),
        with("config", "steps = ["),
    )
    .unwrap();
    let err = match run(cfg, &dir, true, None) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("a checkpoint with garbage for a configuration resumed"),
    };
    assert!(
        err.contains("checkpoint.safetensors: line 1, column"),
        "{err}"
    );
    assert!(!err.contains('\n'), "{err}");
}

#[test]
fn a_toml_error_is_one_line_with_its_line_and_column() {
    let text = CONFIG.replace("steps = 6", "steps = \"six\"");
    let err = TrainConfig::from_toml(&text).unwrap_err().to_string();
    assert!(err.starts_with("line 3, column 9: invalid type"), "{err}");
    assert!(!err.contains('\n'), "{err}");
}

#[test]
fn a_second_trainer_on_a_run_directory_is_refused_with_the_holders_pid() {
    use oswm_train::error::TrainError;
    let cfg = TrainConfig::from_toml(CONFIG).unwrap();
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    run(cfg.clone(), &dir, false, Some(1)).unwrap();
    // A live trainer: the lock held, its pid in the file, a write of its in flight.
    let holder = std::fs::OpenOptions::new()
        .write(true)
        .open(dir.join("train.lock"))
        .unwrap();
    holder.try_lock().unwrap();
    holder.set_len(0).unwrap();
    std::io::Write::write_all(&mut &holder, b"4242\n").unwrap();
    let in_flight = dir.join(".checkpoint.safetensors.tmp4242");
    std::fs::write(&in_flight, b"half").unwrap();
    match run(cfg.clone(), &dir, true, None) {
        Err(
            e @ TrainError::RunLocked {
                pid: Some(4242), ..
            },
        ) => {
            assert!(e.to_string().contains("process 4242"), "{e}")
        }
        other => panic!("expected RunLocked, got {:?}", other.map(|t| t.step)),
    }
    assert!(
        in_flight.exists(),
        "the refused trainer removed the holder's file"
    );
    // A new run in a directory whose lock is held (the holder not yet at its first
    // checkpoint) is refused the same way.
    let fresh = dir.join("fresh");
    std::fs::create_dir_all(&fresh).unwrap();
    let early = std::fs::File::create(fresh.join("train.lock")).unwrap();
    early.try_lock().unwrap();
    assert!(matches!(
        run(cfg.clone(), &fresh, false, None),
        Err(TrainError::RunLocked { pid: None, .. })
    ));
    // The holder ends (or dies): the lock goes with it and the run resumes.
    drop((holder, early));
    assert_eq!(run(cfg, &dir, true, None).unwrap().step, 6);
    assert!(
        !in_flight.exists(),
        "a stale temporary file stays after the holder ended"
    );
}

#[test]
fn a_warm_start_begins_from_the_other_runs_parameters_under_its_own_prior() {
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    let first = run(
        TrainConfig::from_toml(CONFIG).unwrap(),
        &dir.join("a"),
        false,
        None,
    )
    .unwrap();
    let from = dir.join("a/checkpoint.safetensors");
    let warm_toml = format!(
        "init_from = {:?}\n{}\n[prior.momentum]\np_angle_both = 0.5\ndt_max = 0.05\n",
        from.to_str().unwrap(),
        CONFIG
    );
    let warm = TrainConfig::from_toml(&warm_toml).unwrap();
    // Before any step, the parameters are the other run's last ones, the optimiser fresh.
    let start = oswm_train::train::Trainer::new(warm.clone()).unwrap();
    assert_eq!(start.params, first.params);
    assert_eq!(start.step, 0);
    assert!(start.adam.m.iter().all(|m| *m == 0.0));
    // The run's exported model file (f32) starts it from the same parameters.
    let mut from_model = warm.clone();
    let model_file = dir.join("a/model.safetensors");
    from_model.init_from = Some(model_file.to_str().unwrap().into());
    let start_model = oswm_train::train::Trainer::new(from_model.clone()).unwrap();
    assert_eq!(start_model.params, first.params);
    // A run for another baseline starts from them too: the fit changes the targets, not
    // the network (a run's export names its baseline, so without this the exported
    // model of an `auto` run could not seed a `linear` one).
    for baseline in ["linear", "auto"] {
        let mut other_fit = from_model.clone();
        other_fit.model.baseline = baseline.into();
        let t = oswm_train::train::Trainer::new(other_fit).unwrap();
        assert_eq!(t.params, first.params, "{baseline}");
        assert_eq!(t.net.config.baseline.name(), baseline);
    }
    from_model.model.nhid += 8;
    let e = oswm_train::train::Trainer::new(from_model)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("model.safetensors") && e.contains("model"),
        "{e}"
    );
    // A run of it trains from there and resumes like any other.
    let mut two = warm.clone();
    two.steps = 4;
    let straight = run(two.clone(), &dir.join("b"), false, None).unwrap();
    run(two.clone(), &dir.join("c"), false, Some(2)).unwrap();
    std::fs::remove_file(&from).unwrap(); // resuming does not read it again
    let resumed = run(two, &dir.join("c"), true, None).unwrap();
    assert_eq!(straight.params, resumed.params);
    assert_ne!(straight.params, first.params);
    // Another model is refused, naming the file; so is a missing file.
    let mut other = warm.clone();
    other.model.nhid += 8;
    std::fs::copy(dir.join("b/checkpoint.safetensors"), &from).unwrap();
    let e = oswm_train::train::Trainer::new(other)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("checkpoint.safetensors") && e.contains("model"),
        "{e}"
    );
    let mut missing = warm;
    missing.init_from = Some(dir.join("none.safetensors").to_str().unwrap().into());
    let e = oswm_train::train::Trainer::new(missing)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("none.safetensors"), "{e}");
}

/// A distilled run (its teacher another run's export) resumes bit for bit too, and its
/// steps differ from the same run without the teacher.
#[test]
fn a_distilled_run_resumes_bit_for_bit_and_differs_from_a_plain_one() {
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    let mut teacher_cfg = TrainConfig::from_toml(CONFIG).unwrap();
    teacher_cfg.seed = 9;
    teacher_cfg.steps = 2;
    run(teacher_cfg, &dir.join("teacher"), false, None).unwrap();
    let teacher = dir.join("teacher/model.safetensors");
    let text = format!(
        "{CONFIG}\n[distill]\nteacher = {:?}\nweight = 0.75\n",
        teacher.to_str().unwrap()
    );
    let cfg = TrainConfig::from_toml(&text).unwrap();
    let straight = run(cfg.clone(), &dir.join("a"), false, None).unwrap();
    run(cfg.clone(), &dir.join("b"), false, Some(3)).unwrap();
    let resumed = run(cfg, &dir.join("b"), true, None).unwrap();
    assert_eq!(straight.params, resumed.params);
    assert_eq!(straight.history, resumed.history);
    let plain = run(
        TrainConfig::from_toml(CONFIG).unwrap(),
        &dir.join("c"),
        false,
        None,
    )
    .unwrap();
    assert_ne!(plain.history[0].train_loss, straight.history[0].train_loss);
    assert_ne!(plain.params, straight.params);
    // A teacher file that is not there stops the run before its first step.
    let missing = format!("{CONFIG}\n[distill]\nteacher = \"/nonexistent.safetensors\"\n");
    let cfg = TrainConfig::from_toml(&missing).unwrap();
    assert!(matches!(
        run(cfg, &dir.join("d"), false, None),
        Err(oswm_train::error::TrainError::Io { .. })
    ));
    // The weight is checked with the rest of the configuration.
    let heavy = format!("{CONFIG}\n[distill]\nteacher = \"t\"\nweight = 2.0\n");
    let err = TrainConfig::from_toml(&heavy).unwrap_err().to_string();
    assert!(err.contains("distill.weight"), "{err}");
}
