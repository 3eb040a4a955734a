//! The lab's errors are typed: each failure arrives as the variant of its cause, with the
//! library error inside and the file or environment named in its message.

use oswm_lab::model_file::ModelFile;
use oswm_lab::solve::{solve_in_mlp_ensemble, Protocol, SolveOptions};
use oswm_lab::world_model::Strategy;
use oswm_lab::Error;
use std::path::Path;

fn fixture(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures")
        .join(name)
}

/// A run on `env` of `steps` PPO steps, evaluated every `eval_every`, on 100 transitions.
fn options(env: &str, steps: usize, eval_every: usize) -> SolveOptions {
    SolveOptions {
        env: env.into(),
        seed: 0,
        protocol: Protocol {
            steps: Some(steps),
            n_steps: 128,
            eval_every,
            past_end: None,
            context: 100,
            anneal_lr: false,
        },
        strategy: Strategy::Random,
        context_starts: false,
        finetune: None,
        uncertainty: None,
    }
}

#[test]
fn a_missing_model_file_is_an_io_error_naming_it() {
    let path = fixture("no-such-model.safetensors");
    let err = ModelFile::load(&path)
        .err()
        .expect("a missing file must fail");
    match &err {
        Error::Io { path: p, source } => {
            assert_eq!(p, &path);
            assert_eq!(source.kind(), std::io::ErrorKind::NotFound);
        }
        other => panic!("expected Error::Io, got {other:?}"),
    }
    assert!(err.to_string().contains("no-such-model.safetensors"));
}

#[test]
fn a_file_that_is_not_a_model_is_the_engines_error_naming_it() {
    let path = fixture("context.csv");
    let err = ModelFile::load(&path).err().expect("a CSV is no model");
    assert!(matches!(err, Error::Engine { .. }), "{err:?}");
    assert!(err
        .to_string()
        .starts_with(&format!("{}: ", path.display())));
}

#[test]
fn a_model_file_loads() {
    let file = ModelFile::load(&fixture("tiny.safetensors")).unwrap();
    assert_eq!(file.params.len(), file.model.config.parameter_count());
}

#[test]
fn an_unknown_environment_is_an_env_error_naming_it() {
    let err = oswm_lab::protocol::make("Acrobot-v1").err().unwrap();
    match &err {
        Error::Env { source, .. } => assert_eq!(*source, oswm_env::EnvError::UnknownEnv),
        other => panic!("expected Error::Env, got {other:?}"),
    }
    assert!(err
        .to_string()
        .starts_with("Acrobot-v1: unknown environment"));
    let run = solve_in_mlp_ensemble(&options("Acrobot-v1", 256, 128));
    assert!(matches!(run, Err(Error::Env { .. })));
}

#[test]
fn malformed_csv_is_malformed_with_its_line_and_column() {
    let err = oswm_lab::csv::parse("c.csv", "s0,a0\n1,2\n3,x\n").unwrap_err();
    assert!(matches!(err, Error::Malformed(_)), "{err:?}");
    assert_eq!(
        err.to_string(),
        "c.csv:3:2: `x` in column a0 is not a number"
    );
}

#[test]
fn cr_only_lines_are_lines_and_no_error_echoes_a_control_character() {
    let t = oswm_lab::csv::parse("c.csv", "s0,a0\r1,2\r3,4\r").unwrap();
    assert_eq!(t.rows, vec![vec![1.0, 2.0], vec![3.0, 4.0]]);
    assert_eq!(t.lines, vec![2, 3]);
    let err = oswm_lab::csv::parse("c.csv", "s0,a0\r1,\u{7}x\r").unwrap_err();
    assert_eq!(
        err.to_string(),
        "c.csv:2:2: `\\u{7}x` in column a0 is not a number"
    );
    let header = oswm_lab::csv::parse("c.csv", "s0,a\u{1b}0\n1,2\n")
        .unwrap()
        .header;
    let want = ["s0".to_string(), "a0".to_string()];
    let err = oswm_lab::csv::expect_header("c.csv", &header, &want).unwrap_err();
    assert!(!err.to_string().chars().any(char::is_control), "{err}");
}

#[test]
fn options_that_cannot_run_are_invalid() {
    // An evaluation interval above the run's steps leaves no checkpoint to test.
    match solve_in_mlp_ensemble(&options("CartPole-v0", 128, 256)) {
        Err(Error::Invalid(m)) => assert!(m.contains("--eval-every"), "{m}"),
        other => panic!("expected Error::Invalid, got {:?}", other.map(|r| r.1)),
    }
}
