//! Invariants of the synthetic prior (docs/design.md §5).

use oswm_infer::Target;
use oswm_rng::Rng;
use oswm_train::prior::momentum::{Pair, PairKind};
use oswm_train::prior::{sample_batch, sample_dataset, MomentumConfig, PriorConfig, PriorEnv};

#[test]
fn batch_shapes_and_normalisation() {
    let cfg = PriorConfig::default();
    let b = sample_batch(&cfg, Target::NextState, 11, &[0], 6);
    let (t, f) = (cfg.seq_len, 14);
    assert_eq!(b.x.len(), 6 * t * f);
    assert_eq!(b.y.len(), 6 * t * f);
    for s in 0..b.size {
        for data in [b.x(s), b.y(s)] {
            for j in 0..f {
                let col: Vec<f64> = (0..t).map(|i| data[i * f + j] as f64).collect();
                assert!(col.iter().all(|v| v.is_finite()));
                let mean = col.iter().sum::<f64>() / t as f64;
                let var = col.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (t - 1) as f64;
                let all_zero = col.iter().all(|v| *v == 0.0);
                assert!(
                    all_zero || (mean.abs() < 1e-4 && (var.sqrt() - 1.0).abs() < 1e-3),
                    "seq {s} feature {j}: mean {mean} std {}",
                    var.sqrt()
                );
            }
        }
    }
}

#[test]
fn padding_stays_zero_and_actions_are_valid() {
    let cfg = PriorConfig::default();
    let f = 14;
    let mut seen_discrete = false;
    let mut seen_continuous = false;
    for i in 0..40 {
        let mut rng = Rng::new(5, &[i]);
        let d = sample_dataset(&cfg, &mut rng);
        assert!((3..=11).contains(&d.state_dims));
        for r in 0..cfg.seq_len {
            let x = &d.x[r * f..(r + 1) * f];
            let y = &d.y[r * f..(r + 1) * f];
            for slot in 0..11 {
                if !d.state_slots.contains(&slot) {
                    assert_eq!(x[slot], 0.0);
                    assert_eq!(y[slot], 0.0);
                }
            }
            assert_eq!(y[11], 0.0);
            assert_eq!(y[12], 0.0);
            for a in 0..3 {
                if !d.action_slots.contains(&a) {
                    assert_eq!(x[11 + a], 0.0);
                }
            }
            if let Some(n) = d.discrete {
                let a = x[11 + d.action_slots[0]];
                assert!(
                    a >= 0.0 && a < n as f32 && a.fract() == 0.0,
                    "discrete action {a} of {n}"
                );
            }
            assert!(x.iter().chain(y).all(|v| v.is_finite()));
        }
        seen_discrete |= d.discrete.is_some();
        seen_continuous |= d.discrete.is_none();
    }
    assert!(seen_discrete && seen_continuous);
}

#[test]
fn resets_every_episode_length_steps() {
    // With a momentum-only environment the state after a reset is not the previous next
    // state; within an episode it is.
    let cfg = PriorConfig {
        state_dims_min: 4,
        state_dims_max: 4,
        ..PriorConfig::default()
    };
    let f = 14;
    for i in 0..20 {
        let mut rng = Rng::new(9, &[i]);
        let d = sample_dataset(&cfg, &mut rng);
        for r in 1..cfg.seq_len {
            let chained = d
                .state_slots
                .iter()
                .all(|&s| d.x[r * f + s] == d.y[(r - 1) * f + s]);
            if r % cfg.episode_length == 0 {
                assert!(!chained, "row {r} should start a new episode");
            } else {
                assert!(chained, "row {r} should continue the episode");
            }
        }
    }
}

#[test]
fn momentum_velocities_stay_clamped_and_positions_bounded() {
    let m = MomentumConfig::default();
    for i in 0..200 {
        let mut rng = Rng::new(1, &[i]);
        let mut pair = Pair::random(&mut rng, &m, 1);
        pair.reset(&mut rng);
        for _ in 0..500 {
            pair.step(&[rng.range_f32(-3000.0, 3000.0)]);
            assert!(pair.v.abs() <= 7.0 + 1e-12, "velocity {}", pair.v);
            match pair.kind {
                PairKind::X => assert!((-1.0..=1.0).contains(&pair.p)),
                PairKind::Y => assert!((0.0..=1.0).contains(&pair.p)),
                _ => {}
            }
        }
    }
}

#[test]
fn same_seed_same_batch_any_thread_count() {
    let cfg = PriorConfig::default();
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let a = one.install(|| sample_batch(&cfg, Target::NextState, 3, &[7], 4));
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let b = two.install(|| sample_batch(&cfg, Target::NextState, 3, &[7], 4));
    assert_eq!(a, b);
    let c = sample_batch(&cfg, Target::NextState, 4, &[7], 4);
    assert_ne!(a, c);
}

#[test]
fn nn_only_config_has_no_momentum_and_toml_round_trips() {
    let cfg = PriorConfig::nn_only();
    for i in 0..10 {
        let d = sample_dataset(&cfg, &mut Rng::new(2, &[i]));
        assert_eq!(d.momentum_pairs, 0);
    }
    let text = toml::to_string(&PriorConfig::default()).unwrap();
    assert_eq!(
        PriorConfig::from_toml(&text).unwrap(),
        PriorConfig::default()
    );
    assert_eq!(
        PriorConfig::from_toml("use_momentum = false").unwrap(),
        PriorConfig::nn_only()
    );
    assert!(PriorConfig::from_toml("state_dims_min = 0").is_err());
    assert!(PriorConfig::from_toml("bogus = 1").is_err());
}

#[test]
fn delta_targets_hold_the_state_change_of_the_same_environments() {
    let cfg = PriorConfig::default();
    let f = cfg.max_state_dims + cfg.max_action_dims;
    let mut rng = oswm_rng::Rng::new(5, &[1]);
    let d = sample_dataset(&cfg, &mut rng);
    let y = oswm_train::prior::target_rows(&cfg, Target::Delta, &d);
    let mut changed = 0;
    for t in 0..cfg.seq_len {
        let (xr, yr, raw) = (&d.x[t * f..], &y[t * f..], &d.y[t * f..]);
        for slot in 0..cfg.max_state_dims {
            assert_eq!(yr[slot], raw[slot] - xr[slot], "step {t} slot {slot}");
            changed += usize::from(yr[slot] != raw[slot]);
        }
        for j in cfg.max_state_dims..f {
            assert_eq!(yr[j], raw[j], "non-state feature {j} must not change");
        }
    }
    assert!(
        changed > cfg.seq_len,
        "the deltas differ from the next states"
    );
    assert_eq!(
        oswm_train::prior::target_rows(&cfg, Target::NextState, &d),
        d.y
    );
    // A delta batch draws the same environments and eval rows as a next-state batch:
    // the inputs agree, the targets do not.
    let a = sample_batch(&cfg, Target::NextState, 3, &[2], 2);
    let b = sample_batch(&cfg, Target::Delta, 3, &[2], 2);
    assert_eq!(a.x, b.x);
    assert_ne!(a.y, b.y);
}

#[test]
fn angles_observed_as_cosine_and_sine_take_three_dims_on_the_unit_circle() {
    let cfg = PriorConfig {
        momentum: MomentumConfig {
            p_angle_both: 1.0,
            ..MomentumConfig::default()
        },
        ..PriorConfig::default()
    };
    let (mut on_circle, mut cosine_only) = (0, 0);
    for i in 0..300 {
        let mut rng = Rng::new(4, &[i]);
        let mut env = PriorEnv::random(&cfg, &mut rng);
        let dims: usize = env.pairs.iter().map(Pair::dims).sum();
        assert_eq!(env.momentum_dims, dims);
        assert!(
            dims <= env.state_dims,
            "{dims} momentum dims of {}",
            env.state_dims
        );
        // Every sine or cosine angle became both, unless the state had no room left.
        assert!(env.pairs.iter().all(|p| p.kind != PairKind::Sin));
        if env.pairs.iter().any(|p| p.kind == PairKind::Cos) {
            assert_eq!(dims, env.state_dims);
            cosine_only += 1;
        }
        let mut s = vec![0.0; env.state_dims];
        env.reset(&mut rng, &mut s);
        let (mut next, mut scratch) = (s.clone(), Vec::new());
        let a = vec![1.0; env.actions.dims()];
        for _ in 0..60 {
            env.step(&s, &a, &mut next, &mut scratch);
            s.copy_from_slice(&next);
            let mut at = 0;
            for pair in &env.pairs {
                if pair.kind == PairKind::CosSin {
                    let (c, sn) = (s[at] as f64, s[at + 1] as f64);
                    assert!((c * c + sn * sn - 1.0).abs() < 1e-5, "cos {c}, sin {sn}");
                    assert_eq!(s[at + 2].abs(), pair.v.abs() as f32, "the velocity follows");
                    on_circle += 1;
                }
                at += pair.dims();
            }
        }
    }
    assert!(
        on_circle > 1000 && cosine_only > 0,
        "{on_circle} {cosine_only}"
    );
}

#[test]
fn dt_max_lets_an_angle_move_up_to_max_velocity_times_it_a_step() {
    for (dt_max, slowest, fastest) in [(None, 0.0, 0.07), (Some(0.05), 0.1, 0.35)] {
        let m = MomentumConfig {
            dt_max,
            ..MomentumConfig::default()
        };
        let mut largest = 0.0f64;
        for i in 0..200 {
            let mut rng = Rng::new(6, &[i]);
            let mut pair = Pair::random(&mut rng, &m, 1);
            pair.reset(&mut rng);
            for _ in 0..100 {
                let before = pair.p;
                pair.step(&[1000.0]);
                if !matches!(pair.kind, PairKind::X | PairKind::Y) {
                    largest = largest.max((pair.p - before).abs());
                }
            }
        }
        assert!(
            largest > slowest && largest <= fastest + 1e-12,
            "dt_max {dt_max:?}: largest angle step {largest}"
        );
    }
}

#[test]
fn prior_options_beyond_the_paper_are_range_checked_and_round_trip() {
    let cfg = PriorConfig::from_toml(
        "p_cost_reward = 0.5\ncost_action_weight_max = 30.0\np_cost_angle = 0.5\n[momentum]\np_angle_both = 0.5\ndt_max = 0.05",
    )
    .unwrap();
    assert_eq!(cfg.p_cost_reward, 0.5);
    assert_eq!(cfg.cost_action_weight_max, Some(30.0));
    assert_eq!(cfg.p_cost_angle, 0.5);
    assert_eq!(cfg.momentum.p_angle_both, 0.5);
    assert_eq!(cfg.momentum.dt_max, Some(0.05));
    let text = toml::to_string(&cfg).unwrap();
    assert_eq!(PriorConfig::from_toml(&text).unwrap(), cfg);
    // The paper's prior serialises as before: neither key appears.
    let paper = toml::to_string(&PriorConfig::default()).unwrap();
    assert!(
        !paper.contains("p_angle_both")
            && !paper.contains("dt_max")
            && !paper.contains("p_cost_reward")
            && !paper.contains("cost_action_weight_max")
            && !paper.contains("p_cost_angle"),
        "{paper}"
    );
    for bad in [
        "p_cost_reward = -0.1",
        "cost_action_weight_max = 0.0001",
        "cost_action_weight_max = nan",
        "p_cost_angle = 2.0",
        "[momentum]\np_angle_both = 1.5",
        "[momentum]\np_angle_both = nan",
        "[momentum]\ndt_max = 0.001",
        "[momentum]\ndt_max = 2.0",
        "[momentum]\ndt = 0.0",
    ] {
        assert!(PriorConfig::from_toml(bad).is_err(), "{bad}");
    }
}

/// Cost rewards (`p_cost_reward`) are never positive and vary with the state and action;
/// the paper's reward networks take either sign, so a prior that ignored the key fails.
#[test]
fn cost_rewards_are_never_positive_and_vary() {
    let f = 14;
    let rewards = |p_cost: f64, i: u64| -> Vec<f32> {
        let cfg = PriorConfig {
            p_constant_reward: 0.0,
            p_cost_reward: p_cost,
            p_cost_angle: 1.0,
            seq_len: 200,
            ..PriorConfig::default()
        };
        let d = sample_dataset(&cfg, &mut Rng::new(i, &[0xC057]));
        d.y.chunks_exact(f).map(|row| row[f - 1]).collect()
    };
    let mut positive_net_rewards = 0;
    for i in 0..50 {
        let r = rewards(1.0, i);
        assert!(r.iter().all(|v| v.is_finite() && *v <= 0.0), "dataset {i}");
        let (lo, hi) = r
            .iter()
            .fold((f32::MAX, f32::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
        assert!(
            hi - lo > 1e-3 * lo.abs().max(1e-3),
            "dataset {i}: {lo}..{hi}"
        );
        positive_net_rewards += rewards(0.0, i).iter().any(|v| *v > 0.0) as usize;
    }
    assert!(positive_net_rewards > 10, "{positive_net_rewards} of 50");
}
