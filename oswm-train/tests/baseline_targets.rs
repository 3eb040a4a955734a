//! The prior's targets under a closed-form baseline: a sequence's targets become the
//! residuals of the fit on its context rows, queries likewise; `none` is the prior's
//! batches of before, bit for bit.

use oswm_infer::{BaselineMode, Target};
use oswm_rng::Rng;
use oswm_train::prior::{
    sample_batch, sample_batch_with, sample_dataset, training_sequence, PriorConfig, Targets,
};

fn config() -> PriorConfig {
    PriorConfig {
        seq_len: 400,
        ..PriorConfig::default()
    }
}

/// Rows fitted on.
const CONTEXT_ROWS: usize = 300;

#[test]
fn none_is_the_plain_batch_bit_for_bit() {
    let cfg = config();
    for target in [Target::NextState, Target::Delta] {
        let plain = sample_batch(&cfg, target, 5, &[3], 3);
        let with = sample_batch_with(
            &cfg,
            Targets {
                target,
                baseline: BaselineMode::None,
                context_rows: 40,
            },
            5,
            &[3],
            3,
        );
        assert_eq!(plain, with);
    }
}

/// A prior dataset whose targets (every state slot, whichever the state occupies, and the
/// reward) are replaced by `f` of its inputs.
fn relabelled(seed: u64, f: impl Fn(&[f32]) -> f32) -> oswm_train::prior::Dataset {
    let cfg = config();
    let mut d = sample_dataset(&cfg, &mut Rng::new(seed, &[]));
    let w = cfg.max_state_dims + cfg.max_action_dims;
    for (xr, yr) in d.x.chunks_exact(w).zip(d.y.chunks_exact_mut(w)) {
        for (s, v) in yr[..cfg.max_state_dims].iter_mut().enumerate() {
            *v = f(xr) * (s + 1) as f32;
        }
        yr[w - 1] = -f(xr);
    }
    d
}

fn targets_of(d: &oswm_train::prior::Dataset, baseline: BaselineMode) -> Vec<f32> {
    let targets = Targets {
        target: Target::NextState,
        baseline,
        context_rows: CONTEXT_ROWS,
    };
    training_sequence(&config(), targets, d, &mut Rng::new(9, &[])).1
}

#[test]
fn a_fitted_system_leaves_no_residual_on_context_or_queries() {
    // Over every input slot: the unused ones are 0, whichever they are.
    let linear = |x: &[f32]| {
        3.0 + x
            .iter()
            .enumerate()
            .map(|(j, v)| 0.1 * (j as f32 - 6.0) * v)
            .sum::<f32>()
    };
    let quadratic = |x: &[f32]| x.iter().map(|v| v * v).sum::<f32>() - x[11] * x[12];
    for seed in 0..4 {
        let d = relabelled(seed, linear);
        let none = targets_of(&d, BaselineMode::None);
        assert!(
            none.iter().any(|v| v.abs() > 0.1),
            "seed {seed}: none leaves the targets"
        );
        // The residuals are rounding noise below the zero-std rule's threshold: every
        // target normalises to 0, on the context rows and the query rows alike.
        assert!(targets_of(&d, BaselineMode::Linear)
            .iter()
            .all(|v| *v == 0.0));
        // A quadratic system: the linear fit leaves a residual, the quadratic one fits
        // the context rows (the engine's tests measure how closely).
        let dq = relabelled(seed, quadratic);
        let (yl, yq) = (
            targets_of(&dq, BaselineMode::Linear),
            targets_of(&dq, BaselineMode::Quadratic),
        );
        assert!(yl.iter().any(|v| v.abs() > 0.1) && yl != yq, "seed {seed}");
    }
}

#[test]
fn auto_trains_on_each_basis() {
    // Per sequence `auto` draws none, linear or quadratic: over a batch of a linear
    // system, some sequences keep their targets (none) and others are all residual zeros.
    let cfg = config();
    let (mut zeroed, mut kept) = (0, 0);
    for seed in 0..12 {
        let d = relabelled(seed, |x| x[0] - x[1]);
        let targets = Targets {
            target: Target::NextState,
            baseline: BaselineMode::Auto,
            context_rows: 60,
        };
        let y = training_sequence(&cfg, targets, &d, &mut Rng::new(seed, &[1])).1;
        if y.iter().all(|v| *v == 0.0) {
            zeroed += 1;
        } else {
            kept += 1;
        }
    }
    assert!(zeroed > 0 && kept > 0, "zeroed {zeroed}, kept {kept}");
}
