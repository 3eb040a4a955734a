//! The command line's faults of the third adversarial round, each fixed: refused flags
//! are one line and exit 1 before anything is sized, an output that is an input is
//! refused, help and version check their write, a query's error names its own row.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

fn oswm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_oswm"))
        .args(args)
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

/// Exit status 1 and one line on stderr that contains `says`.
fn assert_refused(o: &Output, says: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains(says), "wanted `{says}` in: {err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

#[test]
fn sizes_are_refused_before_they_are_allocated() {
    let m = fixture("tiny.safetensors");
    let m = m.to_str().unwrap();
    for population in ["1000000000", "18446744073709551615"] {
        let o = oswm(&[
            "plan",
            "CartPole-v0",
            "--model",
            m,
            "--population",
            population,
        ]);
        assert_refused(&o, "population in 2..=100000");
    }
    let o = oswm(&[
        "plan",
        "CartPole-v0",
        "--model",
        m,
        "--episodes",
        "1000000000",
    ]);
    assert_refused(&o, "--episodes must lie in 1..=10000");
    let o = oswm(&[
        "experiment",
        "proxy-loss",
        "--model",
        m,
        "--ensemble",
        "1000000000",
    ]);
    assert_refused(&o, "--ensemble must lie in 0..=64");
}

#[test]
fn flags_that_would_do_nothing_or_something_else_are_refused() {
    let m = fixture("tiny.safetensors");
    let m = m.to_str().unwrap();
    // A bad fine-tuning value is an error even without --finetune.
    let o = oswm(&["plan", "CartPole-v0", "--model", m, "--finetune-lr", "nan"]);
    assert_refused(&o, "lr must be positive and finite");
    // An empty environment list is not "all of them" and not "none".
    let o = oswm(&["experiment", "table1", "--model", m, "--envs", ""]);
    assert_refused(&o, "--envs");
    // A growing context needs a size and a context to grow.
    for args in [
        &["plan", "CartPole-v0", "--model", m, "--grow-context", "0"][..],
        &[
            "plan",
            "CartPole-v0",
            "--grow-context",
            "5",
            "--world-model",
            "true",
        ],
    ] {
        assert_refused(
            &oswm(args),
            "--grow-context K needs K >= 1 and --world-model oswm",
        );
    }
    // Fewer PPO steps than one evaluation interval would report a checkpoint never taken.
    let o = oswm(&["solve", "CartPole-v0", "--model", m, "--steps", "1"]);
    assert_refused(&o, "less than --eval-every 100");
}

#[test]
fn help_and_version_say_when_they_cannot_be_written() {
    for args in [&["--help"][..], &["--version"], &["predict", "--help"]] {
        let ok = oswm(args);
        assert!(ok.status.success() && !ok.stdout.is_empty(), "{args:?}");
        let full = std::fs::File::create("/dev/full").unwrap();
        let o = Command::new(env!("CARGO_BIN_EXE_oswm"))
            .args(args)
            .stdout(full)
            .output()
            .unwrap();
        assert_refused(&o, "No space left on device");
    }
}

#[test]
fn an_output_that_is_an_input_is_refused_and_the_input_kept() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("m.safetensors");
    let context = dir.path().join("c.csv");
    let queries = dir.path().join("q.csv");
    std::fs::copy(fixture("tiny.safetensors"), &model).unwrap();
    std::fs::copy(fixture("context.csv"), &context).unwrap();
    std::fs::copy(fixture("queries.csv"), &queries).unwrap();
    // A second name for the model, through a link: still the same file.
    let link = dir.path().join("link.safetensors");
    std::os::unix::fs::symlink(&model, &link).unwrap();
    let before: Vec<Vec<u8>> = [&model, &context, &queries]
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    let (m, c, q, l) = (
        model.to_str().unwrap(),
        context.to_str().unwrap(),
        queries.to_str().unwrap(),
        link.to_str().unwrap(),
    );
    for args in [
        &["encode", "--model", m, "--context", c, "--out", m][..],
        &["encode", "--model", m, "--context", c, "--out", l],
        &["encode", "--model", m, "--context", c, "--out", c],
        &[
            "finetune",
            "--model",
            m,
            "--context",
            c,
            "--out",
            c,
            "--steps",
            "1",
        ],
        &[
            "predict",
            "--model",
            m,
            "--context",
            c,
            "--queries",
            q,
            "--out",
            q,
        ],
        &["quantize", "--in", m, "--out", l],
    ] {
        assert_refused(&oswm(args), "the output is also an input");
    }
    let after: Vec<Vec<u8>> = [&model, &context, &queries]
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    assert_eq!(before, after, "an input changed");
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
}

#[test]
fn a_query_error_names_the_query_row_and_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let queries = dir.path().join("q.csv");
    let good = std::fs::read_to_string(fixture("queries.csv")).unwrap();
    let mut text: String = good.lines().take(5).map(|l| format!("{l}\n")).collect();
    // The fifth query (line 6): values near the f32 limit overflow the prediction.
    text.push_str("1e38,1e38,1e38,1e38\n");
    std::fs::write(&queries, text).unwrap();
    let o = oswm(&[
        "predict",
        "--model",
        fixture("tiny.safetensors").to_str().unwrap(),
        "--context",
        fixture("context.csv").to_str().unwrap(),
        "--queries",
        queries.to_str().unwrap(),
    ]);
    assert_refused(&o, "q.csv:6: prediction of row 4 is NaN or infinite");
}

#[test]
fn a_diverged_fine_tuning_says_so_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tuned.safetensors");
    let o = oswm(&[
        "finetune",
        "--model",
        fixture("tiny.safetensors").to_str().unwrap(),
        "--context",
        fixture("context.csv").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--lr",
        "1e3",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let last = err.trim().lines().last().unwrap_or_default();
    assert!(last.contains("fine-tuning diverged"), "{err}");
    assert!(!err.contains("last good parameters are kept"), "{err}");
    assert!(!out.exists());
}

#[test]
fn a_configuration_or_a_batch_that_cannot_fit_is_refused_with_its_estimate() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("batch.safetensors");
    let o = oswm(&[
        "prior",
        "sample",
        "--batch",
        "1000000000000",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_refused(
        &o,
        "1000000000000 sequences of 1001 transitions would need about",
    );
    assert!(!out.exists());
    // A model whose parameters alone are hundreds of GiB: counted before they exist.
    let config = dir.path().join("huge.toml");
    std::fs::write(
        &config,
        "seed = 0\nsteps = 1\nbatch_size = 1\neval_every = 1\nval_batch_size = 1\n\
         checkpoint_every = 1\n[model]\nemsize = 65536\nnhead = 4\nnlayers = 2\nnhid = 256\n\
         encoder = { width = 64, depth = 1, activation = \"gelu\", bias = true, residual = true }\n\
         decoder = { width = 64, depth = 1, activation = \"sigmoid\", bias = false, residual = true }\n",
    )
    .unwrap();
    let run = dir.path().join("run");
    let o = oswm(&[
        "train",
        "--config",
        config.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
    ]);
    assert_refused(&o, "parameters and Adam state");
    assert!(!run.exists());
}
