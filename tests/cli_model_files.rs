//! The commands that read and write model files end to end: `oswm predict` writes what the
//! engine computes, `oswm encode` snapshots predict as the fresh context does, `oswm
//! quantize` writes the int8 fixture's tensors and refuses what is not a model.

use oswm_infer::{ActionSpace, Context, Model, Transitions, WeightDtype, Workspace};
use oswm_infer::{Predictions, Queries};
use oswm_lab::csv;
use std::path::{Path, PathBuf};
use std::process::Command;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

fn load_fixture(name: &str) -> Model {
    Model::from_safetensors(&std::fs::read(fixture(name)).unwrap()).unwrap()
}

fn expected() -> Vec<Vec<f32>> {
    csv::read(&fixture("expected.csv")).unwrap().rows
}

fn max_err(a: &[Vec<f32>], b: &[Vec<f32>]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .flatten()
        .zip(b.iter().flatten())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// Next states and rewards of the fixture queries (rows `s0 s1 s2 a ns0 ns1 ns2 r`).
fn predict(model: &Model) -> Vec<f32> {
    let t = csv::read(&fixture("context.csv")).unwrap();
    let mut tr = Transitions::new(3, ActionSpace::Continuous { dims: 1 }).unwrap();
    for r in &t.rows {
        tr.push(&r[0..3], &r[3..4], &r[4..7], r[7], false).unwrap();
    }
    let ctx = Context::encode(model, &tr).unwrap();
    let rows = csv::read(&fixture("queries.csv")).unwrap().rows;
    let qs: Vec<f32> = rows.iter().flat_map(|r| r[0..3].to_vec()).collect();
    let qa: Vec<f32> = rows.iter().map(|r| r[3]).collect();
    let (mut ns, mut r) = (vec![0.0; qs.len()], vec![0.0; qa.len()]);
    Workspace::new()
        .predict(
            model,
            &ctx,
            Queries::new(&qs, &qa),
            Predictions::new(&mut ns, &mut r),
        )
        .unwrap();
    ns.extend(r);
    ns
}

fn oswm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_oswm"))
}

#[test]
fn predict_command_writes_the_expected_csv() {
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    let out = dir.join("out.csv");
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_oswm"))
        .args(["predict", "--model"])
        .arg(fixture("tiny.safetensors"))
        .arg("--context")
        .arg(fixture("context.csv"))
        .arg("--queries")
        .arg(fixture("queries.csv"))
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success());
    let got = csv::read(&out).unwrap();
    assert_eq!(got.header, vec!["ns0", "ns1", "ns2", "r"]);
    assert!(max_err(&got.rows, &expected()) <= 1e-5);
}

#[test]
fn the_cli_encodes_and_predicts_from_a_snapshot() {
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    let snap = dir.join("c.snapshot");
    let oswm = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_oswm"))
            .args(args)
            .output()
            .unwrap()
    };
    let (m, c, q) = (
        fixture("tiny-f16.safetensors"),
        fixture("context.csv"),
        fixture("queries.csv"),
    );
    let (m, c, q, s) = (
        m.to_str().unwrap(),
        c.to_str().unwrap(),
        q.to_str().unwrap(),
        snap.to_str().unwrap(),
    );
    let o = oswm(&["encode", "--model", m, "--context", c, "--out", s]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let fresh = oswm(&["predict", "--model", m, "--context", c, "--queries", q]);
    let loaded = oswm(&["predict", "--model", m, "--snapshot", s, "--queries", q]);
    assert!(
        loaded.status.success(),
        "{}",
        String::from_utf8_lossy(&loaded.stderr)
    );
    assert_eq!(fresh.stdout, loaded.stdout);
    let other = fixture("tiny.safetensors");
    let o = oswm(&[
        "predict",
        "--model",
        other.to_str().unwrap(),
        "--snapshot",
        s,
        "--queries",
        q,
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("c.snapshot") && err.contains("different model"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1);
}

#[test]
fn the_cli_quantises_and_refuses_what_is_not_a_model() {
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    let out = dir.join("m8.safetensors");
    let st = oswm()
        .args(["quantize", "--in"])
        .arg(fixture("tiny.safetensors"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let written = Model::from_safetensors(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(written.weight_dtype, WeightDtype::Int8);
    // The same tensors as the fixture; the metadata adds where they came from.
    let fx = load_fixture("tiny-int8.safetensors");
    assert_eq!(predict(&written), predict(&fx));
    let bad = dir.join("bad.safetensors");
    std::fs::write(&bad, b"not a model").unwrap();
    let keep = dir.join("keep.safetensors");
    std::fs::write(&keep, b"old").unwrap();
    let st = oswm()
        .args(["quantize", "--in"])
        .arg(&bad)
        .arg("--out")
        .arg(&keep)
        .output()
        .unwrap();
    assert_eq!(st.status.code(), Some(1));
    let err = String::from_utf8_lossy(&st.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("bad.safetensors"), "{err}");
    assert_eq!(
        std::fs::read(&keep).unwrap(),
        b"old",
        "a failed run clobbered --out"
    );
}
