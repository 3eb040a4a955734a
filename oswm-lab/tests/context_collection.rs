//! The context's episodes: cut at 50 steps, and for CartPole-v0 run four steps past their
//! end as the reference collects them (the context then holds states beyond the
//! termination thresholds, with gymnasium's reward of 0 there).

use oswm_env::CartPole;
use oswm_infer::Transitions;
use oswm_lab::world_model::{collect_context, Strategy};
use oswm_rng::Rng;

/// Lengths of the context's episodes and, for each, the index of its first transition
/// that ends out of bounds.
fn episodes(tr: &Transitions) -> Vec<(usize, Option<usize>)> {
    let starts = tr.episode_starts();
    let mut out = Vec::new();
    for (k, &s) in starts.iter().enumerate() {
        let end = starts.get(k + 1).copied().unwrap_or(tr.len());
        let first_out = (s..end).find(|&i| {
            let ns = tr.next_state(i);
            CartPole::out_of_bounds(ns[0] as f64, ns[2] as f64)
        });
        out.push((end - s, first_out.map(|i| i - s)));
    }
    out
}

fn cartpole_context(past_end: usize, seed: u64) -> Transitions {
    let mut env = oswm_env::make("CartPole-v0").unwrap();
    let mut rng = Rng::new(seed, &[]);
    collect_context(
        env.as_mut(),
        Strategy::Random,
        None,
        1000,
        (50, past_end),
        &mut rng,
    )
    .unwrap()
}

#[test]
fn episodes_end_at_termination_without_past_end_steps() {
    let tr = cartpole_context(0, 1);
    assert_eq!(tr.len(), 1000);
    let eps = episodes(&tr);
    assert!(eps.len() > 20);
    // Every complete episode ends with its first out-of-bounds transition or its 50th.
    for &(len, first_out) in &eps[..eps.len() - 1] {
        assert_eq!(len, first_out.map_or(50, |e| e + 1), "{eps:?}");
    }
    assert!((0..tr.len()).all(|i| tr.reward(i) == 1.0));
}

#[test]
fn cartpole_episodes_run_four_steps_past_their_end_with_reward_zero() {
    assert_eq!(oswm_lab::protocol::past_end("CartPole-v0"), 4);
    assert_eq!(oswm_lab::protocol::past_end("Pendulum-v1"), 0);
    let tr = cartpole_context(4, 1);
    assert_eq!(tr.len(), 1000);
    let eps = episodes(&tr);
    let mut start = 0;
    let mut zeros = 0;
    for &(len, first_out) in &eps[..eps.len() - 1] {
        // The episode ends at its first out-of-bounds transition, or is cut at 50.
        let end = first_out.filter(|&e| e < 50).unwrap_or(49);
        assert_eq!(len, end + 5, "the last step and four more: {eps:?}");
        if first_out == Some(end) {
            assert_eq!(
                tr.reward(start + end),
                1.0,
                "gymnasium pays the terminal step"
            );
            // Past the end gymnasium pays 0 while out of bounds, 1 back inside.
            for k in end + 1..len {
                let ns = tr.next_state(start + k);
                let out = CartPole::out_of_bounds(ns[0] as f64, ns[2] as f64);
                assert_eq!(tr.reward(start + k), if out { 0.0 } else { 1.0 });
                zeros += usize::from(out);
            }
        }
        start += len;
    }
    assert!(zeros >= 4 * 20);
}

#[test]
fn episodes_are_cut_at_fifty_steps() {
    let mut env = oswm_env::make("Pendulum-v1").unwrap();
    let mut rng = Rng::new(3, &[]);
    let tr = collect_context(
        env.as_mut(),
        Strategy::Random,
        None,
        1000,
        (50, oswm_lab::protocol::past_end("Pendulum-v1")),
        &mut rng,
    )
    .unwrap();
    assert_eq!(tr.episode_starts().len(), 20);
    assert!(tr
        .episode_starts()
        .iter()
        .enumerate()
        .all(|(k, &s)| s == 50 * k));
}
