//! Memory of context encoding: linear in the context length. The allocator
//! (`oswm_lab::memory`) tracks the bytes live at once; encoding 8,000 transitions once kept an [8,000 x 8,000]
//! score matrix (256 MB).

use oswm_infer::{ActionSpace, Context, Model, Transitions};
use oswm_lab::memory::{peak_bytes_of, PeakAlloc};

#[global_allocator]
static GLOBAL: PeakAlloc = PeakAlloc;

#[test]
fn encoding_eight_thousand_transitions_needs_memory_linear_in_their_count() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let bytes = std::fs::read(concat!(
        concat!(env!("CARGO_MANIFEST_DIR"), "/.."),
        "/fixtures/tiny.safetensors"
    ))
    .unwrap();
    let model = Model::from_safetensors(&bytes).unwrap();
    let n = 8_000;
    let mut tr = Transitions::new(3, ActionSpace::Continuous { dims: 1 }).unwrap();
    for i in 0..n {
        let x = (i as f32 * 0.37).sin();
        let s = [x, (i as f32 * 0.11).cos(), 0.01 * (i % 97) as f32];
        let a = [((i * 7) % 13) as f32 / 6.0 - 1.0];
        let ns = [s[0] + 0.1 * s[1], 0.9 * s[1] + 0.1 * a[0], s[2]];
        tr.push(&s, &a, &ns, -x * x, i % 50 == 0).unwrap();
    }
    let (ctx, peak) = peak_bytes_of(|| Context::encode(&model, &tr).unwrap());
    // What must be kept, linear in n: the rows, the activations of one layer, the cache.
    let per_transition = peak as f64 / n as f64;
    assert!(
        peak < 32 << 20,
        "encoding {n} transitions peaked at {:.1} MB ({per_transition:.0} bytes a transition)",
        peak as f64 / 1e6
    );
    assert!(ctx.cache_bytes() > 0);
}

/// Tests here read the process-wide counters: one at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn random_model_bytes(dtype: oswm_train::export::ExportDtype) -> Vec<u8> {
    use oswm_infer::config::{Activation, BranchConfig, ModelConfig, Target};
    use oswm_train::export::to_safetensors;
    use oswm_train::network::Network;
    use oswm_train::params::{init_params, Init};
    let branch = |width, depth, activation, bias| BranchConfig {
        width,
        depth,
        activation,
        bias,
        residual: true,
    };
    let config = ModelConfig {
        max_state_dims: 11,
        max_action_dims: 3,
        emsize: 96,
        nhead: 4,
        nlayers: 3,
        nhid: 160,
        layer_norm_eps: 1e-5,
        encoder: branch(72, 2, Activation::Gelu, true),
        decoder: branch(40, 2, Activation::Sigmoid, false),
        target: Target::Delta,
        baseline: oswm_infer::BaselineMode::None,
    };
    let net = Network::new(config);
    let p = init_params(&net, Init::NonZero, 5);
    to_safetensors(&net, &p, dtype)
}

#[test]
fn the_memory_budget_is_what_the_allocator_measures() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (n, b) = (700, 5);
    use oswm_train::export::ExportDtype;
    for dtype in [ExportDtype::F32, ExportDtype::F16, ExportDtype::Int8] {
        let half = dtype != ExportDtype::F32;
        let bytes = random_model_bytes(dtype);
        let before = oswm_lab::memory::live_bytes();
        let model = Model::from_safetensors(&bytes).unwrap();
        let weights = oswm_lab::memory::live_bytes() - before;
        let budget = oswm_infer::budget(&model.config, model.weight_dtype, n, b);
        assert_eq!(model.half_cache, half);
        // The few bytes of layer lists and names beside the tensors: under 0.5 %.
        // Beside the tensors the model keeps a few small lists (about 3 KB here); the
        // harness's own thread may allocate meanwhile, hence the absolute slack.
        assert!(
            weights >= budget.weights && weights - budget.weights <= 16 << 10,
            "weights: the allocator measured {weights} bytes, the budget says {}",
            budget.weights
        );
        let mut tr = Transitions::new(4, ActionSpace::Discrete { n: 2 }).unwrap();
        for i in 0..n {
            let s = [
                (i as f32 * 0.3).sin(),
                (i as f32 * 0.7).cos(),
                0.1,
                i as f32 / n as f32,
            ];
            let ns = [s[0] + 0.01, s[1] * 0.99, 0.1, s[3]];
            tr.push(&s, &[(i % 2) as f32], &ns, 1.0, i % 40 == 0)
                .unwrap();
        }
        let before = oswm_lab::memory::live_bytes();
        let (ctx, peak) = peak_bytes_of(|| Context::encode(&model, &tr).unwrap());
        let kept = oswm_lab::memory::live_bytes() - before;
        assert_eq!(ctx.cache_bytes(), budget.cache, "the cache is exact");
        // The context's rows and statistics are exact; its episode starts take at most
        // the room the budget sets aside for them. The harness's own thread may free a
        // little meanwhile (a run once measured 73 bytes fewer than that).
        let room_for_starts = 4 * n * model.config.max_state_dims;
        let bound = budget.cache + budget.context_rest;
        assert!(
            kept <= bound && bound - kept <= room_for_starts + (1 << 10),
            "the context kept {kept} bytes, the budget says {bound}"
        );
        // The peak adds the encoding's scratch; the harness's thread may allocate a
        // little meanwhile.
        let peak_bound = bound + budget.encode_scratch;
        assert!(
            peak.abs_diff(peak_bound) <= room_for_starts + (16 << 10),
            "the encoding peaked at {peak} bytes, the budget says {peak_bound}"
        );
        let before = oswm_lab::memory::live_bytes();
        let ws = oswm_infer::Workspace::with_capacity(&model, &ctx, b);
        assert_eq!(
            oswm_lab::memory::live_bytes() - before,
            budget.workspace,
            "half {half}"
        );
        drop(ws);
    }
}

#[test]
fn the_memory_budget_bounds_an_encoding_with_a_closed_form_baseline() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    use oswm_infer::BaselineMode;
    let n = 400;
    let mut tr = Transitions::new(4, ActionSpace::Continuous { dims: 2 }).unwrap();
    for i in 0..n {
        let s = [
            (i as f32 * 0.3).sin(),
            (i as f32 * 0.7).cos(),
            (i as f32 * 0.13).sin(),
            i as f32 / n as f32,
        ];
        let a = [(i as f32 * 0.9).sin(), (i as f32 * 1.3).cos()];
        let ns = [s[0] + 0.01 * a[0], s[1] * 0.99, s[2] * s[2], s[3] + a[1]];
        tr.push(&s, &a, &ns, s[0] * a[1], i % 40 == 0).unwrap();
    }
    for mode in [
        BaselineMode::Linear,
        BaselineMode::Quadratic,
        BaselineMode::Auto,
    ] {
        let mut model =
            Model::from_safetensors(&random_model_bytes(oswm_train::export::ExportDtype::F32))
                .unwrap();
        model.config.baseline = mode;
        let budget = oswm_infer::budget(&model.config, model.weight_dtype, n, 3);
        let none = oswm_infer::budget(
            &oswm_infer::ModelConfig {
                baseline: BaselineMode::None,
                ..model.config
            },
            model.weight_dtype,
            n,
            3,
        );
        assert!(budget.context_rest > none.context_rest && budget.workspace > none.workspace);
        let before = oswm_lab::memory::live_bytes();
        let (ctx, peak) = peak_bytes_of(|| Context::encode(&model, &tr).unwrap());
        let kept = oswm_lab::memory::live_bytes() - before;
        let bound = budget.cache + budget.context_rest;
        assert!(
            kept <= bound,
            "{mode:?}: the context kept {kept} bytes, the budget says {bound}"
        );
        let peak_bound = bound + budget.encode_scratch;
        assert!(
            peak <= peak_bound + (16 << 10),
            "{mode:?}: the encoding peaked at {peak} bytes, the budget says {peak_bound}"
        );
        let before = oswm_lab::memory::live_bytes();
        let ws = oswm_infer::Workspace::with_capacity(&model, &ctx, 3);
        let used = oswm_lab::memory::live_bytes() - before;
        assert!(
            used <= budget.workspace,
            "{mode:?}: workspace {used} > {}",
            budget.workspace
        );
        drop(ws);
    }
}
