//! A run directory: its files, the loss history as CSV, saving everything atomically,
//! and the training loop with its progress line.

use super::*;

/// Files of a run directory.
pub struct RunDir {
    /// The directory.
    pub dir: PathBuf,
}

impl RunDir {
    /// Checkpoint path.
    pub fn checkpoint(&self) -> PathBuf {
        self.dir.join("checkpoint.safetensors")
    }
    /// Exported model path.
    pub fn model(&self) -> PathBuf {
        self.dir.join("model.safetensors")
    }
    /// Removes the temporary files that a killed trainer's [`write_atomic`] left beside
    /// the run's outputs (`.NAME.tmpPID`). One trainer owns a run directory at a time,
    /// so none of them can belong to a live write.
    fn remove_stale_temporaries(&self) {
        let names = [
            "checkpoint.safetensors",
            "model.safetensors",
            "loss.csv",
            "loss.png",
            "config.toml",
        ];
        let Ok(entries) = std::fs::read_dir(&self.dir) else {
            return;
        };
        for entry in entries.flatten() {
            let file = entry.file_name();
            let file = file.to_string_lossy();
            let stale = names.iter().any(|n| {
                file.strip_prefix(&format!(".{n}.tmp"))
                    .is_some_and(|pid| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
            });
            if stale {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }

    /// Loss curve CSV path.
    pub fn loss_csv(&self) -> PathBuf {
        self.dir.join("loss.csv")
    }
    /// Copy of the configuration.
    pub fn config(&self) -> PathBuf {
        self.dir.join("config.toml")
    }
}

/// The loss history as CSV.
pub fn history_csv(history: &[HistoryRow]) -> String {
    let mut s = String::from("step,train_loss,val_loss,lr,grad_norm\n");
    for h in history {
        let val = h.val_loss.map(|v| format!("{v:.6e}")).unwrap_or_default();
        s.push_str(&format!(
            "{},{:.6e},{},{:.6e},{:.4e}\n",
            h.step, h.train_loss, val, h.lr, h.grad_norm
        ));
    }
    s
}

fn fmt_duration(s: f64) -> String {
    let s = s.max(0.0) as u64;
    format!("{}h{:02}m{:02}s", s / 3600, (s / 60) % 60, s % 60)
}

/// Writes the checkpoint, the CSV and the exported model, each atomically.
pub fn save(t: &Trainer, run: &RunDir, dtype: ExportDtype) -> std::io::Result<()> {
    write_atomic(&run.checkpoint(), &t.checkpoint_bytes())?;
    write_atomic(&run.loss_csv(), history_csv(&t.history).as_bytes())?;
    loss_png(&t.history, &run.dir.join("loss.png"))?;
    export(&t.net, &t.params, dtype, &run.model())
}

/// Runs (or resumes) training into `out`, printing progress to stderr.
pub fn run(
    config: TrainConfig,
    out: &Path,
    resume: bool,
    max_steps_now: Option<u64>,
) -> Result<Trainer, TrainError> {
    let run = RunDir {
        dir: out.to_path_buf(),
    };
    // Held until this function returns (the kernel drops it if the process dies): no
    // second trainer removes this one's temporary files or writes over its checkpoint.
    let mut lock = None;
    let mut prepare = || {
        std::fs::create_dir_all(out).map_err(TrainError::io(out))?;
        lock = Some(RunLock::acquire(out)?);
        run.remove_stale_temporaries();
        Ok::<(), TrainError>(())
    };
    let mut t = if resume && run.checkpoint().exists() {
        prepare()?;
        let path = run.checkpoint();
        let bytes = std::fs::read(&path).map_err(TrainError::io(&path))?;
        let t = Trainer::from_checkpoint(config, &bytes).map_err(|e| match e {
            // Name the file: its configuration or tensors are what is wrong.
            TrainError::Checkpoint(m) | TrainError::Config(m) => {
                TrainError::Checkpoint(format!("{}: {m}", path.display()))
            }
            other => other,
        })?;
        // A kill after the checkpoint but before the export or the curves leaves those
        // at an older step: the checkpoint is the truth, so write them again from it.
        save(&t, &run, ExportDtype::F32).map_err(TrainError::io(out))?;
        t
    } else {
        if !resume && run.checkpoint().exists() {
            return Err(TrainError::RunExists(out.to_path_buf()));
        }
        // Before anything is written: a refused warm start leaves no run directory.
        let t = Trainer::new(config)?;
        prepare()?;
        t
    };
    write_atomic(&run.config(), t.config.to_toml().as_bytes())
        .map_err(TrainError::io(run.config()))?;
    let tty = std::io::stderr().is_terminal();
    let total = t.config.steps;
    let start_step = t.step;
    let stop_at = max_steps_now.map_or(total, |m| (start_step + m).min(total));
    if let (Some(from), 0) = (&t.config.init_from, start_step) {
        note(&format!("warm start: parameters from {from}\n"));
    }
    note(&format!(
        "training {} parameters, batch {} x {}, steps {}..{} of {}, matmul {}\n",
        t.net.n_params,
        t.config.batch_size,
        t.config.prior.seq_len,
        start_step,
        stop_at,
        total,
        t.net.matmul.describe()
    ));
    let started = Instant::now();
    retain_freed_memory();
    let mut grad = Gradients::default();
    let mut last_val = t.history.iter().rev().find_map(|h| h.val_loss);
    while t.step < stop_at {
        let row = t.train_step(&mut grad)?;
        if let Some(v) = row.val_loss {
            last_val = Some(v);
        }
        let done = (t.step - start_step) as f64;
        let rate = done / started.elapsed().as_secs_f64();
        let eta = (total - t.step) as f64 / rate;
        let val = last_val.map_or("-".to_string(), |v| format!("{v:.4}"));
        let width = 30usize;
        let filled = (width as u64 * t.step / total) as usize;
        let bar: String = "#".repeat(filled) + &".".repeat(width - filled);
        let line = format!(
            "[{bar}] {}/{} loss {:.4} val {val} lr {:.2e} {:.3} steps/s ETA {}",
            t.step,
            total,
            row.train_loss,
            row.lr,
            rate,
            fmt_duration(eta)
        );
        if tty {
            note(&format!("\r{line}"));
        } else if row.val_loss.is_some() || t.step % 10 == 0 {
            note(&format!("{line}\n"));
        }
        if t.step % t.config.checkpoint_every == 0 || t.step == stop_at {
            save(&t, &run, ExportDtype::F32).map_err(TrainError::io(out))?;
        }
    }
    if tty {
        note("\n");
    }
    Ok(t)
}

/// Progress on stderr, best effort: a closed or full stderr must not stop (or panic) a
/// training run, and there is nowhere else to report it.
fn note(text: &str) {
    use std::io::Write;
    let _ = std::io::stderr().write_all(text.as_bytes());
}

/// The training and validation loss curves of a run (log scale).
pub fn loss_png(history: &[HistoryRow], path: &Path) -> std::io::Result<()> {
    let train: Vec<(f64, f64)> = history
        .iter()
        .map(|h| (h.step as f64, h.train_loss))
        .collect();
    // Smooth the noisy per-batch loss with a trailing mean of 25 steps.
    let smooth: Vec<(f64, f64)> = (0..train.len())
        .map(|i| {
            let lo = i.saturating_sub(24);
            let m = train[lo..=i].iter().map(|p| p.1).sum::<f64>() / (i + 1 - lo) as f64;
            (train[i].0, m)
        })
        .collect();
    let val: Vec<(f64, f64)> = history
        .iter()
        .filter_map(|h| h.val_loss.map(|v| (h.step as f64, v)))
        .collect();
    oswm_plot::line_chart(
        &oswm_plot::Labels {
            title: "Training on the prior",
            x: "training step",
            y: "MSE of normalised y at the queries (log)",
        },
        &[
            oswm_plot::Series {
                name: "training batch (mean of 25 steps)",
                points: &smooth,
                color: oswm_plot::PALETTE[0],
            },
            oswm_plot::Series {
                name: "validation batch (fixed, context 800)",
                points: &val,
                color: oswm_plot::PALETTE[1],
            },
        ],
        true,
        path,
    )
}

/// The advisory lock of a run directory: `train.lock`, locked exclusively while a trainer
/// writes the run and holding its process id, so that a second trainer is refused with
/// the holder named. The lock goes with the file handle: a killed trainer leaves the file
/// but not the lock.
struct RunLock {
    _file: std::fs::File,
}

impl RunLock {
    fn acquire(dir: &Path) -> Result<Self, TrainError> {
        let path = dir.join("train.lock");
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(TrainError::io(&path))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let mut text = String::new();
                let _ = std::io::Read::read_to_string(&mut file, &mut text);
                return Err(TrainError::RunLocked {
                    dir: dir.to_path_buf(),
                    pid: text.trim().parse().ok(),
                });
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(TrainError::io(&path)(e)),
        }
        let pid = format!("{}\n", std::process::id());
        let wrote = file
            .set_len(0)
            .and_then(|()| std::io::Write::write_all(&mut file, pid.as_bytes()));
        wrote.map_err(TrainError::io(&path))?;
        Ok(RunLock { _file: file })
    }
}
