//! `oswm prior sample`, `oswm prior histograms` and `oswm train` from the command line.

#[path = "support/cli.rs"]
mod cli;
use cli::oswm;

#[test]
fn prior_sample_writes_a_batch_and_is_deterministic() {
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    let (a, b, c) = (
        dir.join("a.safetensors"),
        dir.join("b.safetensors"),
        dir.join("c.safetensors"),
    );
    for (p, seed) in [(&a, "5"), (&b, "5"), (&c, "6")] {
        let o = oswm(&[
            "prior",
            "sample",
            "--seed",
            seed,
            "--batch",
            "2",
            "--out",
            p.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let (ba, bb, bc) = (
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        std::fs::read(&c).unwrap(),
    );
    assert!(ba == bb, "same seed, same bytes");
    assert!(ba != bc, "another seed, another batch");
    let st = safetensors::SafeTensors::deserialize(&ba).unwrap();
    assert_eq!(st.tensor("x").unwrap().shape(), &[2, 1001, 14]);
    assert_eq!(st.tensor("y").unwrap().shape(), &[2, 1001, 14]);
    let o = oswm(&[
        "prior",
        "histograms",
        "--datasets",
        "2",
        "--out",
        dir.join("h").to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let pngs = std::fs::read_dir(dir.join("h")).unwrap().count();
    assert!(pngs >= 2 * 4, "{pngs} histograms");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "state_dims_min = 0\n").unwrap();
    let o = oswm(&[
        "prior",
        "sample",
        "--config",
        bad.to_str().unwrap(),
        "--out",
        dir.join("x").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("bad.toml"));
}

#[test]
fn train_runs_resumes_and_exports_a_loadable_model() {
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    let cfg = dir.join("c.toml");
    std::fs::write(
        &cfg,
        r#"seed = 1
steps = 4
batch_size = 2
eval_every = 2
val_batch_size = 2
checkpoint_every = 2
[model]
emsize = 16
nhead = 2
nlayers = 1
nhid = 16
encoder = { width = 8, depth = 1, activation = "gelu", bias = true, residual = true }
decoder = { width = 8, depth = 1, activation = "sigmoid", bias = false, residual = true }
[prior]
seq_len = 31
"#,
    )
    .unwrap();
    let run = dir.join("run");
    let (c, r) = (cfg.to_str().unwrap(), run.to_str().unwrap());
    let o = oswm(&[
        "train",
        "--config",
        c,
        "--out",
        r,
        "--max-steps",
        "1",
        "--matmul",
        "fp8",
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("invalid value 'fp8' for '--matmul") && err.lines().count() == 1,
        "{err}"
    );
    assert!(!run.exists(), "a refused run writes nothing");
    let o = oswm(&[
        "train",
        "--config",
        c,
        "--out",
        r,
        "--max-steps",
        "2",
        "--matmul",
        "f32",
    ]);
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("matmul f32 (gemm)"));
    let o = oswm(&["train", "--config", c, "--out", r]);
    assert_eq!(o.status.code(), Some(1), "refuses to overwrite a run");
    // The second piece runs on whatever path `auto` picks here: a run may change it.
    let o = oswm(&["train", "--config", c, "--out", r, "--resume"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let auto = oswm_train::train::Precision::Auto.path().unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains(&format!("matmul {}", auto.describe())));
    assert!(String::from_utf8_lossy(&o.stdout).contains("step 4 of 4"));
    for f in [
        "checkpoint.safetensors",
        "model.safetensors",
        "loss.csv",
        "loss.png",
        "config.toml",
    ] {
        assert!(run.join(f).exists(), "{f}");
    }
    let csv = std::fs::read_to_string(run.join("loss.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5, "{csv}");
    let model =
        oswm_infer::Model::from_safetensors(&std::fs::read(run.join("model.safetensors")).unwrap())
            .unwrap();
    assert_eq!(model.config.emsize, 16);
    // A warm start from that run's checkpoint says so; one from a missing file is a
    // one-line error naming it, and writes nothing.
    let text = std::fs::read_to_string(&cfg).unwrap();
    for (name, from, ok) in [
        ("warm", run.join("checkpoint.safetensors"), true),
        ("cold", dir.join("missing.safetensors"), false),
    ] {
        let warm_cfg = dir.join(format!("{name}.toml"));
        let line = format!("init_from = {:?}\n", from.to_str().unwrap());
        std::fs::write(&warm_cfg, line + &text).unwrap();
        let out = dir.join(name);
        let (wc, wr) = (warm_cfg.to_str().unwrap(), out.to_str().unwrap());
        let o = oswm(&["train", "--config", wc, "--out", wr, "--max-steps", "1"]);
        let err = String::from_utf8_lossy(&o.stderr);
        if ok {
            assert!(o.status.success(), "{err}");
            assert!(err.contains("warm start: parameters from"), "{err}");
        } else {
            assert_eq!(o.status.code(), Some(1));
            assert!(
                err.contains("missing.safetensors") && err.lines().count() == 1,
                "{err}"
            );
            assert!(!out.exists(), "a refused warm start writes nothing");
        }
    }
}
