//! `oswm train` killed (SIGKILL) at many instants: after every kill `--resume` carries on,
//! and the run ends with the same bytes as one that was never interrupted, with no
//! temporary file left. The run checkpoints after every step, so the kills land inside
//! the checkpoint's writes and between its files too.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

const CONFIG: &str = r#"seed = 2
steps = 60
batch_size = 2
eval_every = 5
val_batch_size = 2
checkpoint_every = 1
[model]
emsize = 16
nhead = 2
nlayers = 1
nhid = 16
encoder = { width = 8, depth = 1, activation = "gelu", bias = true, residual = true }
decoder = { width = 8, depth = 1, activation = "sigmoid", bias = false, residual = true }
[prior]
seq_len = 41
"#;

const OUTPUTS: [&str; 5] = [
    "checkpoint.safetensors",
    "model.safetensors",
    "loss.csv",
    "loss.png",
    "config.toml",
];

fn train(config: &Path, run: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_oswm"));
    c.args(["train", "--config"])
        .arg(config)
        .arg("--out")
        .arg(run)
        .arg("--resume")
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    c
}

#[test]
fn a_run_killed_at_many_instants_resumes_to_the_same_bytes() {
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    let config = dir.join("c.toml");
    std::fs::write(&config, CONFIG).unwrap();

    let whole = dir.join("whole");
    assert!(train(&config, &whole).status().unwrap().success());

    let killed = dir.join("killed");
    // Kill delays from a fixed LCG, 2..=40 ms after the start (start-up included).
    let mut lcg: u64 = 12345;
    let mut kills = 0;
    for _ in 0..60 {
        lcg = lcg
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let delay = 2 + (lcg >> 33) % 39;
        let mut child = train(&config, &killed).spawn().unwrap();
        std::thread::sleep(Duration::from_millis(delay));
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap();
            kills += 1;
        }
        child.wait().unwrap();
    }
    assert!(
        kills >= 30,
        "only {kills} runs were still going when killed"
    );
    let done = train(&config, &killed).status().unwrap();
    assert!(done.success(), "the resume after {kills} kills failed");
    for name in OUTPUTS {
        let a = std::fs::read(whole.join(name)).unwrap();
        let b = std::fs::read(killed.join(name)).unwrap();
        assert!(a == b, "{name} differs after {kills} kills");
    }
    let mut left: Vec<String> = std::fs::read_dir(&killed)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    // The outputs and the run's lock file (its lock went with the killed process).
    let mut want: Vec<String> = OUTPUTS.iter().map(|s| s.to_string()).collect();
    want.push("train.lock".into());
    want.sort();
    assert_eq!(left, want, "files other than the run's outputs are left");
}
