//! Reacher-v4 through its public interface: the start distribution of gymnasium's
//! `reset_model`, the 50-step limit, no termination, and the errors of bad input.

mod common;

use common::Lcg;
use oswm_env::{Env, EnvError, Reacher};

#[test]
fn resets_draw_gymnasiums_start_distribution() {
    let mut env = Reacher::default();
    let mut rng = Lcg(1);
    for _ in 0..500 {
        let obs = env.reset(&mut rng);
        let s = env.state();
        assert!(s[0].abs() <= 0.1 && s[1].abs() <= 0.1);
        assert!((s[2] * s[2] + s[3] * s[3]).sqrt() < 0.2);
        assert!(s[4].abs() <= 0.005 && s[5].abs() <= 0.005);
        assert_eq!((s[6], s[7]), (0.0, 0.0));
        assert_eq!(obs.len(), 11);
        assert_eq!((obs[4], obs[5]), (s[2] as f32, s[3] as f32));
        assert_eq!(obs[10], 0.0);
        let d = Reacher::fingertip_to_target(&[s[0], s[1], s[2], s[3]]);
        assert!((obs[8] - d[0] as f32).abs() < 1e-7);
    }
}

#[test]
fn episodes_truncate_after_fifty_steps_and_never_terminate() {
    let mut env = Reacher::default();
    assert_eq!(env.step(&[0.0, 0.0]), Err(EnvError::NotReset));
    let mut rng = Lcg(2);
    env.reset(&mut rng);
    for t in 1..=50 {
        let s = env.step(&[0.3, -0.7]).unwrap();
        assert!(!s.terminated && !env.terminates(&s.observation));
        assert_eq!(s.truncated, t == 50);
    }
    assert_eq!(env.max_episode_steps(), 50);
    assert_eq!(env.step(&[0.0]), Err(EnvError::BadAction));
    assert_eq!(env.step(&[f32::NAN, 0.0]), Err(EnvError::BadAction));
    assert_eq!(env.set_state(&[0.0; 7], 0), Err(EnvError::BadState));
}
