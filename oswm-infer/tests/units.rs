//! Predictions do not depend on the units: a context and its queries scaled by any factor
//! in 1e-20..1e20, and shifted by offsets up to 1e6 times their spread, predict the
//! unscaled predictions scaled and shifted the same way, to the precision f32 allows.
//! (Before, a feature whose std was below 1e-6 in absolute terms, or 1e-6 of its mean,
//! was treated as constant: states in kilometres predicted the context's mean.)

use oswm_infer::{ActionSpace, BaselineMode, Context, FeatureStats, Model, Transitions, Workspace};
use oswm_infer::{Predictions, Queries};
use proptest::prelude::*;

mod support;
use support::{csv, fixture};

/// The fixture context's rows `s0 s1 s2 a ns0 ns1 ns2 r`, and its queries `s0 s1 s2 a`.
fn data() -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
    let c = csv::read(&fixture("context.csv")).unwrap().rows;
    let q = csv::read(&fixture("queries.csv")).unwrap().rows;
    (c, q)
}

/// Each state dimension `i` as `scale * x + offset[i]` (next states alike), actions and
/// rewards scaled too: one change of units per quantity.
struct Units {
    scale: f64,
    offset: [f64; 3],
}

impl Units {
    fn state(&self, i: usize, x: f32) -> f32 {
        (self.scale * x as f64 + self.offset[i]) as f32
    }
    fn plain(&self, x: f32) -> f32 {
        (self.scale * x as f64) as f32
    }
}

/// Next states and rewards of the queries, in the units of `u`, mapped back.
fn predict(model: &Model, baseline: BaselineMode, u: &Units) -> Vec<[f64; 4]> {
    let (c, q) = data();
    let mut tr = Transitions::new(3, ActionSpace::Continuous { dims: 1 }).unwrap();
    for (k, r) in c.iter().enumerate() {
        let s: Vec<f32> = (0..3).map(|i| u.state(i, r[i])).collect();
        let ns: Vec<f32> = (0..3).map(|i| u.state(i, r[4 + i])).collect();
        tr.push(&s, &[u.plain(r[3])], &ns, u.plain(r[7]), k % 16 == 0)
            .unwrap();
    }
    let ctx = Context::encode_with(model, &tr, baseline).unwrap();
    let qs: Vec<f32> = q
        .iter()
        .flat_map(|r| (0..3).map(|i| u.state(i, r[i])).collect::<Vec<_>>())
        .collect();
    let qa: Vec<f32> = q.iter().map(|r| u.plain(r[3])).collect();
    let (mut ns, mut rw) = (vec![0.0; qs.len()], vec![0.0; qa.len()]);
    Workspace::new()
        .predict(
            model,
            &ctx,
            Queries::new(&qs, &qa),
            Predictions::new(&mut ns, &mut rw),
        )
        .unwrap();
    (0..qa.len())
        .map(|k| {
            let back = |i: usize| (ns[3 * k + i] as f64 - u.offset[i]) / u.scale;
            [back(0), back(1), back(2), rw[k] as f64 / u.scale]
        })
        .collect()
}

/// The spread of each predicted quantity in the unscaled context (next states, reward).
fn spreads() -> [f64; 4] {
    let (c, _) = data();
    let rows: Vec<f32> = c.iter().flat_map(|r| r[4..8].to_vec()).collect();
    let st = FeatureStats::from_rows(&rows, c.len(), 4);
    [0, 1, 2, 3].map(|i| st.std[i] as f64)
}

/// The largest difference between two prediction sets, in units of each quantity's spread.
fn worst(a: &[[f64; 4]], b: &[[f64; 4]]) -> f64 {
    let sd = spreads();
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| (0..4).map(move |i| (x[i] - y[i]).abs() / sd[i]))
        .fold(0.0, f64::max)
}

/// The spread of each state dimension in the unscaled context.
fn state_spreads() -> [f64; 3] {
    let (c, _) = data();
    let rows: Vec<f32> = c.iter().flat_map(|r| r[..3].to_vec()).collect();
    let st = FeatureStats::from_rows(&rows, c.len(), 3);
    [0, 1, 2].map(|i| st.std[i] as f64)
}

fn model() -> Model {
    Model::from_safetensors(&std::fs::read(fixture("tiny.safetensors")).unwrap()).unwrap()
}

const SAME: Units = Units {
    scale: 1.0,
    offset: [0.0; 3],
};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Any scale: the same predictions to a few f32 rounding steps of the spread.
    #[test]
    fn a_change_of_scale_changes_nothing(exp in -20.0f64..20.0, linear in any::<bool>()) {
        let m = model();
        let baseline = if linear { BaselineMode::Linear } else { BaselineMode::None };
        let base = predict(&m, baseline, &SAME);
        let u = Units { scale: 10f64.powf(exp), offset: [0.0; 3] };
        let err = worst(&predict(&m, baseline, &u), &base);
        prop_assert!(err < 1e-4, "scale 1e{exp:.2}: {err:e} of the spread");
    }

    /// Offsets up to 1e6 times the spread: f32 keeps about 1 / (offset / spread) of a
    /// value's resolution, and the predictions stay within that of the unshifted ones.
    #[test]
    fn an_offset_changes_only_what_f32_rounds(
        exp in -20.0f64..20.0,
        shift in prop::array::uniform3(-6.0f64..6.0),
    ) {
        let m = model();
        let base = predict(&m, BaselineMode::None, &SAME);
        let scale = 10f64.powf(exp);
        let sd = state_spreads();
        let offset = [0, 1, 2].map(|i| 10f64.powf(shift[i].abs()) * shift[i].signum() * scale * sd[i]);
        let ratio = shift.iter().map(|s| 10f64.powf(s.abs())).fold(1.0, f64::max);
        let u = Units { scale, offset };
        let err = worst(&predict(&m, BaselineMode::None, &u), &base);
        let allowed = 1e-4 + 64.0 * f32::EPSILON as f64 * ratio;
        prop_assert!(err < allowed, "offset x{ratio:e}: {err:e} > {allowed:e}");
    }
}

#[test]
fn kilometres_and_a_far_origin_are_not_constant_features() {
    // The two cases that used to collapse to the context's mean.
    let m = model();
    let base = predict(&m, BaselineMode::None, &SAME);
    let km = Units {
        scale: 2e-6,
        offset: [0.0; 3],
    };
    assert!(worst(&predict(&m, BaselineMode::None, &km), &base) < 1e-4);
    // A million spreads from the origin: f32 resolves a state to about 1/16 of its spread
    // there, so the predictions move by a fraction of it, but every feature still varies.
    let (c, _) = data();
    let sd = state_spreads();
    let shifted: Vec<f32> = c
        .iter()
        .flat_map(|r| {
            (0..3)
                .map(|i| (r[i] as f64 + 1e6 * sd[i]) as f32)
                .collect::<Vec<_>>()
        })
        .collect();
    let st = FeatureStats::from_rows(&shifted, c.len(), 3);
    assert!(
        (0..3).all(|i| (st.std[i] as f64 - sd[i]).abs() < 0.1 * sd[i]),
        "{:?} against {sd:?}",
        st.std
    );
    let far = Units {
        scale: 1.0,
        offset: sd.map(|s| 1e6 * s),
    };
    let err = worst(&predict(&m, BaselineMode::None, &far), &base);
    assert!(err < 1.0, "offset 1e6: {err} of the spread");
    let near = Units {
        scale: 1.0,
        offset: sd.map(|s| 1e3 * s),
    };
    let err = worst(&predict(&m, BaselineMode::None, &near), &base);
    assert!(err < 1e-3, "offset 1e3: {err} of the spread");
    // A truly constant feature (and one that differs only by rounding) still is one.
    let rows = [3.0f32, 1.0, 3.0, 1.0 + f32::EPSILON, 3.0, 1.0];
    let st = FeatureStats::from_rows(&rows, 3, 2);
    assert_eq!(st.std, vec![0.0, 0.0]);
}
