//! `oswm bench`.

use crate::error::{CliError, Result};
use oswm_infer::{config::ModelConfig, Model};
use oswm_lab::bench::{format, matmul_peak_flops, measure};
use oswm_train::export::{to_safetensors, ExportDtype};
use oswm_train::network::Network;
use oswm_train::params::{init_params, Init};
use std::path::{Path, PathBuf};

/// `oswm bench`'s arguments.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Model file.
    #[arg(long, default_value = super::args::DEFAULT_MODEL)]
    model: PathBuf,
    /// Skip the paper-size model.
    #[arg(long)]
    no_paper: bool,
    /// Context sizes (transitions) to time the encoding at, with its peak memory;
    /// the flag with no sizes skips it.
    #[arg(
        long,
        value_delimiter = ',',
        num_args = 0..,
        default_value = "1000,10000,100000"
    )]
    encode_sizes: Vec<usize>,
    /// Models measured beside `--model`, each as a share of its batch-1 step and
    /// throughput [default: the shipped small model, f32 and int8, where present].
    #[arg(long, value_delimiter = ',', num_args = 0..)]
    compare: Option<Vec<PathBuf>>,
    /// Control steps of the planner timed per model, environment and setting (0 skips
    /// the planning benchmark).
    #[arg(long, default_value_t = 10)]
    plan_steps: usize,
}

/// The shipped small model's files, compared with the default by `oswm bench`.
const SMALL_MODELS: [&str; 2] = [
    "models/small/model.safetensors",
    "models/small/model-int8.safetensors",
];

impl BenchArgs {
    /// Runs the benchmarks and prints their lines.
    pub fn run(self) -> Result<()> {
        if let Some(n) = self
            .encode_sizes
            .iter()
            .find(|&&n| !(2..=1_000_000).contains(&n))
        {
            return Err(CliError::usage(format!(
                "--encode-sizes: {n} is outside 2..=1000000"
            )));
        }
        // Each encoding must fit this machine, checked before the benchmarks start.
        let m = super::load::load_model(&self.model)?;
        for &rows in &self.encode_sizes {
            oswm_lab::allocation::check(&oswm_lab::allocation::Job::Encode {
                model: &m.config,
                dtype: m.weight_dtype,
                rows,
                batch: 1,
            })
            .map_err(|e| CliError::usage(format!("--encode-sizes: {e}")))?;
        }
        let compare = self.compare.unwrap_or_else(|| {
            SMALL_MODELS
                .iter()
                .map(PathBuf::from)
                .filter(|p| p.exists())
                .collect()
        });
        run(&BenchRun {
            model: &self.model,
            no_paper: self.no_paper,
            encode_sizes: &self.encode_sizes,
            compare: &compare,
            plan_steps: self.plan_steps,
        })
    }
}

/// What one `oswm bench` measures.
struct BenchRun<'a> {
    model: &'a Path,
    no_paper: bool,
    encode_sizes: &'a [usize],
    compare: &'a [PathBuf],
    plan_steps: usize,
}

fn run(b: &BenchRun) -> Result<()> {
    let BenchRun {
        model,
        no_paper,
        encode_sizes,
        compare,
        plan_steps,
    } = *b;
    // One thread throughout: the engine is single-threaded and so is the peak probe.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .map_err(|e| CliError::System(format!("a one-thread pool: {e}")))?;
    pool.install(|| {
        crate::outln!("kernels: {:?}", oswm_infer::cpu::detected())?;
        let peak = matmul_peak_flops();
        crate::outln!(
            "f32 matmul peak (gemm, 1 thread, 1024^3): {:.1} GFLOP/s\n",
            peak / 1e9
        )?;
        if !no_paper {
            let net = Network::new(ModelConfig::paper());
            let p = init_params(&net, Init::NonZero, 0);
            let f32_model = Model::from_safetensors(&to_safetensors(&net, &p, ExportDtype::F32))
                ?;
            let r32 = measure("paper size, f32 weights (random)", &f32_model, 3);
            crate::out!("{}", format(&r32))?;
            drop(f32_model);
            // Each smaller dtype beside f32, one model in memory at a time.
            for (dtype, name) in [(ExportDtype::F16, "f16"), (ExportDtype::Int8, "int8")] {
                let m = Model::from_safetensors(&to_safetensors(&net, &p, dtype))
                    ?;
                let r = measure(&format!("paper size, {name} weights (random)"), &m, 3);
                crate::out!("{}", format(&r))?;
                crate::outln!(
                    "  {name} / f32: batch-1 step {:.2}, bytes read {:.2}; the {name} cached step is {:.0}x faster than the naive f32 step\n",
                    r.step1_s / r32.step1_s,
                    r.step_bytes as f64 / r32.step_bytes as f64,
                    r32.naive_s / r.step1_s
                )?;
            }
        }
        let m = super::load::load_model(model)?;
        let r = measure(&model.display().to_string(), &m, 5);
        crate::out!("{}", format(&r))?;
        // What the vector kernels (and their `unsafe`) buy: the same steps on the
        // portable path.
        oswm_infer::cpu::set_ceiling(Some(oswm_infer::cpu::Isa::Portable));
        let p = measure("same model, portable kernels (no AVX)", &m, 1);
        oswm_infer::cpu::set_ceiling(None);
        crate::outln!(
            "  vector kernels vs portable: batch-1 step {:.1}x, batch-64 throughput {:.1}x, context encoding {:.1}x faster",
            p.step1_s / r.step1_s,
            r.qps64 / p.qps64,
            p.encode_s / r.encode_s
        )?;
        let mut others = Vec::new();
        for other in compare {
            let o = super::load::load_model(other)?;
            let ro = measure(&other.display().to_string(), &o, 5);
            crate::out!("\n{}", format(&ro))?;
            crate::outln!(
                "  against {}: batch-1 step {:.2}x its time, batch-64 throughput {:.2}x, encoding {:.2}x its time",
                model.display(),
                ro.step1_s / r.step1_s,
                ro.qps64 / r.qps64,
                ro.encode_s / r.encode_s
            )?;
            let paired = oswm_lab::bench::paired_step(&m, &o, 11);
            crate::outln!(
                "  against {}, the two timed in alternation: batch-1 step {:.2}x its time (median of {} rounds, {:.2}x-{:.2}x)",
                model.display(),
                paired.median,
                paired.rounds,
                paired.low,
                paired.high
            )?;
            others.push((other.display().to_string(), o));
        }
        crate::out!("\n{}", oswm_lab::bench::ensemble_lines(&m, &[1, 4, 8])?)?;
        crate::out!("\n{}", oswm_lab::bench::baseline_lines(&m)?)?;
        if plan_steps > 0 {
            let label = model.display().to_string();
            let mut models = vec![(label.as_str(), &m)];
            models.extend(others.iter().map(|(l, o)| (l.as_str(), o)));
            crate::out!("\n{}", oswm_lab::bench::planning_lines(&models, plan_steps)?)?;
        }
        if !encode_sizes.is_empty() {
            crate::out!("\n{}", oswm_lab::bench::encode_lines(&m, encode_sizes)?)?;
        }
        Ok(())
    })
}
