//! Where OSWM-MPC on Reacher-v4 loses to the planner's ceiling: one seed's MPC episodes in
//! the default model fine-tuned on its context (600 AdamW steps, as `oswm plan
//! --finetune --finetune-steps 600`), horizon 25 with kept elites and correlated noise,
//! the known cost. At every real step the model's one-step prediction for the action
//! taken is compared with the real next observation, per group of features, against the
//! same error on held-out random-action transitions (the context's own distribution).
//!
//! `cargo run --release --example reacher_mpc_trace -- [EPISODES] [SEED]` (its output for
//! `-- 2 0`: results/mpc/reacher-mpc-trace.txt)

use oswm_infer::plan::{ContextDynamics, PlanActions, PlanConfig, Planner};
use oswm_infer::{Context, Model, Workspace};
use oswm_infer::{Predictions, Queries};
use oswm_lab::model_file::ModelFile;
use oswm_lab::plan::KnownCost;
use oswm_lab::world_model::paper_context;
use oswm_rng::Rng;
use oswm_train::finetune::FinetuneOptions;

/// Reacher-v4's observation in groups: `(cos q, sin q)`, the target, `q'`, fingertip -
/// target.
const GROUPS: [(&str, std::ops::Range<usize>); 4] = [
    ("angles (cos, sin)", 0..4),
    ("target", 4..6),
    ("joint velocities (rad/s)", 6..8),
    ("fingertip - target (m)", 8..10),
];

/// Mean absolute one-step error per group, accumulated.
#[derive(Default)]
struct Errors {
    sum: [f64; 4],
    n: usize,
}

impl Errors {
    fn add(&mut self, predicted: &[f32], real: &[f32]) {
        for (g, (_, r)) in GROUPS.iter().enumerate() {
            let e: f64 = r
                .clone()
                .map(|i| (predicted[i] - real[i]).abs() as f64)
                .sum();
            self.sum[g] += e / r.len() as f64;
        }
        self.n += 1;
    }
    fn mean(&self, g: usize) -> f64 {
        self.sum[g] / self.n.max(1) as f64
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let episodes: usize = args.get(1).map_or(Ok(2), |a| a.parse())?;
    let seed: u64 = args.get(2).map_or(Ok(0), |a| a.parse())?;
    let env = "Reacher-v4";
    let file = ModelFile::load(std::path::Path::new("models/default/model.safetensors"))?;
    // The context `oswm plan` collects for this seed, and the same fine-tuning.
    let tr = paper_context(env, 1000, &mut Rng::new(seed, &[0xC0_47E7]))?;
    let finetune = FinetuneOptions {
        steps: 600,
        seconds: 1800.0,
        seed,
        ..FinetuneOptions::default()
    };
    let tuned: Model = file
        .for_context(&tr, Some(&finetune), "trace: ")?
        .ok_or("fine-tuning returned no model")?;
    let ctx = Context::encode(&tuned, &tr)?;
    let mut ws = Workspace::new();
    let (mut next, mut reward) = (vec![0.0f32; 11], [0.0f32]);

    // Held-out random-action transitions: the error on the context's own distribution.
    let held = paper_context(env, 500, &mut Rng::new(seed, &[0x4E1D]))?;
    let mut random = Errors::default();
    for i in 0..held.len() {
        ws.predict(
            &tuned,
            &ctx,
            Queries::new(held.state(i), held.action(i)),
            Predictions::new(&mut next, &mut reward),
        )?;
        random.add(&next, held.next_state(i));
    }

    let config = PlanConfig {
        horizon: 25,
        keep_elites: 0.1,
        noise_correlation: 0.5,
        ..PlanConfig::default()
    };
    let mut dynamics = ContextDynamics::new(&tuned, &ctx, config.population)?;
    let boxed = PlanActions::Box {
        low: vec![-1.0; 2],
        high: vec![1.0; 2],
    };
    let mut planner = Planner::new(&dynamics, boxed, config)?;
    let mut real = oswm_lab::protocol::make(env)?;
    let judge = oswm_lab::protocol::make(env)?;
    let mut term = |s: &[f32], _: usize| judge.terminates(s);
    let (mut plan_rng, mut episode_rng) = (Rng::new(seed, &[0x91A4]), Rng::new(seed, &[0x7E57]));
    let mut mpc = Errors::default();
    let mut speed = (0.0f64, 0.0f64);
    for ep in 0..episodes {
        let mut obs = real.reset(&mut episode_rng);
        planner.reset();
        let mut ret = 0.0;
        println!("episode {ep}: step, |fingertip - target| real / predicted (cm), joint angles, velocities, action");
        for t in 0.. {
            let a = planner
                .plan(
                    &mut dynamics,
                    &obs,
                    &mut term,
                    &mut KnownCost::Reacher,
                    &mut plan_rng,
                )?
                .to_vec();
            ws.predict(
                &tuned,
                &ctx,
                Queries::new(&obs, &a),
                Predictions::new(&mut next, &mut reward),
            )?;
            let step = real.step(&a)?;
            mpc.add(&next, &step.observation);
            let o = &step.observation;
            let dist = |v: &[f32]| 100.0 * (v[8] * v[8] + v[9] * v[9]).sqrt();
            speed.0 += (o[6] * o[6] + o[7] * o[7]).sqrt() as f64;
            speed.1 += 1.0;
            let q = |v: &[f32], j: usize| v[2 + j].atan2(v[j]);
            println!(
                "  {t:2}  {:5.1} / {:5.1}  q ({:+.2}, {:+.2}) rad, q' ({:+.2}, {:+.2}) real, ({:+.2}, {:+.2}) predicted  a ({:+.2}, {:+.2})",
                dist(o),
                dist(&next),
                q(o, 0),
                q(o, 1),
                o[6],
                o[7],
                next[6],
                next[7],
                a[0],
                a[1]
            );
            ret += step.reward;
            if step.terminated || step.truncated {
                break;
            }
            obs = step.observation.to_vec();
        }
        println!("episode {ep}: return {ret:.2}");
    }
    let random_speed: f64 = (0..held.len())
        .map(|i| {
            let s = held.next_state(i);
            ((s[6] * s[6] + s[7] * s[7]) as f64).sqrt()
        })
        .sum::<f64>()
        / held.len() as f64;
    println!(
        "mean |q'|: {:.2} rad/s along MPC, {random_speed:.2} in random-action transitions",
        speed.0 / speed.1
    );
    println!("mean absolute one-step error: group, MPC steps, held-out random-action steps, ratio");
    for (g, (name, _)) in GROUPS.iter().enumerate() {
        println!(
            "  {name:26} {:.2e}  {:.2e}  {:.2}",
            mpc.mean(g),
            random.mean(g),
            mpc.mean(g) / random.mean(g)
        );
    }
    Ok(())
}
