//! A model file as the engine runs it and as fine-tuning starts from it: `oswm finetune`
//! and the `--finetune` of `solve` and the experiments.

use crate::{Error, Result};
use oswm_infer::{BaselineMode, Model, Transitions};
use oswm_train::export::{from_safetensors, to_safetensors_with, ExportDtype};
use oswm_train::finetune::{finetune, FinetuneOptions, FinetuneReport, FinetuneRow};
use oswm_train::network::Network;
use std::io::IsTerminal;
use std::path::Path;

/// A loaded model file: the engine's model and the trainer's network and parameters.
pub struct ModelFile {
    /// What the engine runs.
    pub model: Model,
    /// The structure fine-tuning differentiates.
    pub net: Network,
    /// The parameters, f32, in the trainer's layout.
    pub params: Vec<f32>,
}

impl ModelFile {
    /// Reads and validates `path`.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = crate::files::read(path)?;
        let model = Model::from_safetensors(&bytes).map_err(|e| Error::engine_file(path, e))?;
        let (net, params) = from_safetensors(&bytes)
            .map_err(|e| Error::Malformed(format!("{}: {e}", path.display())))?;
        Ok(ModelFile { model, net, params })
    }

    /// This model with contexts encoded under `mode` in place of the file's
    /// `oswm.baseline`; fine-tuned and quantised copies inherit it.
    pub fn with_baseline(mut self, mode: BaselineMode) -> Self {
        self.model.config.baseline = mode;
        self.net.config.baseline = mode;
        self
    }

    /// The bytes of this model fine-tuned on `tr` (f32, metadata saying how), and the
    /// report. Progress goes to stderr, `label` first.
    pub fn finetuned_bytes(
        &self,
        tr: &Transitions,
        opts: &FinetuneOptions,
        label: &str,
    ) -> Result<(Vec<u8>, FinetuneReport)> {
        self.finetuned_bytes_for(&self.net, tr, opts, label)
    }

    /// [`Self::finetuned_bytes`] for `net`: this file's, or a copy that names another
    /// baseline.
    fn finetuned_bytes_for(
        &self,
        net: &Network,
        tr: &Transitions,
        opts: &FinetuneOptions,
        label: &str,
    ) -> Result<(Vec<u8>, FinetuneReport)> {
        let tty = std::io::stderr().is_terminal();
        let mut last_print = 0.0f64;
        let mut show = |r: &FinetuneRow| {
            if r.seconds - last_print >= 1.0 || r.step == 0 {
                last_print = r.seconds;
                let h = r.holdout_loss.map_or("-".into(), |v| format!("{v:.5}"));
                // Step 0 comes before any update, so it has no query loss yet.
                let q = if r.train_loss.is_nan() {
                    "-".into()
                } else {
                    format!("{:.5}", r.train_loss)
                };
                let line = format!(
                    "{label}fine-tuning step {} ({:.1} s): query loss {q}, held-out {h}",
                    r.step, r.seconds
                );
                if tty {
                    crate::err!("\r{line}   ");
                } else {
                    crate::errln!("{line}");
                }
            }
        };
        let (params, report) = finetune(net, &self.params, tr, opts, &mut show)?;
        if tty {
            crate::errln!();
        }
        let first = report.history[0].holdout_loss;
        let chosen = report
            .history
            .iter()
            .find(|r| r.step == report.best_step)
            .and_then(|r| r.holdout_loss);
        crate::errln!(
            "{label}fine-tuned {} steps in {:.1} s on {} transitions ({} held out); held-out loss {} -> {} (step {})",
            report.steps,
            report.seconds,
            report.transitions,
            report.held_out,
            first.map_or("-".into(), |v| format!("{v:.5}")),
            chosen.map_or("-".into(), |v| format!("{v:.5}")),
            report.best_step
        );
        let bytes = to_safetensors_with(net, &params, ExportDtype::F32, &report.metadata(opts));
        Ok((bytes, report))
    }

    /// The engine's model for a context of `tr`: this one, or with `finetune`, this one
    /// fine-tuned on `tr`.
    pub fn for_context(
        &self,
        tr: &Transitions,
        finetune: Option<&FinetuneOptions>,
        label: &str,
    ) -> Result<Option<Model>> {
        self.for_context_under(self.net.config.baseline, tr, finetune, label)
    }

    /// [`Self::for_context`] with contexts encoded under `mode` in place of the file's
    /// `oswm.baseline`, so that fine-tuning fits the residuals the tuned model will read
    /// (tuned under one baseline and encoded under another, it would read residuals it was
    /// not tuned for). The model returned names `mode`.
    pub fn for_context_under(
        &self,
        mode: BaselineMode,
        tr: &Transitions,
        finetune: Option<&FinetuneOptions>,
        label: &str,
    ) -> Result<Option<Model>> {
        let Some(opts) = finetune else {
            return Ok(None);
        };
        let mut net = self.net.clone();
        net.config.baseline = mode;
        let (bytes, _) = self.finetuned_bytes_for(&net, tr, opts, label)?;
        Model::from_safetensors(&bytes)
            .map(Some)
            .map_err(|source| Error::Engine {
                context: "the fine-tuned model: ".into(),
                source,
            })
    }
}
