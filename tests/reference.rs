//! `oswm convert --from-reference`: the fixture model renamed as the reference
//! (automl/oswm) names its state dict converts back to the same model.

use oswm_files::safetensors_bytes;
use safetensors::Dtype;
use std::path::Path;
use std::process::Command;

/// The reference's name for one of ours, written from docs/design.md §9 independently of the
/// converter.
fn reference_name(ours: &str) -> String {
    if let Some(rest) = ours.strip_prefix("transformer.layers.") {
        return format!("transformer_encoder.layers.{rest}");
    }
    let table = [
        ("encoder_x.state.", "encoder.", "1"),
        ("encoder_x.action.", "encoder.", "2"),
        ("encoder_y.state.", "y_encoder.", "1"),
        ("encoder_y.reward.", "y_encoder.", "2"),
        ("decoder.state.", "decoder_dict.standard.", "1"),
        ("decoder.reward.", "decoder_dict.standard.", "2"),
    ];
    for (ours_prefix, theirs, n) in table {
        if let Some(rest) = ours.strip_prefix(ours_prefix) {
            let (module, param) = rest.rsplit_once('.').unwrap();
            let module = match module {
                "input" => format!("in_lin_{n}"),
                "output" => format!("out_lin_{n}"),
                hidden => format!(
                    "layer_list_{n}.{}.0",
                    hidden.strip_prefix("hidden.").unwrap()
                ),
            };
            return format!("{theirs}{module}.{param}");
        }
    }
    panic!("no reference name for {ours}")
}

type Tensors = Vec<(String, Dtype, Vec<usize>, Vec<u8>)>;

/// The fixture's tensors under the reference's names, without metadata (a state dict
/// has none).
fn reference_state_dict() -> Tensors {
    let bytes = std::fs::read(fixture("tiny.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    st.names()
        .into_iter()
        .map(|n| {
            let v = st.tensor(n).unwrap();
            (
                reference_name(n),
                v.dtype(),
                v.shape().to_vec(),
                v.data().to_vec(),
            )
        })
        .collect()
}

fn fixture(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

fn convert(tensors: &Tensors, nhead: usize) -> Result<Vec<u8>, String> {
    oswm_train::reference::from_reference(&safetensors_bytes(tensors, &[]), nhead)
        .map_err(|e| e.to_string())
}

#[test]
fn a_renamed_fixture_converts_to_the_same_model() {
    let out = convert(&reference_state_dict(), 2).unwrap();
    let ours = std::fs::read(fixture("tiny.safetensors")).unwrap();
    let (a, b) = (
        safetensors::SafeTensors::deserialize(&out).unwrap(),
        safetensors::SafeTensors::deserialize(&ours).unwrap(),
    );
    assert_eq!(a.len(), b.len());
    for name in b.names() {
        assert_eq!(
            a.tensor(name).unwrap().data(),
            b.tensor(name).unwrap().data(),
            "{name}"
        );
    }
    let (m1, m2) = (
        oswm_infer::Model::from_safetensors(&out).unwrap(),
        oswm_infer::Model::from_safetensors(&ours).unwrap(),
    );
    assert_eq!(m1.config, m2.config);
}

#[test]
fn what_does_not_fit_is_refused_by_name() {
    let mut t = reference_state_dict();
    t.push(("criterion.borders".into(), Dtype::F32, vec![2], vec![0; 8]));
    assert!(convert(&t, 2)
        .unwrap_err()
        .contains("unknown tensor `criterion.borders`"));
    let mut t = reference_state_dict();
    let i = t
        .iter()
        .position(|x| x.0 == "encoder.out_lin_2.weight")
        .unwrap();
    t.remove(i);
    assert!(convert(&t, 2)
        .unwrap_err()
        .contains("encoder_x.action.output.weight"));
    let err = convert(&reference_state_dict(), 5).unwrap_err();
    assert!(err.contains("no valid configuration"), "{err}");
    let mut t = reference_state_dict();
    let i = t
        .iter()
        .position(|x| x.0 == "transformer_encoder.layers.1.linear2.weight")
        .unwrap();
    t[i].2 = vec![t[i].2[1], t[i].2[0]];
    let err = convert(&t, 2).unwrap_err();
    assert!(
        err.contains("linear2.weight") && err.contains("shape"),
        "{err}"
    );
}

#[test]
fn the_cli_converts_and_predicts() {
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    let state = dir.join("state.safetensors");
    std::fs::write(&state, safetensors_bytes(&reference_state_dict(), &[])).unwrap();
    let out = dir.join("m.safetensors");
    let bin = env!("CARGO_BIN_EXE_oswm");
    let o = Command::new(bin)
        .args(["convert", "--nhead", "2", "--from-reference"])
        .arg(&state)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let predict = |model: &Path| {
        let o = Command::new(bin)
            .args(["predict", "--model"])
            .arg(model)
            .arg("--context")
            .arg(fixture("context.csv"))
            .arg("--queries")
            .arg(fixture("queries.csv"))
            .output()
            .unwrap();
        assert!(o.status.success());
        o.stdout
    };
    assert_eq!(predict(&out), predict(&fixture("tiny.safetensors")));
    let o = Command::new(bin)
        .args(["convert", "--from-reference"])
        .arg(fixture("context.csv"))
        .arg("--out")
        .arg(dir.join("x.safetensors"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(!dir.join("x.safetensors").exists());
}
