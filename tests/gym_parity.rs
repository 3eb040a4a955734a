//! The Rust environments against transitions recorded from gymnasium 1.4 / numpy 2.4
//! (`fixtures/gym/`, made by `tools/gym_traces.py`): every observation, next state,
//! reward and flag, through the same code path as `oswm env replay`.

use oswm::commands::env::replay_line;
use serde_json::Value;

fn check(name: &str) -> (usize, f64) {
    let path = format!("{}/fixtures/gym/{name}.jsonl", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(path).unwrap();
    let mut env = oswm_env::make(name).unwrap();
    let mut worst = 0.0f64;
    let mut n = 0;
    for (i, line) in text.lines().enumerate() {
        let want: Value = serde_json::from_str(line).unwrap();
        let got = replay_line(env.as_mut(), &want).unwrap();
        for (g, w) in [
            (&got["observation"], &want["observation"]),
            (&got["state"], &want["next_state"]),
        ] {
            let (g, w) = (g.as_array().unwrap(), w.as_array().unwrap());
            assert_eq!(g.len(), w.len(), "{name} line {}", i + 1);
            for (a, b) in g.iter().zip(w) {
                let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
                let err = (a - b).abs() / b.abs().max(1e-3);
                worst = worst.max(err);
                assert!(err <= 1e-12, "{name} line {}: {a} vs {b}", i + 1);
            }
        }
        let (gr, wr) = (
            got["reward"].as_f64().unwrap(),
            want["reward"].as_f64().unwrap(),
        );
        assert!(
            (gr - wr).abs() <= 1e-12 * wr.abs().max(1.0),
            "{name} line {}: reward {gr} vs {wr}",
            i + 1
        );
        assert_eq!(
            got["terminated"],
            want["terminated"],
            "{name} line {}",
            i + 1
        );
        assert_eq!(got["truncated"], want["truncated"], "{name} line {}", i + 1);
        n += 1;
    }
    (n, worst)
}

#[test]
fn cartpole_matches_gymnasium() {
    let (n, worst) = check("CartPole-v0");
    assert_eq!(n, 600);
    eprintln!("CartPole-v0: worst relative error {worst:e}");
}

#[test]
fn mountain_car_matches_gymnasium() {
    check("MountainCar-v0");
}

#[test]
fn pendulum_matches_gymnasium() {
    check("Pendulum-v1");
}

#[test]
fn replay_command_answers_line_by_line_and_rejects_bad_lines() {
    use std::io::Write;
    use std::process::{Command, Stdio};
    let run = |env: &str, input: &str| {
        let mut child = Command::new(env!("CARGO_BIN_EXE_oswm"))
            .args(["env", "replay", "--env", env])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        child
            .stdin
            .take()
            .unwrap()
            .write_all(input.as_bytes())
            .unwrap();
        child.wait_with_output().unwrap()
    };
    let o = run(
        "CartPole-v0",
        "{\"state\": [0, 0, 0.2, 0], \"action\": 1, \"t\": 199}\n",
    );
    assert!(o.status.success());
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["truncated"], true);
    assert_eq!(v["reward"], 1.0);
    assert_eq!(v["state"].as_array().unwrap().len(), 4);
    let o = run("Pendulum-v1", "{\"state\": [0, 0], \"action\": [1.0], \"t\": 0}\n{\"state\": [0], \"action\": 1, \"t\": 0}\n");
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(String::from_utf8_lossy(&o.stdout).lines().count(), 1);
    assert!(String::from_utf8_lossy(&o.stderr).contains("stdin:2"));
    let o = run("Nope-v0", "");
    assert_eq!(o.status.code(), Some(1));
}
