//! The paper's custom environments: dynamics, rewards, limits, and the returns the paper
//! reports for the optimal policy.

use oswm_env::{make, Env, GridWorld, SimpleEnv, NAMES};

mod common;

use common::Lcg;

#[test]
fn gridworld_optimal_return_is_5_2_and_random_is_far_below() {
    let mut env = GridWorld::default();
    let mut rng = Lcg(1);
    for _ in 0..20 {
        let obs = env.reset(&mut rng);
        assert_eq!(obs[0], 1.0);
        assert!((1.0..=6.0).contains(&obs[1]));
        let mut ret = 0.0;
        loop {
            let s = env.step(&[3.0]).unwrap();
            ret += s.reward;
            if s.terminated || s.truncated {
                assert!(s.terminated && env.terminates(&s.observation));
                break;
            }
        }
        assert!((ret - 5.2).abs() < 1e-9, "optimal return {ret}");
    }
    let mut total = 0.0;
    let episodes = 2000;
    for _ in 0..episodes {
        env.reset(&mut rng);
        loop {
            let a = rand_core::RngCore::next_u64(&mut rng) >> 62;
            let s = env.step(&[a as f32]).unwrap();
            total += s.reward;
            if s.terminated || s.truncated {
                break;
            }
        }
    }
    let mean = total / episodes as f64;
    assert!(
        (-16.0..-12.0).contains(&mean),
        "random return {mean} (paper: -14.2)"
    );
}

#[test]
fn gridworld_walls_truncation_and_state_checks() {
    let mut env = GridWorld::default();
    env.set_state(&[1.0, 1.0], 0).unwrap();
    let s = env.step(&[1.0]).unwrap();
    assert!(s.terminated);
    assert!((s.reward - (-1.0 + 0.01 - 10.0)).abs() < 1e-12);
    env.set_state(&[3.0, 3.0], 24).unwrap();
    let s = env.step(&[0.0]).unwrap();
    assert!(s.truncated && !s.terminated);
    assert!(env.set_state(&[1.5, 2.0], 0).is_err());
    assert!(env.step(&[4.0]).is_err());
    assert!(env.integer_states());
}

#[test]
fn simple_env_dynamics_and_limit() {
    let mut env = SimpleEnv::default();
    env.set_state(&[25.0], 0).unwrap();
    let s = env.step(&[50.0]).unwrap();
    assert_eq!(env.state(), vec![30.0]);
    assert_eq!(s.reward, -30.0);
    env.set_state(&[1.5], 19).unwrap();
    let s = env.step(&[-1.5]).unwrap();
    assert_eq!((s.reward, s.truncated, s.terminated), (0.0, true, false));
    assert!(env.step(&[f32::NAN]).is_err());
}

#[test]
fn every_registered_env_resets_and_steps() {
    let mut rng = Lcg(3);
    for name in NAMES {
        let mut env = make(name).unwrap();
        assert_eq!(env.name(), name);
        assert!(env.step(&[0.0]).is_err(), "{name} steps before reset");
        let obs = env.reset(&mut rng);
        assert_eq!(obs.len(), env.observation_space().dims());
        let a = vec![0.0; env.action_space().dims()];
        let mut n = 0;
        loop {
            let s = env.step(&a).unwrap();
            n += 1;
            assert_eq!(s.terminated, env.terminates(&s.observation), "{name}");
            if s.terminated || s.truncated {
                break;
            }
        }
        assert!(n <= env.max_episode_steps());
    }
    assert!(make("Acrobot-v1").is_err());
}

/// The step count saturates: a state set at the last representable step is truncated
/// after its step, not wrapped back to step 0 (`env replay` with `"t": u64::MAX`).
#[test]
fn a_step_at_the_largest_count_is_truncated_not_wrapped() {
    for name in NAMES {
        let mut env = make(name).unwrap();
        env.reset(&mut Lcg(3));
        let s = env.state();
        env.set_state(&s, usize::MAX).unwrap();
        let action = vec![0.0f32; env.action_space().dims()];
        let step = env.step(&action).unwrap();
        assert!(step.truncated || step.terminated, "{name}: not truncated");
    }
}
