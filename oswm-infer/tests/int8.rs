//! Int8 weights (format version 3): the fixture's int8 copy against the f32 model, the
//! loader against malformed int8 files, and `oswm quantize`.

use oswm_files::safetensors_bytes;
use oswm_infer::{
    predict_naive, ActionSpace, Context, Error, Model, Transitions, WeightDtype, Workspace,
};
use oswm_infer::{Predictions, Queries};
use proptest::prelude::*;

mod support;
use safetensors::Dtype;
use support::{csv, fixture, parts_of, Parts};

fn load_fixture(name: &str) -> Model {
    Model::from_safetensors(&std::fs::read(fixture(name)).unwrap()).unwrap()
}

/// The fixture context (rows `s0 s1 s2 a ns0 ns1 ns2 r`).
fn context() -> Transitions {
    let t = csv::read(&fixture("context.csv")).unwrap();
    let mut tr = Transitions::new(3, ActionSpace::Continuous { dims: 1 }).unwrap();
    for r in &t.rows {
        tr.push(&r[0..3], &r[3..4], &r[4..7], r[7], false).unwrap();
    }
    tr
}

/// Next states and rewards of the fixture queries, on the cached or the naive path.
fn predict(model: &Model, naive: bool) -> Vec<f32> {
    let ctx = Context::encode(model, &context()).unwrap();
    let rows = csv::read(&fixture("queries.csv")).unwrap().rows;
    let qs: Vec<f32> = rows.iter().flat_map(|r| r[0..3].to_vec()).collect();
    let qa: Vec<f32> = rows.iter().map(|r| r[3]).collect();
    let (mut ns, mut r) = (vec![0.0; qs.len()], vec![0.0; qa.len()]);
    if naive {
        predict_naive(
            model,
            &ctx,
            Queries::new(&qs, &qa),
            Predictions::new(&mut ns, &mut r),
        )
        .unwrap();
    } else {
        Workspace::new()
            .predict(
                model,
                &ctx,
                Queries::new(&qs, &qa),
                Predictions::new(&mut ns, &mut r),
            )
            .unwrap();
    }
    ns.extend(r);
    ns
}

fn max_err(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn the_int8_fixture_loads_as_int8_with_an_f16_cache() {
    let m = load_fixture("tiny-int8.safetensors");
    assert_eq!(m.weight_dtype, WeightDtype::Int8);
    assert!(m.half_cache);
    let f32_model = load_fixture("tiny.safetensors");
    let (b8, b32) = (m.query_parameter_bytes(), f32_model.query_parameter_bytes());
    // A quarter of the matrix bytes, plus the f32 vectors and the scales.
    assert!(4 * b8 < 2 * b32, "int8 {b8} bytes vs f32 {b32}");
}

#[test]
fn int8_cached_equals_naive_and_stays_near_f32() {
    let m = load_fixture("tiny-int8.safetensors");
    let (cached, naive) = (predict(&m, false), predict(&m, true));
    let err = max_err(&cached, &naive);
    assert!(err <= 1e-5, "cached vs naive: {err}");
    let f32_pred = predict(&load_fixture("tiny.safetensors"), false);
    let err = max_err(&cached, &f32_pred);
    assert!(err <= 3e-2, "int8 vs f32: max abs error {err}");
    assert!(
        err > 0.0,
        "an int8 copy equal to f32 means it was not rounded"
    );
}

/// The int8 fixture's tensors and metadata, to rebuild altered files from.
fn parts() -> Parts {
    parts_of("fixtures/tiny-int8.safetensors")
}

fn load(p: &Parts) -> Result<Model, Error> {
    Model::from_safetensors(&safetensors_bytes(&p.0, &p.1))
}

fn find(p: &mut Parts, name: &str) -> usize {
    p.0.iter().position(|t| t.0 == name).unwrap()
}

const MATRIX: &str = "transformer.layers.0.linear1.weight";
const SCALES: &str = "transformer.layers.0.linear1.weight_scale";

#[test]
fn the_rebuilt_int8_fixture_loads() {
    load(&parts()).unwrap();
}

#[test]
fn bad_scales_are_refused() {
    for bad in [0.0f32, -1.0, f32::NAN, f32::INFINITY] {
        let mut p = parts();
        let i = find(&mut p, SCALES);
        p.0[i].3[4..8].copy_from_slice(&bad.to_le_bytes());
        assert_eq!(
            load(&p).unwrap_err(),
            Error::BadScale(SCALES.into()),
            "{bad}"
        );
    }
    let mut p = parts();
    let i = find(&mut p, SCALES);
    p.0.remove(i);
    assert_eq!(load(&p).unwrap_err(), Error::MissingTensor(SCALES.into()));
    let mut p = parts();
    let i = find(&mut p, SCALES);
    let rows = p.0[i].2[0];
    p.0[i].2 = vec![1, rows];
    assert!(matches!(load(&p).unwrap_err(), Error::WrongShape { name, .. } if name == SCALES));
    // One scale too many: the message gives the shape a scale vector must have.
    let mut p = parts();
    let i = find(&mut p, SCALES);
    p.0[i].2 = vec![rows + 1];
    p.0[i].3.extend_from_slice(&1.0f32.to_le_bytes());
    let err = load(&p).unwrap_err();
    assert_eq!(
        err.to_string(),
        format!(
            "tensor `{SCALES}` has shape [{}], expected [{rows}]",
            rows + 1
        )
    );
    let mut p = parts();
    let i = find(&mut p, SCALES);
    p.0[i].1 = Dtype::F16;
    let half = p.0[i].3.len() / 2;
    p.0[i].3.truncate(half);
    assert!(
        matches!(load(&p).unwrap_err(), Error::UnsupportedDtype { name, .. } if name == SCALES)
    );
}

#[test]
fn int8_values_dtypes_and_versions_are_checked() {
    // -128 lies outside the symmetric range.
    let mut p = parts();
    let i = find(&mut p, MATRIX);
    p.0[i].3[3] = 0x80;
    assert!(matches!(load(&p).unwrap_err(), Error::Format(m) if m.contains("-128")));
    // Int8 needs format version 3.
    let mut p = parts();
    for (k, v) in &mut p.1 {
        if k == "oswm.format_version" {
            *v = "2".into();
        }
    }
    assert!(matches!(load(&p).unwrap_err(), Error::Format(m) if m.contains("version 3")));
    // A vector may not be int8.
    let mut p = parts();
    let i = find(&mut p, "transformer.layers.0.linear1.bias");
    p.0[i].1 = Dtype::I8;
    let n = p.0[i].3.len() / 4;
    p.0[i].3.truncate(n);
    assert!(
        matches!(load(&p).unwrap_err(), Error::UnsupportedDtype { dtype, .. } if dtype.contains("only weight matrices"))
    );
    // All matrices or none: one f32 matrix (its scales dropped) in an int8 file.
    let mut p = parts();
    let i = find(&mut p, MATRIX);
    p.0[i].1 = Dtype::F32;
    p.0[i].3 = p.0[i]
        .3
        .iter()
        .flat_map(|q| (*q as i8 as f32).to_le_bytes())
        .collect();
    let s = find(&mut p, SCALES);
    p.0.remove(s);
    assert!(
        matches!(load(&p).unwrap_err(), Error::UnsupportedDtype { dtype, .. } if dtype.contains("every weight matrix"))
    );
    // Scales beside an f32 file are not part of it.
    let mut p32 = parts_of("fixtures/tiny.safetensors");
    let scales = parts().0.into_iter().find(|t| t.0 == SCALES).unwrap();
    p32.0.push(scales);
    assert_eq!(
        load(&p32).unwrap_err(),
        Error::UnexpectedTensor(SCALES.into())
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1000, ..ProptestConfig::default() })]

    #[test]
    fn mutated_int8_files_never_panic(at in any::<prop::sample::Index>(), byte in any::<u8>(), cut in any::<bool>()) {
        let mut b = std::fs::read(fixture("tiny-int8.safetensors")).unwrap();
        let i = at.index(b.len());
        if cut {
            b.truncate(i);
        } else {
            b[i] = byte;
        }
        let _ = Model::from_safetensors(&b);
    }
}
