//! `oswm solve` and `oswm experiment table1` end to end at a small scale.

use std::process::Command;

fn oswm(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_oswm"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn solve_runs_the_loop_and_reports_a_test_return() {
    let o = oswm(&[
        "solve",
        "SimpleEnv",
        "--model",
        "fixtures/tiny.safetensors",
        "--steps",
        "300",
        "--seed",
        "3",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("real return over 100 test episodes"), "{s}");
    let o = oswm(&["solve", "Nope-v0", "--model", "fixtures/tiny.safetensors"]);
    assert_eq!(o.status.code(), Some(1));
}

#[test]
fn table1_writes_a_table_with_the_paper_beside_it() {
    let dir = std::env::temp_dir().join(format!("oswm-t1-{}", std::process::id()));
    let o = oswm(&[
        "experiment",
        "table1",
        "--model",
        "fixtures/tiny.safetensors",
        "--envs",
        "GridWorld",
        "--seeds",
        "0,1",
        "--steps",
        "200",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(dir.join("table1.md")).unwrap();
    assert!(
        md.contains("| GridWorld |") && md.contains("5.2 ± 0.0 | 5.2 ± 0.0 | -14.2 ± 0.3"),
        "{md}"
    );
    assert!(dir.join("table1_GridWorld.png").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
