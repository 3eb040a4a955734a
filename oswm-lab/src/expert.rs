//! Expert policies: PPO trained on the real environment, saved as safetensors and
//! reloaded (the context strategies `expert`, `p-expert` and `mixture` and the proxy-loss
//! test sets need one).

use crate::solve::{train_and_test, Protocol, SolveOptions};
use crate::world_model::Strategy;
use crate::Result;
use oswm_env::{ActionRepeat, Space};
use oswm_files::{safetensors_bytes, write_atomic};
use oswm_rl::mlp::{Dense, Mlp};
use oswm_rl::ppo::{ActionKind, Policy};
use safetensors::Dtype;
use std::path::Path;

/// Trains an expert for `env` with `steps` PPO steps (stable-baselines3 defaults) and
/// returns the best checkpoint and its test return.
pub fn train(env: &str, steps: usize, seed: u64) -> Result<(Policy, f64)> {
    let mut real = ActionRepeat {
        inner: crate::protocol::make(env)?,
        k: crate::protocol::action_repeat(env),
    };
    let opts = SolveOptions {
        env: env.to_string(),
        seed,
        protocol: Protocol {
            steps: Some(steps),
            n_steps: 2048,
            eval_every: 2048,
            past_end: Some(0),
            context: 1000,
            anneal_lr: false,
        },
        strategy: Strategy::Random,
        context_starts: false,
        finetune: None,
        uncertainty: None,
    };
    let r = train_and_test(&mut real, env, &opts, &format!("expert {env}"))?;
    let policy = r
        .best_policy
        .ok_or_else(|| crate::Error::invalid("no checkpoint: --steps is below --eval-every"))?;
    Ok((policy, r.test_return))
}

fn mlp_tensors(prefix: &str, m: &Mlp, out: &mut Vec<(String, Dtype, Vec<usize>, Vec<u8>)>) {
    for (i, l) in m.layers.iter().enumerate() {
        let b = |v: &[f64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        out.push((
            format!("{prefix}.{i}.weight"),
            Dtype::F64,
            vec![l.out, l.inp],
            b(&l.w),
        ));
        out.push((
            format!("{prefix}.{i}.bias"),
            Dtype::F64,
            vec![l.out],
            b(&l.b),
        ));
    }
}

/// Writes a policy for `env` to `path`.
pub fn save(policy: &Policy, env: &str, path: &Path) -> Result<()> {
    let mut t = Vec::new();
    mlp_tensors("actor", &policy.actor, &mut t);
    mlp_tensors("critic", &policy.critic, &mut t);
    let ls: Vec<u8> = policy
        .log_std
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    if !ls.is_empty() {
        t.push(("log_std".into(), Dtype::F64, vec![policy.log_std.len()], ls));
    }
    let meta = vec![("oswm.env".to_string(), env.to_string())];
    write_atomic(path, &safetensors_bytes(&t, &meta)).map_err(|e| crate::Error::io(path, e))
}

/// Reads a policy written by [`save`]; checks it belongs to `env`.
pub fn load(path: &Path, env: &str) -> Result<Policy> {
    let bytes = crate::files::read(path)?;
    let bad = |m: &str| crate::Error::Malformed(format!("{}: {m}", path.display()));
    let (_, md) =
        safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| bad(&e.to_string()))?;
    let stored = md
        .metadata()
        .as_ref()
        .and_then(|m| m.get("oswm.env").cloned())
        .ok_or_else(|| bad("no oswm.env"))?;
    if stored != env {
        return Err(bad(&format!("an expert for {stored}, not {env}")));
    }
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| bad(&e.to_string()))?;
    let f64s = |name: &str| -> Result<(Vec<usize>, Vec<f64>)> {
        let v = st
            .tensor(name)
            .map_err(|_| bad(&format!("missing {name}")))?;
        if v.dtype() != Dtype::F64 {
            return Err(bad(&format!("{name} is not F64")));
        }
        Ok((
            v.shape().to_vec(),
            v.data()
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
                .collect(),
        ))
    };
    let mlp = |prefix: &str| -> Result<Mlp> {
        let mut layers = Vec::new();
        for i in 0..3 {
            let (shape, w) = f64s(&format!("{prefix}.{i}.weight"))?;
            let (_, b) = f64s(&format!("{prefix}.{i}.bias"))?;
            if shape.len() != 2 || b.len() != shape[0] || w.len() != shape[0] * shape[1] {
                return Err(bad(&format!("{prefix}.{i} has a bad shape")));
            }
            layers.push(Dense {
                w,
                b,
                inp: shape[1],
                out: shape[0],
            });
        }
        Ok(Mlp { layers })
    };
    let real = crate::protocol::make(env)?;
    let kind = match real.action_space() {
        Space::Discrete(n) => ActionKind::Discrete(n),
        Space::Box { low, high } => ActionKind::Continuous { low, high },
    };
    let log_std = match kind {
        ActionKind::Discrete(_) => Vec::new(),
        ActionKind::Continuous { .. } => f64s("log_std")?.1,
    };
    let policy = Policy {
        actor: mlp("actor")?,
        critic: mlp("critic")?,
        log_std,
        kind,
    };
    let obs = real.observation_space().dims();
    if policy.actor.layers[0].inp != obs || policy.critic.layers[0].inp != obs {
        return Err(bad("observation size does not match the environment"));
    }
    Ok(policy)
}
