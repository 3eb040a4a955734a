//! `oswm solve` and `oswm experiment table1` end to end at a small scale.

use std::process::Command;

#[path = "support/cli.rs"]
mod cli;
use cli::oswm;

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
    let o = oswm(&[
        "solve",
        "Reacher-v4",
        "--model",
        "fixtures/tiny.safetensors",
        "--steps",
        "200",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).starts_with("Reacher-v4 seed 0:"));
    let o = oswm(&["solve", "Nope-v0", "--model", "fixtures/tiny.safetensors"]);
    assert_eq!(o.status.code(), Some(1));
}

/// The return after `s` in "`s` N": the first number there.
fn number_after(line: &str, s: &str) -> f64 {
    let rest = &line[line.find(s).unwrap_or_else(|| panic!("{s} in {line}")) + s.len()..];
    let n: String = rest
        .trim_start()
        .chars()
        .take_while(|c| c.is_ascii_digit() || *c == '.' || *c == '-')
        .collect();
    n.parse()
        .unwrap_or_else(|_| panic!("a number after {s} in {line}"))
}

#[test]
fn solve_tests_the_last_checkpoint_too() {
    // One evaluation, at the last step: the best checkpoint is the last one, and both
    // are tested on the same 100 episodes.
    let args = [
        "solve",
        "CartPole-v0",
        "--model",
        "fixtures/tiny.safetensors",
        "--steps",
        "256",
        "--eval-every",
        "256",
    ];
    let o = oswm(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = String::from_utf8_lossy(&o.stdout).to_string();
    let best = number_after(&s, "100 test episodes:");
    let last = number_after(&s, "the last checkpoint:");
    assert_eq!(best, last, "{s}");
    // Evaluated at steps 128 and 256: the line still names both.
    let mut two = args;
    two[7] = "128";
    let o = oswm(&two);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(number_after(&s, "the last checkpoint:") > 0.0, "{s}");
}

#[test]
fn table1_writes_a_table_with_the_paper_beside_it() {
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    let o = oswm(&[
        "experiment",
        "table1",
        "--model",
        "fixtures/tiny.safetensors",
        "--envs",
        "GridWorld,Reacher-v4",
        "--seeds",
        "0,1",
        "--steps",
        "200",
        "--mpc-episodes",
        "1",
        "--anneal-lr",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(dir.join("table1.md")).unwrap();
    assert!(
        md.contains("decays its learning rate linearly to 0"),
        "{md}"
    );
    // The OSWM-MPC columns for the model's reward and the known cost (written for every
    // environment, GridWorld's its own reward of the cell) are filled, the MLP-ensemble
    // one needs --mlp-ensemble.
    let row = md.lines().find(|l| l.starts_with("| GridWorld |")).unwrap();
    let cells: Vec<&str> = row.split('|').map(str::trim).collect();
    assert!(
        cells[5].ends_with("ms/step)") && cells[6].ends_with("ms/step)") && cells[7] == "-",
        "{row}"
    );
    // Both OSWM-PPO columns are measured returns.
    assert!(
        cells[2].contains(" ± ") && cells[3].contains(" ± "),
        "{row}"
    );
    assert!(
        md.contains("OSWM-MPC / MLP-ensemble-MPC: `oswm plan`"),
        "{md}"
    );
    // The last three columns are the paper's (constants); the others are measured here.
    assert!(
        row.ends_with("| 5.2 ± 0.0 | 5.2 ± 0.0 | -14.2 ± 0.3 |"),
        "{row}"
    );
    let reacher = md
        .lines()
        .find(|l| l.starts_with("| Reacher-v4 |"))
        .unwrap();
    assert!(
        reacher.ends_with("| -10.2 ± 0.9 | -4.6 ± 0.3 | -42.8 ± 0.3 |"),
        "{reacher}"
    );
    let cells: Vec<&str> = reacher.split('|').map(str::trim).collect();
    assert!(
        cells[5].ends_with("ms/step)") && cells[6].ends_with("ms/step)"),
        "{reacher}"
    );
    // Random actions, measured over 100 episodes per seed: near the paper's figure but not
    // a copy of it (a std of exactly 0.3 over two seeds would be).
    for (line, paper) in [(row, -14.2), (reacher, -42.8)] {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        let (mean, std) = cells[10].split_once(" ± ").unwrap();
        let (mean, std): (f64, f64) = (mean.parse().unwrap(), std.parse().unwrap());
        assert!((mean - paper).abs() < 3.0 && std.is_finite(), "{line}");
        assert_ne!(
            cells[10], cells[13],
            "the random column is the paper's: {line}"
        );
        // The OSWM-PPO and PPO columns (best and last checkpoints) are measured returns
        // in the environment's range.
        for c in [cells[2], cells[3], cells[8], cells[9]] {
            let m: f64 = c.split_once(" ± ").unwrap().0.parse().unwrap();
            assert!(m.is_finite() && m <= 10.0, "{line}");
        }
    }
    assert!(dir.join("table1_GridWorld.png").exists());
    assert!(dir.join("table1_Reacher-v4.png").exists());
}

#[test]
fn proxy_loss_trains_saves_and_reuses_an_expert() {
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    let experts = dir.join("experts");
    let args = |out: &str| {
        vec![
            "experiment".to_string(),
            "proxy-loss".into(),
            "--model".into(),
            "fixtures/tiny.safetensors".into(),
            "--envs".into(),
            "GridWorld".into(),
            "--experts".into(),
            experts.to_str().unwrap().into(),
            "--expert-steps".into(),
            "2048".into(),
            "--ensemble".into(),
            "0".into(),
            "--out".into(),
            dir.join(out).to_str().unwrap().into(),
        ]
    };
    let o = Command::new(env!("CARGO_BIN_EXE_oswm"))
        .args(args("a"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("trained expert for GridWorld"));
    let md = std::fs::read_to_string(dir.join("a/proxy_loss.md")).unwrap();
    assert!(md.contains("| GridWorld |"), "{md}");
    // No ensemble fitted: its cells say so, not NaN.
    let row = md.lines().find(|l| l.starts_with("| GridWorld |")).unwrap();
    assert!(row.contains(" / -") && !row.contains("NaN /"), "{row}");
    assert!(
        md.contains("![GridWorld](proxy_loss_GridWorld.png)"),
        "{md}"
    );
    assert!(dir.join("a/proxy_loss_GridWorld.png").exists());
    let o = Command::new(env!("CARGO_BIN_EXE_oswm"))
        .args(args("b"))
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(
        !String::from_utf8_lossy(&o.stderr).contains("trained expert"),
        "the saved expert is reused"
    );
    let table = |md: &str| -> Vec<String> {
        md.lines()
            .filter(|l| l.starts_with('|'))
            .map(String::from)
            .collect()
    };
    assert_eq!(
        table(&md),
        table(&std::fs::read_to_string(dir.join("b/proxy_loss.md")).unwrap()),
        "same seed, same table"
    );
    let policy =
        oswm_lab::expert::load(&experts.join("GridWorld.safetensors"), "GridWorld").unwrap();
    assert!(oswm_lab::expert::load(&experts.join("GridWorld.safetensors"), "CartPole-v0").is_err());
    let tmp = dir.join("copy.safetensors");
    oswm_lab::expert::save(&policy, "GridWorld", &tmp).unwrap();
    assert_eq!(oswm_lab::expert::load(&tmp, "GridWorld").unwrap(), policy);
}

#[test]
fn reward_map_draws_every_environment() {
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    let o = oswm(&[
        "experiment",
        "reward-map",
        "--model",
        "fixtures/tiny.safetensors",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for e in ["GridWorld", "CartPole-v0", "Pendulum-v1"] {
        assert!(dir.join(format!("reward_map_{e}.png")).exists(), "{e}");
        assert!(String::from_utf8_lossy(&o.stdout).contains(e));
    }
    let md = std::fs::read_to_string(dir.join("reward_map.md")).unwrap();
    assert!(
        md.contains("![Pendulum-v1](reward_map_Pendulum-v1.png)"),
        "{md}"
    );
    let o = oswm(&[
        "experiment",
        "reward-map",
        "--model",
        "fixtures/tiny.safetensors",
        "--envs",
        "SimpleEnv",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
}

/// `--finetune` reaches the experiments: the reward map's model is fine-tuned on its
/// context first (a couple of steps of the fixture model here).
#[test]
fn reward_map_takes_the_finetune_flags() {
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    let o = oswm(&[
        "experiment",
        "reward-map",
        "--model",
        "fixtures/tiny.safetensors",
        "--envs",
        "GridWorld",
        "--finetune",
        "--finetune-steps",
        "2",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("GridWorld: fine-tuned 2 steps"), "{err}");
    assert!(dir.join("reward_map_GridWorld.png").exists());
}

#[test]
fn context_size_writes_a_table_and_a_plot_per_environment() {
    // Removed when the test ends, passing or failing.
    let dir_tmp = tempfile::tempdir().unwrap();
    let dir = dir_tmp.path().to_path_buf();
    // The fixture model on SimpleEnv at 20 and 80 transitions, no ensemble, under
    // `baseline` (None: the model's own, none).
    let context_size = |baseline: Option<&str>| {
        let mut args = vec![
            "experiment",
            "context-size",
            "--model",
            "fixtures/tiny.safetensors",
            "--envs",
            "SimpleEnv",
            "--sizes",
            "20,80",
            "--ensemble",
            "0",
            "--out",
            dir.to_str().unwrap(),
        ];
        if let Some(b) = baseline {
            args.extend_from_slice(&["--baseline", b]);
        }
        let o = oswm(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    context_size(None);
    let md = std::fs::read_to_string(dir.join("context_size.md")).unwrap();
    // One row per size, OSWM and least squares measured, the fine-tuning columns empty.
    for n in ["20", "80"] {
        let row = md
            .lines()
            .find(|l| l.starts_with(&format!("| SimpleEnv | {n} |")))
            .unwrap_or_else(|| panic!("no row for {n}: {md}"));
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        assert!(
            cells[3].parse::<f64>().is_ok() && cells[5].parse::<f64>().is_ok(),
            "{row}"
        );
        assert_eq!(cells[4], "-", "{row}");
        // No ensemble fitted, so no fitting time (not NaN); the fixture model has no
        // baseline, and the last column says so.
        assert_eq!(cells[10], "-", "{row}");
        assert_eq!(cells[11], "none", "{row}");
    }
    // Per term (SimpleEnv's one state dim, then the reward): their mean is the main
    // table's OSWM cell; no ensemble row without an ensemble.
    let main_row = md
        .lines()
        .find(|l| l.starts_with("| SimpleEnv | 80 |"))
        .unwrap();
    let oswm_cell: f64 = main_row.split('|').nth(3).unwrap().trim().parse().unwrap();
    let terms_row = md
        .lines()
        .find(|l| l.starts_with("| SimpleEnv | 80 | OSWM |"))
        .unwrap_or_else(|| panic!("no per-term row: {md}"));
    let terms: Vec<f64> = terms_row
        .split('|')
        .nth(4)
        .unwrap()
        .split('/')
        .map(|v| v.trim().parse().unwrap())
        .collect();
    assert_eq!(terms.len(), 2, "{terms_row}");
    let mean = terms.iter().sum::<f64>() / 2.0;
    assert!(
        (mean - oswm_cell).abs() <= 2e-3 * oswm_cell,
        "{terms_row} vs {main_row}"
    );
    assert!(!md.contains("| SimpleEnv | 80 | MLP ensemble"), "{md}");
    assert!(
        md.contains("oswm experiment context-size --baseline none --envs SimpleEnv --sizes 20,80")
    );
    assert!(dir.join("context_size_SimpleEnv.png").exists());
    // A fixed baseline writes no auto scores; `auto` writes what it chose by, a line per
    // held-out block and output (the state, then `r`), every error a number: at 20
    // transitions (one episode) 5 blocks of rows, at 80 (several episodes) up to 5
    // blocks of whole episodes.
    assert!(!dir.join("auto_scores.csv").exists());
    context_size(Some("auto"));
    let csv = std::fs::read_to_string(dir.join("auto_scores.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("env,context,block,rows,output,none,linear,quadratic,mixture")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    for n in ["20", "80"] {
        let of_n: Vec<_> = rows.iter().filter(|r| r[1] == n).collect();
        let blocks = of_n.len() / 2;
        assert!(
            (2..=5).contains(&blocks) && of_n.len() == 2 * blocks,
            "{csv}"
        );
        if n == "20" {
            assert_eq!(blocks, 5, "{csv}");
        }
        let numbered: Vec<String> = (0..blocks)
            .flat_map(|k| [k.to_string(), k.to_string()])
            .collect();
        assert_eq!(
            of_n.iter().map(|r| r[2]).collect::<Vec<_>>(),
            numbered,
            "{csv}"
        );
        assert!(
            of_n.iter().all(|r| r[0] == "SimpleEnv" && r.len() == 9),
            "{csv}"
        );
        assert_eq!(
            of_n.iter().map(|r| r[4]).collect::<Vec<_>>(),
            ["0", "r"].repeat(blocks),
            "{csv}"
        );
        for r in &of_n {
            assert!(r[5..8].iter().all(|v| v.parse::<f64>().is_ok()), "{csv}");
        }
    }
    let o = oswm(&[
        "experiment",
        "context-size",
        "--sizes",
        "5",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
}

/// One quick episode of `oswm plan SimpleEnv` in the tiny fixture model (a small plan),
/// with `flags` after.
fn plan_simple_env(flags: &[&str]) -> std::process::Output {
    let mut args = vec![
        "plan",
        "SimpleEnv",
        "--model",
        "fixtures/tiny.safetensors",
        "--episodes",
        "1",
        "--population",
        "8",
        "--iterations",
        "1",
    ];
    args.extend_from_slice(flags);
    oswm(&args)
}

#[test]
fn plan_with_no_flags_takes_the_environments_defaults() {
    // The planner, horizon, population, iterations and objective of each environment's
    // protocol row when none is given (the true dynamics: no model file, quick); a flag overrides.
    for env in ["Pendulum-v1", "GridWorld"] {
        let d = oswm_lab::protocol::plan_defaults(env);
        let o = oswm(&["plan", env, "--world-model", "true", "--episodes", "1"]);
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let settings = format!(
            "{} H={} P={} I={}",
            d.method.name(),
            d.horizon,
            d.population,
            d.iterations
        );
        assert!(out.contains(&settings), "{env}: {out}");
        assert!(
            out.contains(&format!("{:?} objective", d.objective)),
            "{env}: {out}"
        );
        // Neither row corrects the model's steps; SimpleEnv's does (below).
        assert!(!out.contains("correction"), "{env}: {out}");
    }
    let o = oswm(&[
        "plan",
        "Pendulum-v1",
        "--world-model",
        "true",
        "--episodes",
        "1",
        "--horizon",
        "3",
        "--population",
        "8",
        "--iterations",
        "1",
        "--objective",
        "model",
        "--planner",
        "cem",
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("cem H=3 P=8 I=1") && out.contains("Model objective"),
        "{out}"
    );
    // An environment whose row names a baseline plans under it in place of the model's
    // (the fixture's is none); `--baseline` overrides the row.
    let d = oswm_lab::protocol::plan_defaults("SimpleEnv");
    let named = d
        .known
        .baseline
        .expect("SimpleEnv's row names a baseline")
        .name();
    for (flags, expected) in [(&[][..], named), (&["--baseline", "linear"][..], "linear")] {
        // The row fine-tunes too: two steps, so that the test stays quick.
        let o = plan_simple_env(&[&["--finetune-steps", "2"], flags].concat());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{err}");
        assert!(
            err.contains(&format!(
                "encoded with the {expected} baseline ({expected})"
            )),
            "{flags:?}: {err}"
        );
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(
            out.contains(&format!(" correction={} ", d.correction)),
            "{flags:?}: {out}"
        );
        assert!(
            d.known.finetune.is_some() && out.contains(" in fine-tuned OSWM,"),
            "{out}"
        );
        // A step count other than the engine's is named on the line, as any setting.
        assert!(
            out.contains(&format!(" finetune-steps=2 baseline={expected} in ")),
            "{out}"
        );
        assert!(err.contains("fine-tuned 2 steps"), "{err}");
    }
    // The row fine-tunes OSWM only: the true dynamics (and the MLP ensemble, the same
    // test of the world model, too slow to fit here) plan with nothing to tune.
    let o = plan_simple_env(&["--world-model", "true"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // `--no-finetune` plans in the model as it is; elsewhere it is refused.
    let o = plan_simple_env(&["--no-finetune"]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && out.contains(" in OSWM,"), "{out}");
    let o = oswm(&["solve", "CartPole-v0", "--no-finetune"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--no-finetune is `oswm plan`'s"));
    // The baseline follows the objective: CartPole-v0's row names one for the model's
    // reward apart from the known cost's (the fixture's own is none).
    let d = oswm_lab::protocol::plan_defaults("CartPole-v0");
    assert_ne!(d.known.baseline, d.model_reward.baseline);
    for (objective, mode) in [
        ("known", d.known.baseline),
        ("model", d.model_reward.baseline),
    ] {
        let expected = mode.map_or("none", |m| m.name());
        let o = oswm(&[
            "plan",
            "CartPole-v0",
            "--model",
            "fixtures/tiny.safetensors",
            "--episodes",
            "1",
            "--horizon",
            "2",
            "--population",
            "8",
            "--iterations",
            "1",
            "--objective",
            objective,
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{err}");
        assert!(
            err.contains(&format!("encoded with the {expected} baseline")),
            "{objective}: {err}"
        );
    }
}
