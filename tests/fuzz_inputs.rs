//! Fuzzing the two text parsers of the command line (the weights have theirs in
//! `oswm-infer/tests/format.rs`): the context/query CSV reader and `env replay`'s JSON lines. Every
//! input either parses into something consistent or is an error; none panics, and no
//! answer holds a non-finite number. 4,000 CSV and 6,000 JSON inputs per run.

use oswm::commands::env::replay_line;
use oswm_lab::csv;
use proptest::prelude::*;
use serde_json::{json, Value};

const GOOD: &str = "s0,s1,a0,ns0,ns1,r\n0.5,-1,1,0.6,-0.9,1\n\n1e-3,2,0,1,2,0\n";

fn check_table(text: &str) {
    if let Ok(t) = csv::parse("fuzz.csv", text) {
        assert!(t.rows.iter().all(|r| r.len() == t.header.len()));
        assert!(t.rows.iter().flatten().all(|v| v.is_finite()));
        assert_eq!(t.lines.len(), t.rows.len());
        assert!(t.lines.windows(2).all(|w| w[0] < w[1]));
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn arbitrary_text_never_panics_the_csv_reader(text in ".{0,200}") {
        check_table(&text);
    }

    #[test]
    fn mutated_csv_never_panics_the_reader(
        edits in proptest::collection::vec((0usize..GOOD.len(), any::<char>()), 1..8)
    ) {
        let mut chars: Vec<char> = GOOD.chars().collect();
        for (at, c) in edits {
            let at = at.min(chars.len() - 1);
            chars[at] = c;
        }
        let text: String = chars.into_iter().collect();
        check_table(&text);
    }
}

fn number() -> impl Strategy<Value = Value> {
    prop_oneof![
        any::<f64>().prop_map(|v| json!(v)),
        (-1e3f64..1e3).prop_map(|v| json!(v)),
        any::<i64>().prop_map(|v| json!(v)),
        any::<u64>().prop_map(|v| json!(v)),
        Just(json!(1e308)),
        Just(json!(-1e308)),
        Just(Value::Null),
        ".{0,4}".prop_map(Value::String),
        Just(json!([1.0])),
    ]
}

fn line() -> impl Strategy<Value = Value> {
    (
        proptest::collection::vec(number(), 0..12),
        prop_oneof![
            number(),
            proptest::collection::vec(number(), 0..4).prop_map(Value::Array)
        ],
        prop_oneof![any::<u64>().prop_map(|t| json!(t)), number()],
        any::<bool>(),
    )
        .prop_map(|(state, action, t, drop_t)| {
            let mut v = json!({ "state": state, "action": action, "t": t });
            if drop_t {
                v.as_object_mut().unwrap().remove("t");
            }
            v
        })
}

fn all_finite(v: &Value) -> bool {
    match v {
        Value::Null => false,
        Value::Array(a) => a.iter().all(all_finite),
        Value::Object(o) => o.values().all(all_finite),
        Value::Number(n) => n.as_f64().is_some_and(f64::is_finite),
        _ => true,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn env_replay_answers_finite_numbers_or_an_error(v in line()) {
        for name in oswm_env::NAMES {
            let mut env = oswm_env::make(name).unwrap();
            if let Ok(out) = replay_line(env.as_mut(), &v) {
                prop_assert!(all_finite(&out), "{name}: {v} -> {out}");
            }
        }
    }
}

#[test]
fn a_huge_state_is_an_error_not_null() {
    let mut env = oswm_env::make("CartPole-v0").unwrap();
    let v = json!({"state": [1e308, 1e308, 0.0, 0.0], "action": 1, "t": 0});
    let r = replay_line(env.as_mut(), &v);
    assert!(r.is_err(), "{r:?}");
}
