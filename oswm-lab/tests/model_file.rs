//! A model fine-tuned for a baseline other than its file's: `for_context_under` must tune
//! on that baseline's residuals, as the whole file switched to it would.

use oswm_infer::{ActionSpace, BaselineMode, Context, Model, Transitions};
use oswm_infer::{Predictions, Queries};
use oswm_lab::model_file::ModelFile;
use oswm_train::finetune::FinetuneOptions;
use std::path::Path;

fn tiny() -> ModelFile {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/tiny.safetensors");
    ModelFile::load(&path).unwrap()
}

/// 60 transitions of a damped linear system with a reward of the state, in episodes of 20.
fn linear_system(state_dims: usize) -> Transitions {
    let mut tr = Transitions::new(state_dims, ActionSpace::Continuous { dims: 1 }).unwrap();
    let mut s = vec![0.5f32; state_dims];
    for i in 0..60 {
        let a = ((i * 7919) % 13) as f32 / 6.0 - 1.0;
        let next: Vec<f32> = s
            .iter()
            .enumerate()
            .map(|(j, v)| 0.9 * v + 0.1 * a + 0.01 * j as f32)
            .collect();
        let reward = -next.iter().map(|v| v * v).sum::<f32>();
        tr.push(&s, &[a], &next, reward, i % 20 == 0).unwrap();
        s = if i % 20 == 19 {
            vec![0.5; state_dims]
        } else {
            next
        };
    }
    tr
}

fn predictions(model: &Model, tr: &Transitions) -> Vec<f32> {
    let ctx = Context::encode(model, tr).unwrap();
    let (ds, n) = (tr.state_dims(), 8);
    let states: Vec<f32> = (0..n * ds).map(|i| (i as f32 * 0.37).sin()).collect();
    let actions: Vec<f32> = (0..n).map(|i| (i as f32 * 0.21).cos()).collect();
    let (mut next, mut rewards) = (vec![0.0; n * ds], vec![0.0; n]);
    let mut ws = oswm_infer::Workspace::with_capacity(model, &ctx, n);
    ws.predict(
        model,
        &ctx,
        Queries::new(&states, &actions),
        Predictions::new(&mut next, &mut rewards),
    )
    .unwrap();
    next.extend(rewards);
    next
}

#[test]
fn fine_tuning_under_a_baseline_equals_the_file_switched_to_it() {
    let file = tiny();
    assert_ne!(file.model.config.baseline, BaselineMode::Linear);
    let tr = linear_system(file.model.config.max_state_dims.min(2));
    let opts = FinetuneOptions {
        steps: 4,
        seconds: f64::INFINITY,
        ..FinetuneOptions::default()
    };
    let under = file
        .for_context_under(BaselineMode::Linear, &tr, Some(&opts), "")
        .unwrap()
        .unwrap();
    assert_eq!(under.config.baseline, BaselineMode::Linear);
    let switched = tiny()
        .with_baseline(BaselineMode::Linear)
        .for_context(&tr, Some(&opts), "")
        .unwrap()
        .unwrap();
    assert_eq!(predictions(&under, &tr), predictions(&switched, &tr));

    // Tuned under the file's own baseline and then encoded under linear, it reads
    // residuals it was not tuned for: other predictions.
    let mut own = file.for_context(&tr, Some(&opts), "").unwrap().unwrap();
    own.config.baseline = BaselineMode::Linear;
    assert_ne!(predictions(&own, &tr), predictions(&under, &tr));
}

#[test]
fn without_fine_tuning_there_is_no_tuned_model() {
    let tr = linear_system(2);
    let none = tiny()
        .for_context_under(BaselineMode::Quadratic, &tr, None, "")
        .unwrap();
    assert!(none.is_none());
}
