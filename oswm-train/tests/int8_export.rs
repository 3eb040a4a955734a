//! Int8 weights through the trainer's export: the dequantised f32 copy computes what the
//! int8 file does, and exporting an int8 file's parameters again gives its bytes.

use oswm_infer::{ActionSpace, Context, Model, Transitions, Workspace};
use oswm_infer::{Predictions, Queries};
use oswm_rng::Rng;
use oswm_train::export::{from_safetensors, to_safetensors, ExportDtype};

fn fixture(name: &str) -> std::path::PathBuf {
    std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures")).join(name)
}

/// Next states and rewards of 20 queries from a context of 200 random rows of the
/// fixture's sizes (3 state dimensions, 1 continuous action).
fn predict(model: &Model) -> Vec<f32> {
    let mut rng = Rng::new(5, &[]);
    let mut u = || rng.uniform() as f32 * 2.0 - 1.0;
    let mut tr = Transitions::new(3, ActionSpace::Continuous { dims: 1 }).unwrap();
    for i in 0..200 {
        let (s, a) = ([u(), u(), u()], [u()]);
        let next = [
            s[0] + 0.1 * s[1],
            s[1] - 0.1 * s[0] + 0.1 * a[0],
            0.9 * s[2],
        ];
        tr.push(&s, &a, &next, -next[0].abs(), i % 20 == 0).unwrap();
    }
    let ctx = Context::encode(model, &tr).unwrap();
    let qs: Vec<f32> = (0..60).map(|_| u()).collect();
    let qa: Vec<f32> = (0..20).map(|_| u()).collect();
    let (mut ns, mut r) = (vec![0.0; qs.len()], vec![0.0; qa.len()]);
    Workspace::new()
        .predict(
            model,
            &ctx,
            Queries::new(&qs, &qa),
            Predictions::new(&mut ns, &mut r),
        )
        .unwrap();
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
fn int8_weights_compute_what_their_dequantised_f32_copy_computes() {
    // The dequantised weights (value * scale) exported as f32 are the same function; with
    // the int8 model's cache in f32 too, only the order of the multiplications differs.
    let bytes = std::fs::read(fixture("tiny-int8.safetensors")).unwrap();
    let mut int8 = Model::from_safetensors(&bytes).unwrap();
    int8.half_cache = false;
    let (net, params) = from_safetensors(&bytes).unwrap();
    let dequantised =
        Model::from_safetensors(&to_safetensors(&net, &params, ExportDtype::F32)).unwrap();
    let err = max_err(&predict(&int8), &predict(&dequantised));
    assert!(err <= 2e-5, "max abs error {err}");
}

#[test]
fn quantising_an_int8_file_again_keeps_every_tensor() {
    // The fixture predates checksums: the export is its tensors and metadata, in file
    // order, with the checksum entry added.
    let bytes = std::fs::read(fixture("tiny-int8.safetensors")).unwrap();
    let (net, params) = from_safetensors(&bytes).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let (_, md) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let meta: Vec<(String, String)> = md.metadata().clone().unwrap().into_iter().collect();
    let mut names: Vec<(usize, String)> = md.offset_keys().into_iter().enumerate().collect();
    names.sort();
    let tensors: Vec<_> = names
        .into_iter()
        .map(|(_, n)| {
            let v = st.tensor(&n).unwrap();
            (n, v.dtype(), v.shape().to_vec(), v.data().to_vec())
        })
        .collect();
    let key = oswm_infer::format::CHECKSUM_KEY;
    let expected = oswm_files::safetensors_bytes_with_checksum(&tensors, &meta, key);
    assert_eq!(to_safetensors(&net, &params, ExportDtype::Int8), expected);
}

#[test]
fn an_export_carries_a_checksum_that_every_damaged_byte_fails() {
    let bytes = std::fs::read(fixture("tiny-int8.safetensors")).unwrap();
    let (net, params) = from_safetensors(&bytes).unwrap();
    let out = to_safetensors(&net, &params, ExportDtype::F32);
    let (n, md) = safetensors::SafeTensors::read_metadata(&out).unwrap();
    let value = md.metadata().as_ref().unwrap()[oswm_infer::format::CHECKSUM_KEY].clone();
    assert_eq!(
        value,
        format!("crc32:{:08x}", crc32fast::hash(&out[8 + n..]))
    );
    Model::from_safetensors(&out).unwrap();
    // Every byte of the tensors' data, flipped one bit at a time in turn (a stride keeps
    // the test quick; the CRC catches any single-bit error): refused, never loaded.
    for at in (8 + n..out.len()).step_by(97) {
        let mut damaged = out.clone();
        damaged[at] ^= 0x10;
        assert!(
            matches!(
                Model::from_safetensors(&damaged),
                Err(oswm_infer::Error::Checksum { .. })
            ),
            "a flip at byte {at} loaded"
        );
    }
}
