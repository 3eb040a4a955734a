//! `oswm experiment uncertainty`: does the context ensemble's spread say where the model
//! is wrong? For each environment: a context of 1,000 random-action transitions, a
//! bootstrap ensemble of it, and held-out transitions at 0, 50 and 100 % random actions
//! from the expert (the proxy-loss test sets: the expert's states lie partly outside the
//! random-action context). Per transition the spread ([`EnsemblePrediction::spread`])
//! against the actual squared error of the full context's prediction (normalised in the
//! context's next-state space), as Spearman's rank correlation, with the error of the
//! most and least uncertain tenth.

use super::evaluation::{expert, next_state_stats, test_set};
use crate::world_model::paper_context;
use crate::Result;
use oswm_infer::{
    Context, ContextEnsemble, EnsemblePrediction, EnsembleWorkspace, Model, Resample, Transitions,
    Workspace,
};
use oswm_infer::{Predictions, Queries};
use oswm_rng::Rng;
use std::fmt::Write as _;
use std::path::Path;

/// Ranks of `v` (0-based, ties get their mean rank).
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && v[idx[j + 1]] == v[idx[i]] {
            j += 1;
        }
        let mean = (i + j) as f64 / 2.0;
        for &k in &idx[i..=j] {
            r[k] = mean;
        }
        i = j + 1;
    }
    r
}

/// Spearman's rank correlation of `a` and `b`.
pub fn spearman(a: &[f64], b: &[f64]) -> f64 {
    let (ra, rb) = (ranks(a), ranks(b));
    let n = ra.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

/// Spread and squared error of every test transition.
fn spreads_and_errors(
    model: &Model,
    tr: &Transitions,
    ens: &ContextEnsemble,
    tests: &[Transitions],
) -> Result<(Vec<f64>, Vec<f64>)> {
    let ctx = Context::encode(model, tr)?;
    let ys = next_state_stats(&model.config, tr);
    let rf = model.config.reward_feature();
    let ds = tr.state_dims();
    let mut ws = Workspace::new();
    let mut ews = EnsembleWorkspace::with_capacity(model, ens, 1);
    let (mut spreads, mut errors) = (Vec::new(), Vec::new());
    let (mut ns, mut r) = (vec![0.0; ds], [0.0]);
    let (mut ens_ns, mut ens_std, mut ens_r, mut ens_rstd) =
        (vec![0.0; ds], vec![0.0; ds], [0.0], [0.0]);
    for t in tests {
        for i in 0..t.len() {
            let (s, a) = (t.state(i), t.action(i));
            ws.predict(
                model,
                &ctx,
                Queries::new(s, a),
                Predictions::new(&mut ns, &mut r),
            )?;
            let mut p = EnsemblePrediction {
                next_states: &mut ens_ns,
                next_state_std: &mut ens_std,
                rewards: &mut ens_r,
                reward_std: &mut ens_rstd,
            };
            ews.predict(model, ens, Queries::new(s, a), &mut p)?;
            spreads.push(p.spread(ens, 0) as f64);
            let mut se = 0.0;
            for (j, (p, y)) in ns.iter().zip(t.next_state(i)).enumerate() {
                se += (ys.normalise(j, *p) as f64 - ys.normalise(j, *y) as f64).powi(2);
            }
            se += (ys.normalise(rf, r[0]) as f64 - ys.normalise(rf, t.reward(i)) as f64).powi(2);
            errors.push(se / (ds + 1) as f64);
        }
    }
    Ok((spreads, errors))
}

/// Runs the experiment into `out` (`uncertainty.md`); returns the table.
pub fn run(
    model: &Model,
    envs: &[String],
    members: usize,
    experts: &Path,
    seed: u64,
    out: &Path,
) -> Result<String> {
    std::fs::create_dir_all(out).map_err(|e| crate::Error::io(out, e))?;
    let mut table = format!(
        "Context: 1,000 random-action transitions; a bootstrap ensemble of {members}; test: \
         1,500 held-out transitions at 0, 50 and 100 % random actions from the expert. \
         Spread: the largest member std over the outputs, in units of each output's std in \
         the context. Error: the full context's normalised squared error. Seed {seed}.\n\n\
         | env | Spearman(spread, error) | spread median | spread 90th pct | error of the 10 % \
         most uncertain | error of the 10 % least uncertain |\n|---|---|---|---|---|---|\n"
    );
    for name in envs {
        let pol = expert(name, experts, 100_000, seed)?;
        let tr = paper_context(name, 1000, &mut Rng::new(seed, &[0xC0_47E7]))?;
        let tests = test_set(name, &pol, 500, 5000, &mut Rng::new(seed, &[0x7E57]))?;
        let ens = ContextEnsemble::encode(
            model,
            &tr,
            members,
            Resample::Bootstrap,
            &mut Rng::new(seed, &[0xE45E]),
        )?;
        let (sp, err) = spreads_and_errors(model, &tr, &ens, &tests)?;
        let rho = spearman(&sp, &err);
        let mut order: Vec<usize> = (0..sp.len()).collect();
        order.sort_by(|&a, &b| sp[a].total_cmp(&sp[b]));
        let tenth = (sp.len() / 10).max(1);
        let mean_err = |ix: &[usize]| ix.iter().map(|&i| err[i]).sum::<f64>() / ix.len() as f64;
        let low = mean_err(&order[..tenth]);
        let high = mean_err(&order[order.len() - tenth..]);
        let mut sorted = sp.clone();
        sorted.sort_by(f64::total_cmp);
        let row = format!(
            "| {name} | {rho:.3} | {:.4} | {:.4} | {high:.3e} | {low:.3e} |",
            sorted[sorted.len() / 2],
            sorted[sorted.len() * 9 / 10]
        );
        crate::errln!("{row}");
        let _ = writeln!(table, "{row}");
    }
    let _ = writeln!(
        table,
        "\nCommand: `oswm experiment uncertainty --envs {} --members {members} --seed {seed}`.",
        envs.join(",")
    );
    let md = out.join("uncertainty.md");
    crate::files::write_atomic(&md, table.as_bytes())?;
    Ok(table)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spearman_of_monotone_reversed_and_tied_data() {
        let a = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert!((spearman(&a, &[10.0, 20.0, 30.0, 40.0, 50.0]) - 1.0).abs() < 1e-12);
        assert!((spearman(&a, &[5.0, 4.0, 3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        // Ranks with ties: [0, 1.5, 1.5, 3] against [0, 1, 2, 3]: rho = 4.5 / sqrt(4.5 * 5).
        let rho = spearman(&[1.0, 2.0, 2.0, 3.0], &[1.0, 2.0, 3.0, 4.0]);
        assert!((rho - 4.5 / (4.5f64 * 5.0).sqrt()).abs() < 1e-12, "{rho}");
        assert_eq!(ranks(&[3.0, 1.0, 2.0]), vec![2.0, 0.0, 1.0]);
    }
}
