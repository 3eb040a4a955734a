//! `oswm env replay`: one gymnasium step per input line, from a given internal state.

use crate::error::{CliError, Result};
use oswm_env::Env;
use serde_json::{json, Value};
use std::io::{BufRead, Write};

/// Replays one input line on `env`; returns the output object.
pub fn replay_line(env: &mut dyn Env, line: &Value) -> Result<Value> {
    let state: Vec<f64> = line
        .get("state")
        .and_then(Value::as_array)
        .ok_or_else(|| CliError::Input("missing array \"state\"".into()))?
        .iter()
        .map(|v| {
            v.as_f64()
                .ok_or_else(|| CliError::Input("\"state\" holds a non-number".into()))
        })
        .collect::<Result<_>>()?;
    let action: Vec<f32> = match line
        .get("action")
        .ok_or_else(|| CliError::Input("missing \"action\"".into()))?
    {
        Value::Array(a) => a
            .iter()
            .map(|v| {
                v.as_f64()
                    .map(|x| x as f32)
                    .ok_or_else(|| CliError::Input("\"action\" holds a non-number".into()))
            })
            .collect::<Result<_>>()?,
        v => vec![v
            .as_f64()
            .ok_or_else(|| CliError::Input("\"action\" is not a number".into()))?
            as f32],
    };
    let t = line
        .get("t")
        .and_then(Value::as_u64)
        .ok_or_else(|| CliError::Input("missing non-negative integer \"t\"".into()))?
        as usize;
    env.set_state(&state, t)?;
    let step = env.step(&action)?;
    let obs: Vec<f64> = step.observation.iter().map(|v| *v as f64).collect();
    let next = env.state();
    if !(step.reward.is_finite()
        && obs.iter().all(|v| v.is_finite())
        && next.iter().all(|v| v.is_finite()))
    {
        // JSON has no infinity: it would print null and pass for an answer.
        return Err(CliError::Input(
            "the step from this state and action is not finite (values too large)".into(),
        ));
    }
    Ok(json!({
        "observation": obs,
        "state": next,
        "reward": step.reward,
        "terminated": step.terminated,
        "truncated": step.truncated,
    }))
}

/// `oswm env`'s subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum EnvCommand {
    /// Read JSON lines {"state": [...], "action": a, "t": k} on stdin; for each, set the
    /// internal state and step count, step once, and print {"observation", "state",
    /// "reward", "terminated", "truncated"}.
    Replay {
        /// The environment.
        #[arg(long, value_enum)]
        env: super::args::EnvName,
    },
}

/// Runs an `oswm env` subcommand.
pub fn run(command: EnvCommand) -> Result<()> {
    match command {
        EnvCommand::Replay { env } => replay(env.name()),
    }
}

fn replay(name: &str) -> Result<()> {
    let mut env = oswm_lab::protocol::make(name)?;
    let stdin = std::io::stdin();
    let mut out = std::io::stdout().lock();
    for (i, line) in stdin.lock().lines().enumerate() {
        let line = line.map_err(|e| CliError::input("stdin", e))?;
        if line.trim().is_empty() {
            continue;
        }
        let v: Value = serde_json::from_str(&line)
            .map_err(|e| CliError::input(format_args!("stdin:{}", i + 1), e))?;
        let o = replay_line(env.as_mut(), &v)
            .map_err(|e| CliError::input(format_args!("stdin:{}", i + 1), e))?;
        if let Err(e) = writeln!(out, "{o}").and_then(|_| out.flush()) {
            crate::output::fail(e)?;
        }
    }
    Ok(())
}
