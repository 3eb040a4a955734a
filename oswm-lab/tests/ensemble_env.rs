//! The MLP ensemble behind the environment trait: its steps are the ensemble's
//! predictions, episodes end by the real rule and the real step limit, bad use is an error.

use oswm_env::{Env, EnvError};
use oswm_infer::Target;
use oswm_lab::baselines::Ensemble;
use oswm_lab::ensemble_env::EnsembleEnv;
use oswm_lab::world_model::random_transitions;
use oswm_rng::Rng;

#[test]
fn steps_are_the_ensembles_predictions_and_episodes_end_by_the_real_rules() {
    let mut real = oswm_env::make("CartPole-v0").unwrap();
    let mut rng = Rng::new(3, &[]);
    let tr = random_transitions(real.as_mut(), 120, &mut rng).unwrap();
    let ens = Ensemble::fit(&tr, 1, 0, Target::Delta);
    let twin = Ensemble::fit(&tr, 1, 0, Target::Delta);
    let mut env = EnsembleEnv::new(ens, "CartPole-v0").unwrap();
    assert!(matches!(env.step(&[0.0]), Err(EnvError::NotReset)));
    let s = env.reset(&mut rng);
    assert_eq!(s.len(), 4);
    let want = twin.predict(&s, &[1.0]);
    let step = env.step(&[1.0]).unwrap();
    assert_eq!(&step.observation[..], &want[..4]);
    assert_eq!(step.reward, want[4] as f64);
    assert!(matches!(env.step(&[0.0, 1.0]), Err(EnvError::BadAction)));
    // The real step limit truncates: one step before it, the next step is the last.
    env.set_state(&[0.0, 0.0, 0.0, 0.0], 199).unwrap();
    assert!(env.step(&[0.0]).unwrap().truncated);
    // The real termination rule: a state past the angle threshold ends the episode.
    assert!(env.terminates(&[0.0, 0.0, 0.3, 0.0]));
    env.set_state(&[0.0, 0.0, 1.0, 0.0], 0).unwrap();
    let past = env.step(&[0.0]).unwrap();
    assert_eq!(past.terminated, real.terminates(&past.observation));
    assert!(matches!(
        env.set_state(&[0.0; 3], 0),
        Err(EnvError::BadState)
    ));
}
