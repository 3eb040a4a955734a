//! Context snapshots: a saved and loaded context predicts what the fresh encoding does,
//! bit for bit; a snapshot of another model, or a damaged one, is a typed error, never a
//! panic (a property test over mutated snapshots).

use oswm_infer::snapshot::MAGIC;
use oswm_infer::{predict_naive, ActionSpace, Context, Error, Model, Transitions, Workspace};
use oswm_infer::{Predictions, Queries};
use proptest::prelude::*;

mod support;
use support::{csv, fixture};

fn model(name: &str) -> Model {
    Model::from_safetensors(&std::fs::read(fixture(name)).unwrap()).unwrap()
}

fn context(model: &Model, discrete: bool) -> Context {
    let t = csv::read(&fixture("context.csv")).unwrap();
    let space = if discrete {
        ActionSpace::Discrete { n: 3 }
    } else {
        ActionSpace::Continuous { dims: 1 }
    };
    let mut tr = Transitions::new(3, space).unwrap();
    for (i, r) in t.rows.iter().enumerate() {
        let a = if discrete { [(i % 3) as f32] } else { [r[3]] };
        tr.push(&r[0..3], &a, &r[4..7], r[7], i % 16 == 0).unwrap();
    }
    Context::encode(model, &tr).unwrap()
}

/// Next states and rewards of the fixture queries, cached path and naive oracle.
fn predictions(model: &Model, ctx: &Context) -> (Vec<f32>, Vec<f32>) {
    let q = csv::read(&fixture("queries.csv")).unwrap();
    let s: Vec<f32> = q.rows.iter().flat_map(|r| r[..3].to_vec()).collect();
    let a: Vec<f32> = match ctx.action_space() {
        ActionSpace::Discrete { .. } => (0..q.rows.len()).map(|i| (i % 3) as f32).collect(),
        _ => q.rows.iter().map(|r| r[3]).collect(),
    };
    let b = a.len();
    let (mut ns, mut r) = (vec![0.0; 3 * b], vec![0.0; b]);
    Workspace::new()
        .predict(
            model,
            ctx,
            Queries::new(&s, &a),
            Predictions::new(&mut ns, &mut r),
        )
        .unwrap();
    let (mut ns2, mut r2) = (vec![0.0; 3 * b], vec![0.0; b]);
    predict_naive(
        model,
        ctx,
        Queries::new(&s, &a),
        Predictions::new(&mut ns2, &mut r2),
    )
    .unwrap();
    ns.extend(ns2);
    r.extend(r2);
    (ns, r)
}

#[test]
fn a_loaded_snapshot_predicts_the_fresh_encodings_bits() {
    for (name, discrete) in [
        ("tiny.safetensors", false),
        ("tiny-f16.safetensors", false),
        ("tiny-delta.safetensors", false),
        ("tiny-int8.safetensors", false),
        ("tiny.safetensors", true),
    ] {
        let m = model(name);
        let fresh = context(&m, discrete);
        let bytes = fresh.to_snapshot();
        assert_eq!(bytes[..8], MAGIC);
        let loaded = Context::from_snapshot(&m, &bytes).unwrap();
        assert_eq!(loaded.len(), fresh.len());
        assert_eq!(loaded.action_space(), fresh.action_space());
        assert_eq!(loaded.episode_start_count(), fresh.episode_start_count());
        assert_eq!(loaded.cache_bytes(), fresh.cache_bytes());
        let (a, b) = (predictions(&m, &fresh), predictions(&m, &loaded));
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a.0), bits(&b.0), "{name}: next states differ");
        assert_eq!(bits(&a.1), bits(&b.1), "{name}: rewards differ");
        assert_eq!(
            loaded.to_snapshot(),
            bytes,
            "{name}: the snapshot does not round-trip"
        );
    }
}

#[test]
fn a_snapshot_of_another_model_is_refused() {
    let bytes = context(&model("tiny.safetensors"), false).to_snapshot();
    for other in ["tiny-delta.safetensors", "tiny-f16.safetensors"] {
        let e = Context::from_snapshot(&model(other), &bytes).unwrap_err();
        assert!(matches!(e, Error::ContextModelMismatch), "{other}: {e}");
    }
}

#[test]
fn every_truncation_is_an_error() {
    let m = model("tiny-f16.safetensors");
    let bytes = context(&m, false).to_snapshot();
    for len in 0..bytes.len() {
        let e = Context::from_snapshot(&m, &bytes[..len]);
        assert!(
            e.is_err(),
            "a snapshot cut to {len} of {} bytes loaded",
            bytes.len()
        );
    }
    let mut bad = bytes.clone();
    bad[0] = b'X';
    assert!(matches!(
        Context::from_snapshot(&m, &bad),
        Err(Error::Snapshot(_))
    ));
}

#[test]
fn a_version_1_snapshot_is_refused_with_its_cause() {
    // Version 1 packed the key/value cache in whole panels; read as half panels its keys
    // would be scrambled, so loading one must fail, and say why.
    let m = model("tiny.safetensors");
    let mut bytes = context(&m, false).to_snapshot();
    // postcard writes the version first, right after the magic, as one varint byte.
    assert_eq!(bytes[8], 4, "the version byte");
    bytes[8] = 1;
    let e = Context::from_snapshot(&m, &bytes).unwrap_err().to_string();
    assert!(
        e.contains("version-1") && e.contains("encode the context again"),
        "{e}"
    );
    bytes[8] = 5;
    let e = Context::from_snapshot(&m, &bytes).unwrap_err().to_string();
    assert!(e.contains("unsupported snapshot version"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

    /// Up to 8 bytes overwritten anywhere: loading returns (an error or a context whose
    /// predictions are finite or a typed error), never a panic. Half the cases mutate
    /// the version-3 form (no checksum), so that the validation behind the checksum,
    /// which older files still rely on, is fuzzed too.
    #[test]
    fn mutated_snapshots_never_panic(
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        f16 in any::<bool>(),
        unchecked in any::<bool>(),
    ) {
        let m = model(if f16 { "tiny-f16.safetensors" } else { "tiny.safetensors" });
        let mut bytes = context(&m, false).to_snapshot();
        if unchecked {
            bytes.truncate(bytes.len() - 4);
            bytes[8] = 3;
        }
        for (at, v) in edits {
            let i = at.index(bytes.len());
            bytes[i] = v;
        }
        if let Ok(ctx) = Context::from_snapshot(&m, &bytes) {
            let (s, a) = ([0.1f32, -0.2, 0.3], [0.5f32]);
            let (mut ns, mut r) = ([0.0f32; 3], [0.0f32]);
            if Workspace::new().predict(&m, &ctx, Queries::new(&s, &a), Predictions::new(&mut ns, &mut r)).is_ok() {
                prop_assert!(ns.iter().chain(&r).all(|v| v.is_finite()));
            }
        }
    }
}
