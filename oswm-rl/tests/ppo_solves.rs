//! PPO solves the real environments it should, at small scale (the full-scale numbers come
//! from `oswm experiment table1`).

use oswm_env::make;
use oswm_rl::ppo::{evaluate, Ppo, PpoConfig};
use oswm_rng::Rng;

fn train(name: &str, steps: usize, config: PpoConfig) -> f64 {
    let mut env = make(name).unwrap();
    let mut eval_env = make(name).unwrap();
    let mut ppo = Ppo::new(env.as_ref(), config);
    let mut best = f64::MIN;
    let mut rng = Rng::new(99, &[]);
    ppo.learn(env.as_mut(), steps, |policy, t| {
        if t % 2048 == 0 {
            let r = evaluate(policy, eval_env.as_mut(), 10, &mut rng).unwrap();
            best = best.max(r);
        }
    })
    .unwrap();
    best
}

#[test]
fn ppo_solves_cartpole_v0() {
    let best = train("CartPole-v0", 61_440, PpoConfig::default());
    assert!(best >= 195.0, "best evaluation {best}");
}

#[test]
fn ppo_solves_gridworld() {
    let best = train("GridWorld", 20_480, PpoConfig::default());
    assert!((best - 5.2).abs() < 1e-6, "best evaluation {best}");
}

#[test]
fn policy_evaluation_takes_the_mean_action() {
    // Evaluation must not sample: with the same seed, a policy whose action distribution
    // is e^3 = 20 times wider returns exactly the same (a sampling evaluation would not).
    let env = make("Pendulum-v1").unwrap();
    let ppo = Ppo::new(env.as_ref(), PpoConfig::default());
    let mut wide = ppo.policy.clone();
    wide.log_std.iter_mut().for_each(|v| *v = 3.0);
    let run = |p: &oswm_rl::ppo::Policy| {
        let mut e = make("Pendulum-v1").unwrap();
        evaluate(p, e.as_mut(), 2, &mut Rng::new(1, &[])).unwrap()
    };
    assert_eq!(run(&ppo.policy), run(&wide));
    // The wide policy does sample differently, so the check above could fail.
    let obs = [1.0f32, 0.0, 0.0];
    let mut rng = Rng::new(2, &[]);
    let a = ppo.policy.sample(&obs, &mut rng).env_action;
    let mut rng = Rng::new(2, &[]);
    let b = wide.sample(&obs, &mut rng).env_action;
    assert_ne!(a, b);
}

#[test]
fn annealing_sets_each_rollouts_rate_to_the_fraction_of_steps_to_come() {
    // Three rollouts of 64 steps with annealing train at lr x 3/3, 2/3, 1/3; the oracle is
    // three constant-rate calls at those rates, with everything else (rng, observation,
    // Adam moments) carried over. The same parameters up to the rates' last-bit rounding,
    // and far from a constant rate throughout (so the test fails if annealing does
    // nothing).
    let (lr, n) = (1e-3, 64);
    let config = PpoConfig {
        lr,
        n_steps: n,
        batch_size: 32,
        n_epochs: 2,
        ..PpoConfig::default()
    };
    let learn = |anneal_lr: bool, rates: &[f64], steps: usize| {
        let mut env = make("CartPole-v0").unwrap();
        let mut ppo = Ppo::new(
            env.as_ref(),
            PpoConfig {
                anneal_lr,
                ..config.clone()
            },
        );
        for &r in rates {
            ppo.config.lr = r;
            ppo.learn(env.as_mut(), steps, |_, _| {}).unwrap();
        }
        ppo.policy.params()
    };
    let annealed = learn(true, &[lr], 3 * n);
    let stepped = learn(false, &[lr, lr * 2.0 / 3.0, lr / 3.0], n);
    let constant = learn(false, &[lr], 3 * n);
    let dist = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    };
    assert!(
        dist(&annealed, &stepped) < 1e-12,
        "{}",
        dist(&annealed, &stepped)
    );
    assert!(
        dist(&annealed, &constant) > 1e-6,
        "{}",
        dist(&annealed, &constant)
    );
}
