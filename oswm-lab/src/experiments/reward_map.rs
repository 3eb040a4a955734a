//! Reward maps of the real environment beside the model's (the paper's Fig. 4 and 8):
//! GridWorld per cell and action, CartPole binned by pole angle, Pendulum over angle and
//! angular velocity. The model's context is 1,000 random transitions.

use crate::world_model::paper_context;
use crate::Result;
use oswm_env::Env;
use oswm_infer::{Context, Model, Workspace};
use oswm_infer::{Predictions, Queries};
use oswm_plot::{heatmaps, line_chart, Labels, Series, PALETTE};
use oswm_rng::Rng;
use std::fmt::Write as _;
use std::path::Path;

fn model_reward(
    model: &Model,
    ctx: &Context,
    ws: &mut Workspace,
    s: &[f32],
    a: &[f32],
) -> Result<f64> {
    let (mut ns, mut r) = (vec![0.0; s.len()], [0.0]);
    ws.predict(
        model,
        ctx,
        Queries::new(s, a),
        Predictions::new(&mut ns, &mut r),
    )?;
    Ok(r[0] as f64)
}

fn real_reward(env: &mut dyn Env, s: &[f64], a: &[f32]) -> Result<f64> {
    env.set_state(s, 0)?;
    Ok(env.step(a)?.reward)
}

/// Writes the maps for `name` into `out`; returns a line of summary (mean absolute gap
/// between the maps).
pub fn run_env(
    file: &crate::model_file::ModelFile,
    name: &str,
    seed: u64,
    finetune: Option<&oswm_train::finetune::FinetuneOptions>,
    out: &Path,
) -> Result<String> {
    let mut env = crate::protocol::make(name)?;
    let tr = paper_context(name, 1000, &mut Rng::new(seed, &[0x3A9]))?;
    let tuned = file.for_context(&tr, finetune, &format!("{name}: "))?;
    let model = tuned.as_ref().unwrap_or(&file.model);
    let ctx = Context::encode(model, &tr)?;
    let mut ws = Workspace::new();
    let (mut gap, mut n) = (0.0, 0usize);
    match name {
        "GridWorld" => {
            // One map per action; rows are y from 7 down to 0, columns x.
            let mut grids = Vec::new();
            for a in 0..4 {
                let (mut real, mut pred) = (vec![vec![f64::NAN; 8]; 8], vec![vec![f64::NAN; 8]; 8]);
                for y in 1..7 {
                    for x in 1..7 {
                        let act = [a as f32];
                        real[7 - y][x] = real_reward(env.as_mut(), &[x as f64, y as f64], &act)?;
                        pred[7 - y][x] =
                            model_reward(model, &ctx, &mut ws, &[x as f32, y as f32], &act)?;
                        gap += (real[7 - y][x] - pred[7 - y][x]).abs();
                        n += 1;
                    }
                }
                grids.push((
                    ["real, up", "real, right", "real, down", "real, left"][a],
                    real,
                ));
                grids.push((
                    ["OSWM, up", "OSWM, right", "OSWM, down", "OSWM, left"][a],
                    pred,
                ));
            }
            let p = out.join("reward_map_GridWorld.png");
            let labels = Labels {
                title: "GridWorld: reward by cell and action",
                x: "each map: x from 0 (left) to 7, y from 7 (top) to 0; grey: no reward computed",
                y: "reward of the step",
            };
            heatmaps(&labels, &grids, &p).map_err(|e| crate::Error::io(&p, e))?;
        }
        "CartPole-v0" => {
            // Mean reward over the context's states with the angle replaced, per angle bin.
            let bins = 41;
            let (mut real, mut pred) = (Vec::new(), Vec::new());
            for b in 0..bins {
                let theta = -0.3 + 0.6 * b as f64 / (bins - 1) as f64;
                let (mut r_sum, mut p_sum) = (0.0, 0.0);
                let k = tr.len().min(100);
                for i in 0..k {
                    let mut s: Vec<f64> = tr.state(i).iter().map(|v| *v as f64).collect();
                    s[2] = theta;
                    let a = tr.action(i).to_vec();
                    // The real reward of the step; 0 past the angle threshold, where the
                    // episode has already ended.
                    let term = oswm_env::CartPole::out_of_bounds(s[0], s[2]);
                    r_sum += if term {
                        0.0
                    } else {
                        real_reward(env.as_mut(), &s, &a)?
                    };
                    let sf: Vec<f32> = s.iter().map(|v| *v as f32).collect();
                    p_sum += model_reward(model, &ctx, &mut ws, &sf, &a)?;
                }
                real.push((theta, r_sum / k as f64));
                pred.push((theta, p_sum / k as f64));
                gap += (r_sum - p_sum).abs() / k as f64;
                n += 1;
            }
            let p = out.join("reward_map_CartPole-v0.png");
            line_chart(
                &Labels {
                    title: "CartPole-v0: reward against pole angle",
                    x: "pole angle (rad), the other state dims from the context",
                    y: "mean reward of the step",
                },
                &[
                    Series {
                        name: "real",
                        points: &real,
                        color: PALETTE[0],
                    },
                    Series {
                        name: "OSWM",
                        points: &pred,
                        color: PALETTE[1],
                    },
                ],
                false,
                &p,
            )
            .map_err(|e| crate::Error::io(&p, e))?;
        }
        "Pendulum-v1" => {
            let (nt, nv) = (24, 16);
            let (mut real, mut pred) = (vec![vec![0.0; nt]; nv], vec![vec![0.0; nt]; nv]);
            for (vi, (rrow, prow)) in real.iter_mut().zip(pred.iter_mut()).enumerate() {
                let thdot = 8.0 - 16.0 * vi as f64 / (nv - 1) as f64;
                for t in 0..nt {
                    let th = -std::f64::consts::PI
                        + 2.0 * std::f64::consts::PI * t as f64 / (nt - 1) as f64;
                    rrow[t] = real_reward(env.as_mut(), &[th, thdot], &[0.0])?;
                    let obs = [th.cos() as f32, th.sin() as f32, thdot as f32];
                    prow[t] = model_reward(model, &ctx, &mut ws, &obs, &[0.0])?;
                    gap += (rrow[t] - prow[t]).abs();
                    n += 1;
                }
            }
            let p = out.join("reward_map_Pendulum-v1.png");
            let labels = Labels {
                title: "Pendulum-v1: reward at zero torque",
                x: "each map: angle -pi..pi (rad) left to right, velocity 8..-8 rad/s top to bottom",
                y: "reward of the step",
            };
            heatmaps(&labels, &[("real", real), ("OSWM", pred)], &p)
                .map_err(|e| crate::Error::io(&p, e))?;
        }
        other => {
            return Err(crate::Error::invalid(format!(
                "{other}: no reward map (GridWorld, CartPole-v0, Pendulum-v1)"
            )))
        }
    }
    Ok(format!(
        "{name}: mean |real - model| reward over the map {:.3}",
        gap / n.max(1) as f64
    ))
}

/// What the figure of an environment shows, for the markdown beside it.
fn caption(name: &str) -> &'static str {
    match name {
        "GridWorld" => {
            "Eight maps, one pair per action (up, down, left, right): the real reward, then \
             the model's; rows are y from 7 (top) to 0, columns x from 0 to 7; the grey ring \
             is the terminal border, not evaluated. Blue is low, red high."
        }
        "CartPole-v0" => {
            "Mean reward over 100 context states with the pole angle replaced, against the \
             angle (rad): blue the real environment (0 past the angle threshold, where the \
             episode has ended), red the model."
        }
        _ => {
            "Reward of a zero torque, real (left) and the model's (right): columns are the \
             angle from -pi to pi, rows the angular velocity from 8 (top) to -8. Blue is low, \
             red high."
        }
    }
}

/// Runs the maps for `envs` into `out`, with `reward_map.md` describing them; returns
/// the summary.
pub fn run(
    file: &crate::model_file::ModelFile,
    envs: &[String],
    seed: u64,
    finetune: Option<&oswm_train::finetune::FinetuneOptions>,
    out: &Path,
) -> Result<String> {
    std::fs::create_dir_all(out).map_err(|e| crate::Error::io(out, e))?;
    let mut s = String::new();
    let mut md = format!(
        "# Reward maps: the real environment beside the model\n\n\
         `oswm experiment reward-map --envs {} --seed {seed} --out {}`; the model's context \
         is 1,000 random transitions of the real environment (episodes cut at 50 steps; \
         CartPole's run 4 steps past their end, as the reference collects them).\n",
        envs.join(","),
        out.display()
    );
    for e in envs {
        let line = run_env(file, e, seed, finetune, out)?;
        let _ = writeln!(s, "{line}");
        let _ = write!(
            md,
            "\n## {e}\n\n![{e}](reward_map_{e}.png)\n\n{}\n\n{line}.\n",
            caption(e)
        );
    }
    if let Some(f) = finetune {
        let _ = writeln!(
            md,
            "\nThe model is fine-tuned on each context first (at most {} steps or {} s, lr {:e}, \
             pull {}, trainable: {}).",
            f.steps,
            f.seconds,
            f.lr,
            f.l2_to_start,
            f.trainable.name()
        );
    }
    let path = out.join("reward_map.md");
    crate::files::write_atomic(&path, md.as_bytes())?;
    Ok(s)
}
