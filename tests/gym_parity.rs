//! The Rust environments against transitions recorded from gymnasium 1.4 / numpy 2.4
//! (`fixtures/gym/`, made by `tools/gym_traces.py`, and for Reacher-v4 on MuJoCo 4.0.1 by
//! `tools/reacher_traces.py`): every observation, next state, reward and flag, through
//! the same code path as `oswm env replay`.

use oswm::commands::env::replay_line;
use serde_json::Value;

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// The largest error of `a` against `b`, relative to max(|b|, 1).
fn rel(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / y.abs().max(1.0))
        .fold(0.0, f64::max)
}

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

/// Whole episodes stepped four steps past termination, as the reference collects its
/// CartPole contexts: the physics goes on, the reward is 0 after the first terminal step.
#[test]
fn cartpole_past_termination_matches_gymnasium() {
    let path = format!(
        "{}/fixtures/gym/CartPole-v0-past-termination.jsonl",
        env!("CARGO_MANIFEST_DIR")
    );
    let text = std::fs::read_to_string(path).unwrap();
    let mut env = oswm_env::make("CartPole-v0").unwrap();
    let (mut episodes, mut zero_rewards, mut worst) = (0, 0, 0.0f64);
    for line in text.lines() {
        let want: serde_json::Value = serde_json::from_str(line).unwrap();
        env.set_state(&floats(&want["start_state"]), 0).unwrap();
        for (k, action) in floats(&want["actions"]).iter().enumerate() {
            let step = env.step(&[*action as f32]).unwrap();
            let obs: Vec<f64> = step.observation.iter().map(|v| *v as f64).collect();
            worst = worst.max(rel(&obs, &floats(&want["observations"][k])));
            assert_eq!(
                step.reward,
                want["rewards"][k].as_f64().unwrap(),
                "step {k}"
            );
            assert_eq!(step.terminated, want["terminated"][k].as_bool().unwrap());
            assert_eq!(step.truncated, want["truncated"][k].as_bool().unwrap());
            zero_rewards += usize::from(step.reward == 0.0);
        }
        episodes += 1;
    }
    assert_eq!(episodes, 20);
    assert_eq!(zero_rewards, 20 * 4, "four zero rewards an episode");
    assert!(worst <= 1e-12, "observation error {worst}");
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

/// Reacher-v4 against gymnasium 1.4 on MuJoCo 4.0.1 (`tools/reacher_traces.py`): the
/// largest error of any observation entry or next state (relative to max(|x|, 1)) and of
/// any reward, over the lines replayed one by one and over the nine whole episodes, and
/// the largest next-state error alone (f64, where the observations are f32).
fn reacher_errors() -> [f64; 4] {
    let path = format!(
        "{}/fixtures/gym/Reacher-v4.jsonl",
        env!("CARGO_MANIFEST_DIR")
    );
    let lines: Vec<Value> = std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 450);
    // One step from each recorded state, as `oswm env replay` runs it.
    let mut env = oswm_env::make("Reacher-v4").unwrap();
    let (mut replay, mut state) = (0.0f64, 0.0f64);
    for want in &lines {
        let got = replay_line(env.as_mut(), want).unwrap();
        state = state.max(rel(&floats(&got["state"]), &floats(&want["next_state"])));
        replay = replay
            .max(rel(
                &floats(&got["observation"]),
                &floats(&want["observation"]),
            ))
            .max(state)
            .max((got["reward"].as_f64().unwrap() - want["reward"].as_f64().unwrap()).abs());
        assert_eq!(got["terminated"], want["terminated"]);
        assert_eq!(got["truncated"], want["truncated"]);
    }
    // Whole episodes: the first state only, then the actions.
    let (mut episode_obs, mut episode_reward) = (0.0f64, 0.0f64);
    for episode in lines.chunks(50) {
        env.set_state(&floats(&episode[0]["state"]), 0).unwrap();
        for want in episode {
            let action: Vec<f32> = floats(&want["action"]).iter().map(|a| *a as f32).collect();
            let step = env.step(&action).unwrap();
            let obs: Vec<f64> = step.observation.iter().map(|v| *v as f64).collect();
            episode_obs = episode_obs
                .max(rel(&obs, &floats(&want["observation"])))
                .max(rel(&env.state(), &floats(&want["next_state"])));
            episode_reward =
                episode_reward.max((step.reward - want["episode_reward"].as_f64().unwrap()).abs());
            assert_eq!(step.truncated, want["truncated"].as_bool().unwrap());
        }
    }
    [replay, state, episode_obs, episode_reward]
}

#[test]
fn reacher_matches_gymnasium_mujoco() {
    let [replay, state, episode_obs, episode_reward] = reacher_errors();
    eprintln!(
        "Reacher-v4: replay {replay:e} (next state {state:e}), whole episodes: observation {episode_obs:e}, reward {episode_reward:e}"
    );
    assert!(replay <= 1e-4, "replay error {replay}");
    assert!(
        episode_obs <= 1e-4,
        "episode observation error {episode_obs}"
    );
    assert!(
        episode_reward <= 1e-4,
        "episode reward error {episode_reward}"
    );
}

/// Single replay steps from states episodes do not reach (`Reacher-v4-edges.jsonl`): the
/// target moving into its slide limits, the elbow past its limit at speed.
#[test]
fn reacher_matches_gymnasium_mujoco_at_its_limits() {
    let path = format!(
        "{}/fixtures/gym/Reacher-v4-edges.jsonl",
        env!("CARGO_MANIFEST_DIR")
    );
    let text = std::fs::read_to_string(path).unwrap();
    let mut env = oswm_env::make("Reacher-v4").unwrap();
    let (mut worst_state, mut worst_reward, mut n) = (0.0f64, 0.0f64, 0);
    for line in text.lines() {
        let want: Value = serde_json::from_str(line).unwrap();
        let got = replay_line(env.as_mut(), &want).unwrap();
        for (key, wkey) in [("observation", "observation"), ("state", "next_state")] {
            let (g, w) = (got[key].as_array().unwrap(), want[wkey].as_array().unwrap());
            assert_eq!(g.len(), w.len());
            for (a, b) in g.iter().zip(w) {
                let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
                let err = (a - b).abs() / b.abs().max(1.0);
                if key == "state" {
                    worst_state = worst_state.max(err);
                }
                assert!(err <= 1e-4, "{key}: {a} vs {b} in {line}");
            }
        }
        worst_reward = worst_reward
            .max((got["reward"].as_f64().unwrap() - want["reward"].as_f64().unwrap()).abs());
        assert_eq!(got["truncated"], want["truncated"]);
        n += 1;
    }
    assert_eq!(n, 200);
    eprintln!("Reacher-v4 edges: next state {worst_state:e}, reward {worst_reward:e}");
    assert!(worst_reward <= 1e-4);
}
