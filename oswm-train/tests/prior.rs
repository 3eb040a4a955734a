//! Invariants of the synthetic prior (SPEC §5).

use oswm_infer::Target;
use oswm_rng::Rng;
use oswm_train::prior::momentum::{Pair, PairKind};
use oswm_train::prior::{sample_batch, sample_dataset, MomentumConfig, PriorConfig};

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
