//! The loader against malformed files: every case is a typed error, none panics.

use oswm_files::safetensors_bytes;
use oswm_infer::{Error, Model};
use proptest::prelude::*;
use safetensors::Dtype;

fn fixture_bytes() -> Vec<u8> {
    std::fs::read(support::fixture("tiny.safetensors")).unwrap()
}

mod support;
use support::Parts;

/// The fixture's tensors and metadata, to rebuild altered files from.
fn parts() -> Parts {
    support::parts_of("fixtures/tiny.safetensors")
}

fn load(p: &Parts) -> Result<Model, Error> {
    Model::from_safetensors(&safetensors_bytes(&p.0, &p.1))
}

#[test]
fn the_rebuilt_fixture_loads() {
    load(&parts()).unwrap();
}

#[test]
fn truncated_files_fail() {
    let b = fixture_bytes();
    for cut in [0, 4, 8, 20, b.len() / 2, b.len() - 1] {
        assert!(
            matches!(Model::from_safetensors(&b[..cut]), Err(Error::Format(_))),
            "cut at {cut}"
        );
    }
}

#[test]
fn header_length_past_the_end_fails() {
    let mut b = fixture_bytes();
    let twice = (b.len() as u64 * 2).to_le_bytes();
    b[..8].copy_from_slice(&twice);
    assert!(matches!(Model::from_safetensors(&b), Err(Error::Format(_))));
    b[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    assert!(matches!(Model::from_safetensors(&b), Err(Error::Format(_))));
}

#[test]
fn bad_header_json_fails() {
    let mut b = fixture_bytes();
    b[8] = b'[';
    assert!(matches!(Model::from_safetensors(&b), Err(Error::Format(_))));
    b[8] = 0xff;
    assert!(matches!(Model::from_safetensors(&b), Err(Error::Format(_))));
}

#[test]
fn offsets_out_of_range_or_overlapping_fail() {
    let b = fixture_bytes();
    let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&b[8..8 + n]).unwrap().to_string();
    // Overlap: make the second tensor start where the first starts.
    let first_end = header.find("\"data_offsets\":[0,").unwrap();
    let tail = &header[first_end + 18..];
    let end: usize = tail[..tail.find(']').unwrap()].parse().unwrap();
    let overlapped = header.replacen(
        &format!("\"data_offsets\":[{end},"),
        "\"data_offsets\":[0,",
        1,
    );
    for h in [
        overlapped,
        header.replacen("\"data_offsets\":[0,", "\"data_offsets\":[999999999,", 1),
    ] {
        let mut h = h;
        while h.len() < n {
            h.push(' ');
        }
        let mut nb = (h.len() as u64).to_le_bytes().to_vec();
        nb.extend_from_slice(h.as_bytes());
        nb.extend_from_slice(&b[8 + n..]);
        assert!(matches!(
            Model::from_safetensors(&nb),
            Err(Error::Format(_))
        ));
    }
}

#[test]
fn missing_and_unexpected_tensors_fail() {
    let mut p = parts();
    let removed = p.0.remove(3);
    assert_eq!(
        load(&p).unwrap_err(),
        Error::MissingTensor(removed.0.clone())
    );
    let mut p = parts();
    p.0.push(("extra.weight".into(), Dtype::F32, vec![1], vec![0; 4]));
    assert_eq!(
        load(&p).unwrap_err(),
        Error::UnexpectedTensor("extra.weight".into())
    );
}

#[test]
fn wrong_shapes_and_dtypes_fail() {
    let mut p = parts();
    let t = &mut p.0[0];
    let n: usize = t.2.iter().product();
    t.2 = vec![n];
    assert!(matches!(load(&p).unwrap_err(), Error::WrongShape { .. }));
    let mut p = parts();
    p.0[0].1 = Dtype::F64;
    let len = p.0[0].3.len();
    p.0[0].3.extend(vec![0u8; len]);
    assert!(matches!(
        load(&p).unwrap_err(),
        Error::UnsupportedDtype { .. }
    ));
    let mut p = parts();
    p.0[0].3[0..4].copy_from_slice(&f32::NAN.to_le_bytes());
    assert!(matches!(load(&p).unwrap_err(), Error::NonFiniteWeight(_)));
}

#[test]
fn missing_bad_and_inconsistent_metadata_fail() {
    let edit = |key: &str, value: Option<&str>| {
        let mut p = parts();
        p.1.retain(|(k, _)| k != key);
        if let Some(v) = value {
            p.1.push((key.into(), v.into()));
        }
        load(&p).unwrap_err()
    };
    assert_eq!(
        edit("oswm.nhead", None),
        Error::MissingMetadata("oswm.nhead")
    );
    assert!(matches!(
        edit("oswm.nhead", Some("two")),
        Error::BadMetadata { .. }
    ));
    assert!(matches!(
        edit("oswm.nhead", Some("3")),
        Error::InconsistentConfig(_)
    ));
    assert!(matches!(
        edit("oswm.emsize", Some("18")),
        Error::InconsistentConfig(_)
    ));
    assert!(matches!(
        edit("oswm.format_version", Some("99")),
        Error::UnsupportedVersion(_)
    ));
    assert!(matches!(
        edit("oswm.encoder_activation", Some("swish")),
        Error::BadMetadata { .. }
    ));
    // A consistent config that does not match the tensors: shapes are wrong.
    assert!(matches!(
        edit("oswm.nhid", Some("32")),
        Error::WrongShape { .. }
    ));
    assert!(matches!(
        edit("oswm.emsize", Some("1000000")),
        Error::InconsistentConfig(_)
    ));
    // Numbers are digits only, as the writer writes them.
    for lenient in ["+4", " 4", "4 ", "0x4", "", "4.0"] {
        assert_eq!(
            edit("oswm.nhead", Some(lenient)),
            Error::BadMetadata {
                key: "oswm.nhead",
                value: lenient.to_string()
            },
            "{lenient:?}"
        );
    }
    // A version-2 file must say what it predicts; only version 1 predates the key.
    assert_eq!(
        edit("oswm.target", None),
        Error::MissingMetadata("oswm.target")
    );
}

#[test]
fn an_unaligned_buffer_loads() {
    let b = fixture_bytes();
    let mut shifted = vec![0u8; b.len() + 1];
    shifted[1..].copy_from_slice(&b);
    let a = Model::from_safetensors(&b).unwrap();
    let m = Model::from_safetensors(&shifted[1..]).unwrap();
    assert_eq!(a.layers[0].q_proj.weight, m.layers[0].q_proj.weight);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        prop_assert!(Model::from_safetensors(&bytes).is_err());
    }

    #[test]
    fn mutated_fixtures_never_panic(
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in any::<prop::sample::Index>(),
        truncate in any::<bool>(),
    ) {
        let mut b = fixture_bytes();
        // Mutations concentrate on the header, where the parser does its work.
        let n = 8 + u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
        for (i, v) in &edits {
            let at = i.index(n);
            b[at] = *v;
        }
        if truncate {
            b.truncate(cut.index(b.len()));
        }
        let _ = Model::from_safetensors(&b);
    }

    #[test]
    fn mutated_weights_load_or_fail_cleanly(at in any::<prop::sample::Index>(), v in any::<u8>()) {
        let mut b = fixture_bytes();
        let n = 8 + u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
        let i = n + at.index(b.len() - n);
        b[i] = v;
        match Model::from_safetensors(&b) {
            Ok(_) | Err(Error::NonFiniteWeight(_)) => {}
            Err(e) => prop_assert!(false, "unexpected error {e}"),
        }
    }
}

fn set_meta(p: &mut Parts, key: &str, value: Option<&str>) {
    p.1.retain(|(k, _)| k != key);
    if let Some(v) = value {
        p.1.push((key.to_string(), v.to_string()));
    }
}

#[test]
fn the_target_key_is_read_and_checked() {
    use oswm_infer::Target;
    let mut p = parts();
    set_meta(&mut p, "oswm.target", Some("delta"));
    assert_eq!(load(&p).unwrap().config.target, Target::Delta);
    set_meta(&mut p, "oswm.target", Some("next_state"));
    assert_eq!(load(&p).unwrap().config.target, Target::NextState);
    // A version-2 file without the key is refused, not read as next-state.
    set_meta(&mut p, "oswm.target", None);
    assert_eq!(load(&p).unwrap_err(), Error::MissingMetadata("oswm.target"));
    set_meta(&mut p, "oswm.target", Some("residual"));
    assert!(matches!(
        load(&p),
        Err(Error::BadMetadata {
            key: "oswm.target",
            ..
        })
    ));
    // Version 1 predates the key: a file that says version 1 and names a target lies.
    set_meta(&mut p, "oswm.format_version", Some("1"));
    set_meta(&mut p, "oswm.target", Some("delta"));
    assert!(matches!(
        load(&p),
        Err(Error::BadMetadata {
            key: "oswm.target",
            ..
        })
    ));
    set_meta(&mut p, "oswm.target", None);
    assert_eq!(load(&p).unwrap().config.target, Target::NextState);
    // Version 3 (int8 weights allowed) reads float files too; 4 is unknown.
    set_meta(&mut p, "oswm.format_version", Some("3"));
    set_meta(&mut p, "oswm.target", Some("next_state"));
    assert_eq!(load(&p).unwrap().config.target, Target::NextState);
    set_meta(&mut p, "oswm.format_version", Some("4"));
    assert!(matches!(load(&p), Err(Error::UnsupportedVersion(_))));
}

/// The fixture with its header text changed by `edit` (the length prefix follows).
fn with_header(edit: impl Fn(&str) -> String) -> Vec<u8> {
    let b = fixture_bytes();
    let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&b[8..8 + n]).unwrap();
    let new = edit(header);
    assert_ne!(new, header, "the edit changed nothing");
    let mut out = (new.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(new.as_bytes());
    out.extend_from_slice(&b[8 + n..]);
    out
}

#[test]
fn a_header_naming_a_tensor_or_a_metadata_key_twice_fails() {
    let dup_meta = with_header(|h| {
        let at = h.find("\"oswm.emsize\"").unwrap();
        format!("{}\"oswm.emsize\":\"32\",{}", &h[..at], &h[at..])
    });
    match Model::from_safetensors(&dup_meta) {
        Err(Error::Format(m)) => assert!(m.contains("oswm.emsize"), "{m}"),
        other => panic!("duplicate metadata key accepted: {:?}", other.map(|_| ())),
    }
    let dup_tensor = with_header(|h| {
        let key = "\"decoder.state.output.weight\":";
        let at = h.find(key).unwrap();
        let end = at + h[at..].find('}').unwrap() + 1;
        format!("{},{}{}", &h[..end], &h[at..end], &h[end..])
    });
    match Model::from_safetensors(&dup_tensor) {
        Err(Error::Format(m)) => assert!(m.contains("decoder.state.output.weight"), "{m}"),
        other => panic!("duplicate tensor accepted: {:?}", other.map(|_| ())),
    }
    // The same edit with a new key loads: the duplication is what is refused.
    let other_key = with_header(|h| {
        let at = h.find("\"oswm.emsize\"").unwrap();
        format!("{}\"oswm.note\":\"32\",{}", &h[..at], &h[at..])
    });
    Model::from_safetensors(&other_key).unwrap();
}
