//! Distillation: a trained model (the teacher) predicts every prior batch's queries, and
//! the run's loss pulls towards those predictions as well as towards the prior's targets.
//!
//! Why: a PFN's targets are single noisy draws of the next state, so most of a batch's
//! squared error is noise that no model removes; a teacher's prediction is an estimate of
//! the posterior mean that the loss is minimised by, with that noise averaged away. A
//! small model that must stay close to a large one (`models/small/` to the default)
//! learns that from far fewer steps when it is shown the large one's answers. The
//! context part of each sequence stays the prior's own (the transformer reads it); only
//! the query targets are mixed, and only in the slots the decoders predict (state slots
//! and the reward). The validation loss is still against the prior's targets, so a
//! distilled run's curve reads as any other.

use super::*;
use crate::export::from_safetensors;

/// What `[distill]` in a training configuration says.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DistillSpec {
    /// An exported model file with f32 weights (a path relative to the working
    /// directory): the teacher. Its feature sizes, target and baseline must be the run's.
    pub teacher: String,
    /// The teacher's share of each query target, in [0, 1]: 1 trains on the teacher's
    /// predictions alone, 0 on the prior's targets alone (an ordinary run, slower).
    #[serde(default = "d_weight")]
    pub weight: f64,
}

fn d_weight() -> f64 {
    1.0
}

impl DistillSpec {
    /// The weight against its range (read with the configuration, before any file).
    pub fn check(&self) -> Result<(), TrainError> {
        if self.weight.is_finite() && (0.0..=1.0).contains(&self.weight) {
            Ok(())
        } else {
            Err(TrainError::Config(format!(
                "distill.weight = {} must lie in [0, 1]",
                self.weight
            )))
        }
    }
}

/// The teacher in memory.
#[derive(Debug, Clone)]
pub struct Teacher {
    net: Network,
    params: Vec<f32>,
    weight: f32,
}

thread_local! {
    /// The teacher's forward passes, apart from the student's workspace so that neither
    /// resizes the other's buffers every step.
    static TEACHER_WORKSPACE: std::cell::RefCell<crate::network::Workspace> =
        std::cell::RefCell::default();
}

impl Teacher {
    /// Reads `spec.teacher` and checks it against the run's configuration: its model
    /// (see [`Teacher::new`]) and the memory its file, its weights and its forward
    /// passes add to the run's, each before it is allocated.
    pub fn load(spec: &DistillSpec, run: &TrainConfig) -> Result<Self, TrainError> {
        spec.check()?;
        let path = &spec.teacher;
        let io = |source| TrainError::Io {
            path: path.into(),
            source,
        };
        let bad = |m: String| TrainError::Config(format!("distill.teacher {path}: {m}"));
        let student = run.model.to_config(&run.prior)?;
        let planned = run.memory_estimate()?.total();
        // The file's bytes and its f32 weights (at most as many bytes as the file again).
        let file = std::fs::metadata(path).map_err(io)?.len();
        let over = |extra: u64| planned.saturating_add(extra) > MEMORY_LIMIT;
        let too_much = |extra: u64, what: &str| {
            bad(format!(
                "{what} would bring the run to about {} of the trainer's limit of {}",
                gib(planned.saturating_add(extra)),
                gib(MEMORY_LIMIT)
            ))
        };
        if over(file.saturating_mul(2)) {
            return Err(too_much(file.saturating_mul(2), "the file and its weights"));
        }
        let bytes = std::fs::read(path).map_err(io)?;
        let (net, params) = from_safetensors(&bytes).map_err(|e| match e {
            TrainError::Model(m) => bad(m.to_string()),
            other => other,
        })?;
        let extra = file
            .saturating_mul(2)
            .saturating_add(run.activation_bytes(&net.config));
        if over(extra) {
            return Err(too_much(extra, "its forward passes"));
        }
        Self::new(net, params, spec.weight, &student).map_err(bad)
    }

    /// A teacher of `net` with `params`, for a student of configuration `student`.
    pub fn new(
        net: Network,
        params: Vec<f32>,
        weight: f64,
        student: &ModelConfig,
    ) -> Result<Self, String> {
        let t = &net.config;
        if (t.max_state_dims, t.max_action_dims)
            != (student.max_state_dims, student.max_action_dims)
        {
            return Err(format!(
                "its feature sizes ({} state, {} action slots) are not the run's ({}, {})",
                t.max_state_dims,
                t.max_action_dims,
                student.max_state_dims,
                student.max_action_dims
            ));
        }
        if t.target != student.target || t.baseline != student.baseline {
            return Err(format!(
                "it predicts `{}` targets over the `{}` baseline, the run `{}` over `{}`",
                t.target.name(),
                t.baseline.name(),
                student.target.name(),
                student.baseline.name()
            ));
        }
        if params.iter().any(|p| !p.is_finite()) {
            return Err("its weights are not all finite".into());
        }
        let mut net = net;
        net.matmul = MatmulPath::F32;
        Ok(Teacher {
            net,
            params,
            weight: weight as f32,
        })
    }

    /// Replaces each sequence's query targets (rows `pos..`) in the predicted slots by
    /// `weight · teacher + (1 − weight) · target`.
    pub fn mix_into(&self, batch: &mut Batch, pos: usize) {
        let (t, f) = (batch.seq_len, batch.features);
        let c = &self.net.config;
        let predicted: Vec<usize> = (0..c.max_state_dims)
            .chain(std::iter::once(c.reward_feature()))
            .collect();
        let p = &self.net.prepare(&self.params);
        let w = self.weight;
        let x = &batch.x;
        batch
            .y
            .par_chunks_mut(t * f)
            .enumerate()
            .for_each(|(b, y)| {
                TEACHER_WORKSPACE.with_borrow_mut(|ws| {
                    let xb = &x[b * t * f..(b + 1) * t * f];
                    let out = self.net.forward(p, (xb, &*y), t, pos, ws);
                    for (row, pred) in y[pos * f..].chunks_mut(f).zip(out.chunks(f)) {
                        for &j in &predicted {
                            row[j] = w * pred[j] + (1.0 - w) * row[j];
                        }
                    }
                })
            });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{init_params, Init};
    use crate::prior::{sample_batch_with, PriorConfig, Targets};

    fn config(emsize: usize, baseline: BaselineMode) -> ModelConfig {
        let branch = BranchConfig {
            width: 16,
            depth: 1,
            activation: Activation::Gelu,
            bias: true,
            residual: true,
        };
        let p = prior();
        ModelConfig {
            max_state_dims: p.max_state_dims,
            max_action_dims: p.max_action_dims,
            emsize,
            nhead: 2,
            nlayers: 1,
            nhid: 2 * emsize,
            layer_norm_eps: 1e-5,
            encoder: branch,
            decoder: branch,
            target: Target::Delta,
            baseline,
        }
    }

    fn prior() -> PriorConfig {
        PriorConfig {
            seq_len: 24,
            ..PriorConfig::default()
        }
    }

    fn batch(pos: usize) -> Batch {
        let targets = Targets {
            target: Target::Delta,
            baseline: BaselineMode::None,
            context_rows: pos,
        };
        sample_batch_with(&prior(), targets, 3, &[0], 3)
    }

    fn teacher(weight: f64) -> (Teacher, Network, Vec<f32>) {
        let net = Network::new(config(16, BaselineMode::None));
        let params = init_params(&net, Init::Reference, 5);
        let t = Teacher::new(
            net.clone(),
            params.clone(),
            weight,
            &config(8, BaselineMode::None),
        )
        .unwrap();
        (t, net, params)
    }

    /// Weight 1: the query rows' predicted slots are the teacher's own forward pass (run
    /// here on an untouched copy of the batch), the context rows and the action slots
    /// the prior's.
    #[test]
    fn weight_one_puts_the_teachers_predictions_in_the_query_slots_only() {
        let pos = 10;
        let (t, net, params) = teacher(1.0);
        let before = batch(pos);
        let mut after = before.clone();
        t.mix_into(&mut after, pos);
        let f = before.features;
        let (len, rf) = (before.seq_len, net.config.reward_feature());
        let ms = net.config.max_state_dims;
        for b in 0..before.size {
            let mut ws = crate::network::Workspace::default();
            let out = net
                .forward(
                    &net.prepare(&params),
                    (before.x(b), before.y(b)),
                    len,
                    pos,
                    &mut ws,
                )
                .to_vec();
            let (y0, y1) = (before.y(b), after.y(b));
            assert_eq!(y0[..pos * f], y1[..pos * f], "context rows changed");
            for q in 0..len - pos {
                for j in 0..f {
                    let got = y1[(pos + q) * f + j];
                    if j < ms || j == rf {
                        assert_eq!(got, out[q * f + j], "sequence {b} query {q} slot {j}");
                    } else {
                        assert_eq!(got, y0[(pos + q) * f + j], "action slot {j} changed");
                    }
                }
            }
        }
        assert_ne!(before.y, after.y, "the teacher changed nothing");
    }

    /// Weight 0 leaves the prior's targets; weight 1/2 lands halfway between the two.
    #[test]
    fn the_weight_interpolates_between_the_prior_and_the_teacher() {
        let pos = 7;
        let before = batch(pos);
        let mut none = before.clone();
        teacher(0.0).0.mix_into(&mut none, pos);
        assert_eq!(none.y, before.y);
        let mut all = before.clone();
        teacher(1.0).0.mix_into(&mut all, pos);
        let mut half = before.clone();
        teacher(0.5).0.mix_into(&mut half, pos);
        for ((h, a), b) in half.y.iter().zip(&all.y).zip(&before.y) {
            assert!((h - 0.5 * (a + b)).abs() <= 1e-6 * (1.0 + a.abs() + b.abs()));
        }
    }

    #[test]
    fn a_teacher_of_other_slots_target_or_baseline_is_refused() {
        let student = config(8, BaselineMode::None);
        let make = |c: ModelConfig| {
            let net = Network::new(c);
            let p = init_params(&net, Init::Reference, 1);
            Teacher::new(net, p, 1.0, &student).map(|_| ())
        };
        let mut slots = config(16, BaselineMode::None);
        slots.max_state_dims += 1;
        assert!(make(slots).unwrap_err().contains("feature sizes"));
        let mut target = config(16, BaselineMode::None);
        target.target = Target::NextState;
        assert!(make(target).unwrap_err().contains("targets"));
        assert!(make(config(16, BaselineMode::Auto))
            .unwrap_err()
            .contains("baseline"));
        let net = Network::new(config(16, BaselineMode::None));
        let mut p = init_params(&net, Init::Reference, 1);
        p[0] = f32::NAN;
        assert!(Teacher::new(net, p, 1.0, &student)
            .unwrap_err()
            .contains("finite"));
    }

    #[test]
    fn a_weight_outside_zero_to_one_is_refused() {
        for w in [-0.1, 1.5, f64::NAN] {
            let spec = DistillSpec {
                teacher: "unused".into(),
                weight: w,
            };
            assert!(matches!(spec.check(), Err(TrainError::Config(m)) if m.contains("weight")));
        }
    }

    fn run_config(seq_len: usize, student_heads: usize) -> TrainConfig {
        TrainConfig::from_toml(&format!(
            r#"
seed = 1
steps = 1
batch_size = 1
eval_every = 1
val_batch_size = 1
checkpoint_every = 1
[model]
emsize = 8
nhead = {student_heads}
nlayers = 1
nhid = 8
target = "delta"
encoder = {{ width = 16, depth = 1, activation = "gelu", bias = true, residual = true }}
decoder = {{ width = 16, depth = 1, activation = "gelu", bias = true, residual = true }}
[prior]
seq_len = {seq_len}
"#
        ))
        .unwrap()
    }

    #[test]
    fn a_missing_teacher_file_is_an_io_error() {
        let spec = DistillSpec {
            teacher: "/nonexistent/teacher.safetensors".into(),
            weight: 1.0,
        };
        let r = Teacher::load(&spec, &run_config(24, 2));
        assert!(matches!(r, Err(TrainError::Io { .. })));
    }

    /// A teacher whose forward passes on the run's sequences would take the run over the
    /// trainer's memory limit is refused before its first forward pass: 100,000-token
    /// sequences, a one-head student (40 GB of scores, within the limit), a two-head
    /// teacher (80 GB more).
    #[test]
    fn a_teacher_whose_activations_do_not_fit_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("teacher.safetensors");
        let net = Network::new(config(16, BaselineMode::None));
        let p = init_params(&net, Init::Reference, 1);
        let bytes = crate::export::to_safetensors(&net, &p, crate::export::ExportDtype::F32);
        std::fs::write(&path, bytes).unwrap();
        let spec = DistillSpec {
            teacher: path.to_str().unwrap().into(),
            weight: 1.0,
        };
        assert!(Teacher::load(&spec, &run_config(24, 2)).is_ok());
        let err = Teacher::load(&spec, &run_config(100_000, 1))
            .expect_err("refused")
            .to_string();
        assert!(
            err.contains("forward passes") && err.contains("limit"),
            "{err}"
        );
    }
}
