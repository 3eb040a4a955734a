//! The checkpoint codec: parameters, both Adam moments, the step and the loss history in
//! one safetensors file, cross-checked against the configuration on load.

use super::*;

impl Trainer {
    /// The checkpoint's bytes (a safetensors file).
    pub fn checkpoint_bytes(&self) -> Vec<u8> {
        let hist: Vec<f64> = self
            .history
            .iter()
            .flat_map(|h| {
                [
                    h.step as f64,
                    h.train_loss,
                    h.val_loss.unwrap_or(f64::NAN),
                    h.lr,
                    h.grad_norm,
                ]
            })
            .collect();
        let tensors = vec![
            (
                "params".to_string(),
                safetensors::Dtype::F32,
                vec![self.params.len()],
                f32_bytes(&self.params),
            ),
            (
                "adam_m".to_string(),
                safetensors::Dtype::F32,
                vec![self.adam.m.len()],
                f32_bytes(&self.adam.m),
            ),
            (
                "adam_v".to_string(),
                safetensors::Dtype::F32,
                vec![self.adam.v.len()],
                f32_bytes(&self.adam.v),
            ),
            (
                "history".to_string(),
                safetensors::Dtype::F64,
                vec![self.history.len(), 5],
                hist.iter().flat_map(|v| v.to_le_bytes()).collect(),
            ),
        ];
        let meta = vec![
            ("step".to_string(), self.step.to_string()),
            ("adam_t".to_string(), self.adam.t.to_string()),
            ("config".to_string(), self.config.to_toml()),
        ];
        oswm_files::safetensors_bytes_with_checksum(
            &tensors,
            &meta,
            oswm_infer::format::CHECKSUM_KEY,
        )
    }

    /// Restores a run from checkpoint bytes; the configuration must equal `config`.
    pub fn from_checkpoint(config: TrainConfig, bytes: &[u8]) -> Result<Self, TrainError> {
        let bad = |m: &str| TrainError::Checkpoint(m.to_string());
        oswm_infer::format::verify_checksum(bytes).map_err(|e| bad(&e.to_string()))?;
        let (stored, meta) = stored_config(bytes)?;
        let step: u64 = meta
            .get("step")
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| bad("step"))?;
        if !config.continues(&stored, step) {
            return Err(TrainError::ConfigMismatch);
        }
        let mut t = Trainer::initialised(config)?;
        let st = safetensors::SafeTensors::deserialize(bytes).map_err(|e| bad(&e.to_string()))?;
        let read = |name: &str, n: usize| f32_tensor(&st, name, n);
        t.params = read("params", t.net.n_params)?;
        t.adam.m = read("adam_m", t.net.n_params)?;
        t.adam.v = read("adam_v", t.net.n_params)?;
        t.step = step;
        t.adam.t = meta
            .get("adam_t")
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| bad("adam_t"))?;
        let h = st.tensor("history").map_err(|_| bad("history"))?;
        let vals: Vec<f64> = h
            .data()
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect();
        t.history = vals
            .chunks_exact(5)
            .map(|r| HistoryRow {
                step: r[0] as u64,
                train_loss: r[1],
                val_loss: (!r[2].is_nan()).then_some(r[2]),
                lr: r[3],
                grad_norm: r[4],
            })
            .collect();
        // The fields must tell one story: one Adam update and one history row a step,
        // the rows numbered 1..=step, the parameters finite.
        if t.adam.t != step {
            return Err(TrainError::Checkpoint(format!(
                "adam_t {} differs from step {step}",
                t.adam.t
            )));
        }
        if t.history.len() as u64 != step
            || t.history
                .iter()
                .enumerate()
                .any(|(i, h)| h.step != i as u64 + 1)
        {
            return Err(TrainError::Checkpoint(format!(
                "the history holds {} rows, not steps 1..={step}",
                t.history.len()
            )));
        }
        if t.params
            .iter()
            .chain(&t.adam.m)
            .chain(&t.adam.v)
            .any(|v| !v.is_finite())
        {
            return Err(bad("params or Adam moments (not finite)"));
        }
        Ok(t)
    }
}

/// The configuration a checkpoint was written with, and its metadata.
fn stored_config(
    bytes: &[u8],
) -> Result<(TrainConfig, std::collections::HashMap<String, String>), TrainError> {
    let bad = |m: &str| TrainError::Checkpoint(m.to_string());
    let (_, md) =
        safetensors::SafeTensors::read_metadata(bytes).map_err(|e| bad(&e.to_string()))?;
    let meta = md.metadata().clone().ok_or_else(|| bad("no metadata"))?;
    let stored = TrainConfig::from_toml(meta.get("config").ok_or_else(|| bad("no config"))?)?;
    Ok((stored, meta))
}

/// The f32 tensor `name` of `n` values.
fn f32_tensor(st: &safetensors::SafeTensors, name: &str, n: usize) -> Result<Vec<f32>, TrainError> {
    let bad = || TrainError::Checkpoint(name.to_string());
    let v = st.tensor(name).map_err(|_| bad())?;
    if v.shape() != [n] || v.dtype() != safetensors::Dtype::F32 {
        return Err(bad());
    }
    Ok(v.data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

/// Whether a run of model `to` can start from parameters trained as model `from`: the
/// same network, whatever baseline each fits. The baseline changes what the targets are
/// (the residuals of another fit), not one parameter's shape or meaning, so a run may go
/// on from a model trained for another basis (as the default's fifth piece went from
/// whole deltas to residuals).
fn same_network(from: &ModelConfig, to: &ModelConfig) -> bool {
    ModelConfig {
        baseline: to.baseline,
        ..*from
    } == *to
}

/// The parameters to start `t` from (`init_from`): `bytes` is another run's checkpoint or
/// a model file in the engine's format with f32 weights (an export such as
/// `models/default/model.safetensors`, whose run kept no checkpoint at that step). Its
/// network, with its prior's feature sizes, must be `t`'s; its baseline may differ
/// ([`same_network`]).
pub(super) fn warm_start_params(t: &Trainer, bytes: &[u8]) -> Result<Vec<f32>, TrainError> {
    let bad = |m: &str| TrainError::Checkpoint(m.to_string());
    let differs =
        || bad("init_from: its model (or its prior's feature sizes) differs from this run's");
    let st = safetensors::SafeTensors::deserialize(bytes).map_err(|e| bad(&e.to_string()))?;
    let params = if st.names().contains(&"params") {
        let (stored, _) = stored_config(bytes)?;
        if !same_network(&stored.model.to_config(&stored.prior)?, &t.net.config) {
            return Err(differs());
        }
        f32_tensor(&st, "params", t.net.n_params)?
    } else {
        let (net, params) = crate::export::from_safetensors(bytes)?;
        if !same_network(&net.config, &t.net.config) {
            return Err(differs());
        }
        params
    };
    if params.iter().any(|p| !p.is_finite()) {
        return Err(bad("params (not finite)"));
    }
    Ok(params)
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}
