//! The paper's experiments (`oswm experiment ...`), each writing a markdown table and PNG
//! figures under its output directory.

pub mod evaluation;
pub mod finetune;
pub mod proxy_loss;
pub mod reward_map;
pub mod table1;
pub mod uncertainty;

/// Mean and sample standard deviation.
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n.max(1.0);
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (m, var.sqrt())
}
