//! `--baseline` on the command line: `oswm predict` under each baseline predicts what the
//! engine's library predicts with it, `none` is the model's own (the fixture has no
//! `oswm.baseline`), `oswm inspect` names the target and the baseline, and a bad value is
//! refused before anything runs.

#[path = "support/cli.rs"]
mod cli;

use cli::oswm;
use oswm_infer::{ActionSpace, BaselineMode, Context, Model, Transitions, Workspace};
use oswm_infer::{Predictions, Queries};
use oswm_lab::csv;
use std::path::PathBuf;

fn fixture(name: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
        .display()
        .to_string()
}

fn predict_cli(extra: &[&str]) -> Vec<Vec<f32>> {
    let (model, context, queries) = (
        fixture("tiny.safetensors"),
        fixture("context.csv"),
        fixture("queries.csv"),
    );
    let mut args = vec!["predict"];
    args.extend_from_slice(extra);
    args.extend_from_slice(&[
        "--model",
        &model,
        "--context",
        &context,
        "--queries",
        &queries,
    ]);
    let out = oswm(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect()
}

fn predict_library(mode: BaselineMode) -> Vec<Vec<f32>> {
    let model =
        Model::from_safetensors(&std::fs::read(fixture("tiny.safetensors")).unwrap()).unwrap();
    let c = csv::read(std::path::Path::new(&fixture("context.csv"))).unwrap();
    let mut tr = Transitions::new(3, ActionSpace::Continuous { dims: 1 }).unwrap();
    for (i, r) in c.rows.iter().enumerate() {
        tr.push(&r[0..3], &r[3..4], &r[4..7], r[7], i == 0).unwrap();
    }
    let ctx = Context::encode_with(&model, &tr, mode).unwrap();
    let q = csv::read(std::path::Path::new(&fixture("queries.csv"))).unwrap();
    let mut ws = Workspace::new();
    q.rows
        .iter()
        .map(|r| {
            let (mut ns, mut rew) = (vec![0.0; 3], vec![0.0; 1]);
            ws.predict(
                &model,
                &ctx,
                Queries::new(&r[0..3], &r[3..4]),
                Predictions::new(&mut ns, &mut rew),
            )
            .unwrap();
            ns.push(rew[0]);
            ns
        })
        .collect()
}

#[test]
fn predict_under_each_baseline_is_the_librarys() {
    let none = predict_cli(&[]);
    assert_eq!(predict_cli(&["--baseline", "none"]), none);
    for (flag, mode) in [
        ("none", BaselineMode::None),
        ("linear", BaselineMode::Linear),
        ("quadratic", BaselineMode::Quadratic),
        ("auto", BaselineMode::Auto),
    ] {
        let got = predict_cli(&["--baseline", flag]);
        let want = predict_library(mode);
        for (g, w) in got.iter().flatten().zip(want.iter().flatten()) {
            assert!(
                (g - w).abs() <= 1e-6 * w.abs().max(1.0),
                "{flag}: {g} vs {w}"
            );
        }
        if mode == BaselineMode::Linear {
            assert_ne!(got, none, "--baseline linear changed nothing");
        }
    }
}

#[test]
fn inspect_names_the_target_and_the_baseline() {
    let out = oswm(&["inspect", &fixture("tiny-delta.safetensors")]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.lines()
            .any(|l| l.split_whitespace().collect::<Vec<_>>()
                == ["target", "/", "baseline", "delta", "/", "none"]),
        "{text}"
    );
}

#[test]
fn a_bad_baseline_is_refused_before_anything_runs() {
    let out = oswm(&[
        "predict",
        "--baseline",
        "cubic",
        "--model",
        "missing.safetensors",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("cubic") && err.contains("quadratic"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}
