//! Memory of context encoding: linear in the context length. The allocator
//! (`oswm::memory`) tracks the bytes live at once; encoding 8,000 transitions once kept an [8,000 x 8,000]
//! score matrix (256 MB).

use oswm::memory::{peak_bytes_of, PeakAlloc};
use oswm_infer::{ActionSpace, Context, Model, Transitions};

#[global_allocator]
static GLOBAL: PeakAlloc = PeakAlloc;

#[test]
fn encoding_eight_thousand_transitions_needs_memory_linear_in_their_count() {
    let bytes = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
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
