//! `oswm env replay`: one gymnasium step per input line, from a given internal state.

use oswm_env::Env;
use serde_json::{json, Value};
use std::io::{BufRead, Write};

/// Replays one input line on `env`; returns the output object.
pub fn replay_line(env: &mut dyn Env, line: &Value) -> Result<Value, String> {
    let state: Vec<f64> = line
        .get("state")
        .and_then(Value::as_array)
        .ok_or("missing array \"state\"")?
        .iter()
        .map(|v| v.as_f64().ok_or("\"state\" holds a non-number"))
        .collect::<Result<_, _>>()?;
    let action: Vec<f32> = match line.get("action").ok_or("missing \"action\"")? {
        Value::Array(a) => a
            .iter()
            .map(|v| {
                v.as_f64()
                    .map(|x| x as f32)
                    .ok_or("\"action\" holds a non-number")
            })
            .collect::<Result<_, _>>()?,
        v => vec![v.as_f64().ok_or("\"action\" is not a number")? as f32],
    };
    let t = line
        .get("t")
        .and_then(Value::as_u64)
        .ok_or("missing non-negative integer \"t\"")? as usize;
    env.set_state(&state, t).map_err(|e| e.to_string())?;
    let step = env.step(&action).map_err(|e| e.to_string())?;
    let obs: Vec<f64> = step.observation.iter().map(|v| *v as f64).collect();
    let next = env.state();
    if !(step.reward.is_finite()
        && obs.iter().all(|v| v.is_finite())
        && next.iter().all(|v| v.is_finite()))
    {
        // JSON has no infinity: it would print null and pass for an answer.
        return Err("the step from this state and action is not finite (values too large)".into());
    }
    Ok(json!({
        "observation": obs,
        "state": next,
        "reward": step.reward,
        "terminated": step.terminated,
        "truncated": step.truncated,
    }))
}

pub fn replay(name: &str) -> Result<(), String> {
    let mut env = oswm_env::make(name).map_err(|e| format!("{name}: {e}"))?;
    let stdin = std::io::stdin();
    let mut out = std::io::stdout().lock();
    for (i, line) in stdin.lock().lines().enumerate() {
        let line = line.map_err(|e| format!("stdin: {e}"))?;
        if line.trim().is_empty() {
            continue;
        }
        let v: Value = serde_json::from_str(&line).map_err(|e| format!("stdin:{}: {e}", i + 1))?;
        let o = replay_line(env.as_mut(), &v).map_err(|e| format!("stdin:{}: {e}", i + 1))?;
        if let Err(e) = writeln!(out, "{o}").and_then(|_| out.flush()) {
            crate::output::fail(e)?;
        }
    }
    Ok(())
}
