//! Bad input to the command line: a one-line message naming the file, line and column,
//! exit status 1, and no output file.

use std::path::{Path, PathBuf};
use std::process::Command;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

fn predict(context: &str, queries: &str) -> (i32, String, bool) {
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    let (c, q, out) = (dir.join("ctx.csv"), dir.join("q.csv"), dir.join("out.csv"));
    std::fs::write(&c, context).unwrap();
    std::fs::write(&q, queries).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_oswm"))
        .args(["predict", "--model"])
        .arg(fixture("tiny.safetensors"))
        .arg("--context")
        .arg(&c)
        .arg("--queries")
        .arg(&q)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let exists = out.exists();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stderr).into_owned(),
        exists,
    )
}

const GOOD_CTX: &str = "s0,a0,ns0,r\n0,1,1,0\n1,1,2,0\n2,-1,1,1\n";
const GOOD_Q: &str = "s0,a0\n0.5,1\n";

#[test]
fn good_input_works() {
    let (code, err, out) = predict(GOOD_CTX, GOOD_Q);
    assert_eq!(code, 0, "{err}");
    assert!(out);
}

#[test]
fn a_non_number_names_line_and_column() {
    let (code, err, out) = predict("s0,a0,ns0,r\n0,1,1,0\n1,x,2,0\n", GOOD_Q);
    assert_eq!(code, 1);
    assert!(err.contains("ctx.csv:3:2"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(!out);
}

#[test]
fn a_short_row_names_its_line() {
    let (code, err, _) = predict(GOOD_CTX, "s0,a0\n0.5\n");
    assert_eq!(code, 1);
    assert!(err.contains("q.csv:2:"), "{err}");
}

#[test]
fn a_bad_header_names_its_column() {
    let (code, err, _) = predict("s0,a0,ns1,r\n0,1,1,0\n1,1,2,0\n", GOOD_Q);
    assert_eq!(code, 1);
    assert!(err.contains("ctx.csv:1:3"), "{err}");
    let (code, err, _) = predict(GOOD_CTX, "s0,a1\n0.5,1\n");
    assert_eq!(code, 1);
    assert!(err.contains("q.csv:1:2"), "{err}");
}

#[test]
fn too_small_a_context_and_a_missing_model_are_errors() {
    let (code, err, _) = predict("s0,a0,ns0,r\n0,1,1,0\n", GOOD_Q);
    assert_eq!(code, 1);
    assert!(err.contains("at least 2"), "{err}");
    let o = Command::new(env!("CARGO_BIN_EXE_oswm"))
        .args(["inspect", "/nonexistent.safetensors"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).starts_with("oswm: /nonexistent.safetensors"));
}

#[test]
fn inspect_prints_config_and_parameter_count() {
    let o = Command::new(env!("CARGO_BIN_EXE_oswm"))
        .arg("inspect")
        .arg(fixture("tiny.safetensors"))
        .output()
        .unwrap();
    assert!(o.status.success());
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("E=16 heads=2 layers=2 ffn=24"), "{s}");
    let m =
        oswm_infer::Model::from_safetensors(&std::fs::read(fixture("tiny.safetensors")).unwrap())
            .unwrap();
    assert!(
        s.contains(&format!(
            "parameters          {}",
            m.config.parameter_count()
        )),
        "{s}"
    );
    assert!(s.contains("format version      2"), "{s}");
    assert!(
        s.contains("memory budget: context of 1000 transitions, query batch 1"),
        "{s}"
    );
    let v1 = Command::new(env!("CARGO_BIN_EXE_oswm"))
        .args(["inspect", "--context", "64", "--batch", "8"])
        .arg(fixture("tiny-v1.safetensors"))
        .output()
        .unwrap();
    let s = String::from_utf8_lossy(&v1.stdout);
    assert!(
        s.contains("format version      1 (this engine writes 2, and 3 for int8 weights)"),
        "{s}"
    );
    assert!(
        s.contains("memory budget: context of 64 transitions, query batch 8"),
        "{s}"
    );
    let bad = Command::new(env!("CARGO_BIN_EXE_oswm"))
        .args(["inspect", "--context", "1"])
        .arg(fixture("tiny.safetensors"))
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(1));
}

#[test]
fn bench_prints_every_figure_and_ratio() {
    let o = Command::new(env!("CARGO_BIN_EXE_oswm"))
        .args(["bench", "--no-paper", "--encode-sizes", "50,400", "--model"])
        .arg(fixture("tiny.safetensors"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = String::from_utf8_lossy(&o.stdout);
    for want in [
        "matmul peak",
        "context encoding",
        "batch 1",
        "batch 64",
        "batch 256",
        "% of the matmul peak measured beside it",
        "naive step",
        "faster",
        "step / stream",
        "vector kernels vs portable",
        "snapshot load",
        "context encoding against context size",
        "     50 transitions",
        "    400 transitions",
        "batch-1 step none",
        "the baseline alone a query",
    ] {
        assert!(s.contains(want), "missing `{want}` in\n{s}");
    }
    // The encoding's peak heap grows linearly with the context: per transition about
    // the same at both sizes (the counting allocator is installed in the binary).
    let per: Vec<f64> = s
        .lines()
        .filter(|l| l.contains("bytes a transition"))
        .map(|l| l.split_whitespace().rev().nth(3).unwrap().parse().unwrap())
        .collect();
    assert_eq!(per.len(), 2, "{s}");
    assert!(
        per[0] > 0.0 && (per[1] / per[0] - 1.0).abs() < 0.5,
        "{per:?}"
    );
}

#[test]
fn bench_skips_the_encoding_sizes_when_given_none() {
    // `--encode-sizes` with no value: the stepping figures, no encoding-size lines.
    let o = Command::new(env!("CARGO_BIN_EXE_oswm"))
        .args(["bench", "--no-paper", "--encode-sizes", "--model"])
        .arg(fixture("tiny.safetensors"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("batch-64 rate"), "{s}");
    assert!(!s.contains("context encoding against context size"), "{s}");
}

#[test]
fn finetune_writes_a_loadable_model_and_refuses_bad_flags_cleanly() {
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    let out = dir.join("tuned.safetensors");
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_oswm"))
            .args(["finetune", "--model"])
            .arg(fixture("tiny.safetensors"))
            .arg("--context")
            .arg(fixture("context.csv"))
            .arg("--out")
            .arg(&out)
            .args(extra)
            .output()
            .unwrap()
    };
    for bad in [
        &["--lr", "nan"][..],
        &["--l2=-1"],
        &["--trainable", "encoders"],
        &["--seconds=-2"],
    ] {
        let o = run(bad);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{bad:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{bad:?}: {err}");
        assert!(!out.exists(), "{bad:?} wrote a file");
    }
    let o = run(&["--steps", "3"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bytes = std::fs::read(&out).unwrap();
    let model = oswm_infer::Model::from_safetensors(&bytes).unwrap();
    let plain =
        oswm_infer::Model::from_safetensors(&std::fs::read(fixture("tiny.safetensors")).unwrap())
            .unwrap();
    assert_eq!(model.config, plain.config);
    let (_, md) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let meta = md.metadata().clone().unwrap();
    assert_eq!(meta["oswm.finetune_transitions"], "64");
    assert_eq!(meta["oswm.finetune_steps"], "3");
}

/// stdout to a full disk is a one-line error with status 1; to a closed pipe, a quiet
/// exit with the shell's SIGPIPE status. Neither panics.
#[test]
fn a_full_disk_or_a_closed_pipe_on_stdout_does_not_panic() {
    let predict = || {
        let mut c = Command::new(env!("CARGO_BIN_EXE_oswm"));
        c.args(["predict", "--model"])
            .arg(fixture("tiny.safetensors"))
            .arg("--context")
            .arg(fixture("context.csv"))
            .arg("--queries")
            .arg(fixture("queries.csv"));
        c
    };
    if let Ok(full) = std::fs::File::create("/dev/full") {
        let o = predict().stdout(full).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.contains("standard output"), "{err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let o = predict().stdout(writer).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(141), "{err}");
    assert!(err.is_empty(), "{err}");
}

/// Line numbers count blank lines; a byte-order mark is accepted; a huge bad cell is
/// echoed cut short; errors about the context's size name the header or the last line.
#[test]
fn csv_errors_name_the_real_line_and_stay_short() {
    let (code, err, out) = predict("s0,a0,ns0,r\n\n0,1,1,0\n\n1,x,2,0\n", GOOD_Q);
    assert_eq!(code, 1);
    assert!(err.contains("ctx.csv:5:2"), "{err}");
    assert!(!out);
    let (code, err, out) = predict(&format!("\u{feff}{GOOD_CTX}"), GOOD_Q);
    assert_eq!(code, 0, "a BOM is refused: {err}");
    assert!(out);
    let huge = "9".repeat(100_000) + "x";
    let (code, err, _) = predict(&format!("s0,a0,ns0,r\n0,1,1,0\n1,{huge},2,0\n"), GOOD_Q);
    assert_eq!(code, 1);
    assert!(
        err.len() < 300,
        "the cell was echoed in full ({} bytes)",
        err.len()
    );
    assert!(err.contains("ctx.csv:3:2"), "{err}");
    // More state columns than the model has slots: the header is at fault.
    let wide: Vec<String> = (0..12).map(|i| format!("s{i}")).collect();
    let ns: Vec<String> = (0..12).map(|i| format!("ns{i}")).collect();
    let row = vec!["0"; 26].join(",");
    let row2 = vec!["1"; 26].join(",");
    let ctx = format!("{},a0,{},r\n{row}\n{row2}\n", wide.join(","), ns.join(","));
    let (code, err, _) = predict(&ctx, GOOD_Q);
    assert_eq!(code, 1);
    assert!(err.contains("ctx.csv:1:1"), "{err}");
    // One row: too few, named where the next row should be.
    let (code, err, _) = predict("s0,a0,ns0,r\n0,1,1,0\n", GOOD_Q);
    assert_eq!(code, 1);
    assert!(err.contains("ctx.csv:3:1"), "{err}");
}

#[test]
fn non_utf8_input_and_zero_discrete_actions_are_named() {
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    let c = dir.join("ctx.csv");
    std::fs::write(&c, b"s0,a0,ns0,r\n0,1,1,0\n1,\xff1,2,0\n").unwrap();
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_oswm"))
            .args(["predict", "--model"])
            .arg(fixture("tiny.safetensors"))
            .arg("--context")
            .arg(&c)
            .arg("--queries")
            .arg(fixture("queries.csv"))
            .args(extra)
            .output()
            .unwrap()
    };
    let o = run(&[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1));
    assert!(err.contains("ctx.csv:3:3: not UTF-8"), "{err}");
    std::fs::write(&c, GOOD_CTX).unwrap();
    let o = run(&["--discrete", "0"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        err.contains("at least 1") && !err.contains("18446744073709551615"),
        "{err}"
    );
}

#[test]
fn ppo_sizes_beyond_the_machine_are_refused_before_allocating() {
    for (flag, value) in [("--steps", "1000000000000"), ("--n-steps", "10000000000")] {
        let o = Command::new(env!("CARGO_BIN_EXE_oswm"))
            .args(["solve", "CartPole-v0", flag, value])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{flag}: {err}");
        assert!(err.contains("exceeds its limit"), "{err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }
}

/// Runs `oswm` with `args` and the tiny fixture model; it must fail with exit status 1
/// and one line on stderr that contains `says`.
fn assert_one_line_error(args: &[&str], says: &str) {
    let o = Command::new(env!("CARGO_BIN_EXE_oswm"))
        .args(args)
        .arg("--model")
        .arg(fixture("tiny.safetensors"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
    assert!(err.contains(says), "{args:?}: {err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}

#[test]
fn bad_uncertainty_options_are_one_line_errors() {
    for (args, says) in [
        (&["--penalty=-1"][..], "--penalty must be 0 or more"),
        (&["--max-spread", "0"][..], "--max-spread must be positive"),
        (&["--members", "1"][..], "--members must lie in 2..=64"),
        (
            &["--range-margin=-1"][..],
            "--range-margin must be 0 or more",
        ),
        (
            &["--halt-penalty", "1"][..],
            "--halt-penalty needs --max-spread",
        ),
        (
            &["--max-spread", "0.2", "--halt-penalty=-2"][..],
            "--halt-penalty must be 0 or more",
        ),
    ] {
        assert_one_line_error(&[&["solve", "CartPole-v0"][..], args].concat(), says);
    }
}

#[test]
fn bad_planner_options_are_one_line_errors() {
    for (args, says) in [
        (
            &["--keep-elites", "1"][..],
            "keep_elites, momentum and noise_correlation must lie in [0, 1)",
        ),
        (
            &["--noise-correlation=-0.5"][..],
            "keep_elites, momentum and noise_correlation must lie in [0, 1)",
        ),
        (
            &["--correction", "1.5"][..],
            "the correction gain must lie in [0, 1]",
        ),
        (
            &["--world-model", "true", "--finetune"][..],
            "--world-model true takes no --finetune flags",
        ),
        (
            &["--world-model", "exact"][..],
            "invalid value 'exact' for '--world-model",
        ),
    ] {
        let plan = ["plan", "CartPole-v0", "--episodes", "1"];
        assert_one_line_error(&[&plan[..], args].concat(), says);
    }
    assert_one_line_error(
        &["solve", "CartPole-v0", "--world-model", "true"],
        "--world-model true is for `oswm plan`",
    );
    // OSWM's model file is read for OSWM only, and a missing one is named.
    let missing = "no/such/model.safetensors";
    let plan = |world_model: &str| {
        Command::new(env!("CARGO_BIN_EXE_oswm"))
            .args(["plan", "CartPole-v0", "--episodes", "1", "--horizon", "2"])
            .args(["--population", "8", "--iterations", "1", "--model", missing])
            .args(["--world-model", world_model])
            .output()
            .unwrap()
    };
    let true_dynamics = plan("true");
    let err = String::from_utf8_lossy(&true_dynamics.stderr);
    assert!(true_dynamics.status.success(), "{err}");
    assert!(String::from_utf8_lossy(&true_dynamics.stdout).contains("return"));
    let oswm = plan("oswm");
    let err = String::from_utf8_lossy(&oswm.stderr);
    assert_eq!(oswm.status.code(), Some(1), "{err}");
    assert!(err.contains(missing), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}
