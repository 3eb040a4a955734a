//! The PPO minibatch loss's gradient against central finite differences, for the
//! categorical and the Gaussian policy, with entropy and value terms on, and samples on
//! both sides of the clip range.

use oswm_env::Space;
use oswm_rl::ppo::{minibatch_loss, Policy, PpoConfig, Sample64};
use oswm_rng::Rng;

fn check(space: Space, obs_dim: usize) {
    let mut rng = Rng::new(5, &[]);
    let mut policy = Policy::new(obs_dim, &space, &mut rng);
    // Move away from the initialisation (tiny policy head, zero log std) so no term is 0.
    let mut p = policy.params();
    p.iter_mut().for_each(|v| *v += rng.range(-0.3, 0.3));
    policy.set_params(&p);
    let cfg = PpoConfig {
        ent_coef: 0.05,
        ..PpoConfig::default()
    };
    let dims = space.dims();
    let mut batch: Vec<Sample64> = (0..12)
        .map(|_| {
            let obs: Vec<f64> = (0..obs_dim).map(|_| rng.range(-1.0, 1.0)).collect();
            let raw: Vec<f64> = match &space {
                Space::Discrete(n) => vec![rng.below(*n) as f64],
                Space::Box { .. } => (0..dims).map(|_| rng.range(-1.5, 1.5)).collect(),
            };
            Sample64 {
                obs,
                raw,
                old_log_prob: 0.0,
                advantage: rng.range(-2.0, 2.0),
                ret: rng.range(-1.0, 1.0),
            }
        })
        .collect();
    // Old log probabilities that put the ratio well inside (shift 0.05) or well outside
    // (shift 0.6) the clip range, away from its kinks. With old log prob 0, advantage -1,
    // no clip and no other term, the loss of one sample is its probability.
    for (i, smp) in batch.iter_mut().enumerate() {
        let probe = Sample64 {
            advantage: -1.0,
            ret: 0.0,
            old_log_prob: 0.0,
            ..smp.clone()
        };
        let c0 = PpoConfig {
            ent_coef: 0.0,
            vf_coef: 0.0,
            clip_range: 1e9,
            ..PpoConfig::default()
        };
        let ratio = minibatch_loss(&policy, &c0, &[probe], None);
        let lp = ratio.ln();
        let shift = if i % 2 == 0 { 0.05 } else { 0.6 } * if i % 4 < 2 { 1.0 } else { -1.0 };
        smp.old_log_prob = lp - shift;
    }
    let mut g = vec![0.0; policy.params().len()];
    minibatch_loss(&policy, &cfg, &batch, Some(&mut g));
    let p = policy.params();
    let mut worst: f64 = 0.0;
    for j in 0..p.len() {
        let mut q = p.clone();
        let h = 1e-6;
        q[j] = p[j] + h;
        let mut pp = policy.clone();
        pp.set_params(&q);
        let up = minibatch_loss(&pp, &cfg, &batch, None);
        q[j] = p[j] - h;
        pp.set_params(&q);
        let down = minibatch_loss(&pp, &cfg, &batch, None);
        let fd = (up - down) / (2.0 * h);
        worst = worst.max((fd - g[j]).abs());
        assert!(
            (fd - g[j]).abs() < 1e-6 * (1.0 + fd.abs()),
            "param {j}: finite difference {fd}, analytic {}",
            g[j]
        );
    }
    assert!(g.iter().any(|v| v.abs() > 1e-3));
    eprintln!("worst absolute gradient error {worst:e}");
}

#[test]
fn categorical_policy_gradient_is_exact() {
    check(Space::Discrete(3), 4);
}

#[test]
fn gaussian_policy_gradient_is_exact() {
    check(
        Space::Box {
            low: vec![-2.0, -1.0],
            high: vec![2.0, 1.0],
        },
        3,
    );
}
