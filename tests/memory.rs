//! Memory of context encoding: linear in the context length. The allocator here tracks
//! the bytes live at once; encoding 8,000 transitions once kept an [8,000 x 8,000]
//! score matrix (256 MB).

use oswm_infer::{ActionSpace, Context, Model, Transitions};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Peak;
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

fn grew(n: usize) {
    let now = LIVE.fetch_add(n, Ordering::SeqCst) + n;
    PEAK.fetch_max(now, Ordering::SeqCst);
}

// SAFETY: every call forwards to the system allocator unchanged; the counters only
// observe sizes.
unsafe impl GlobalAlloc for Peak {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        grew(layout.size());
        // SAFETY: forwarded as received.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size(), Ordering::SeqCst);
        // SAFETY: forwarded as received.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LIVE.fetch_sub(layout.size(), Ordering::SeqCst);
        grew(new_size);
        // SAFETY: forwarded as received.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Peak = Peak;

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
    let before = LIVE.load(Ordering::SeqCst);
    PEAK.store(before, Ordering::SeqCst);
    let ctx = Context::encode(&model, &tr).unwrap();
    let peak = PEAK.load(Ordering::SeqCst) - before;
    // What must be kept, linear in n: the rows, the activations of one layer, the cache.
    let per_transition = peak as f64 / n as f64;
    assert!(
        peak < 32 << 20,
        "encoding {n} transitions peaked at {:.1} MB ({per_transition:.0} bytes a transition)",
        peak as f64 / 1e6
    );
    assert!(ctx.cache_bytes() > 0);
}
