//! Which of the kernels' instruction-set levels this CPU and OS run (from `oswm-cpu`'s
//! `cpuid` and `xgetbv` probe, no std needed), so the kernels can take their fastest path
//! at run time while the crate itself is compiled for the baseline target (SSE2 on
//! x86-64); and a ceiling for benchmarks that compare paths.

use core::sync::atomic::{AtomicU8, Ordering};

/// An instruction-set level of the kernels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    /// Plain Rust, whatever the compiler targets.
    Portable = 1,
    /// AVX2 with FMA and F16C.
    Avx2 = 2,
    /// AVX-512 F, BW and VL (with FMA and F16C).
    Avx512 = 3,
}

static DETECTED: AtomicU8 = AtomicU8::new(0);
static CEILING: AtomicU8 = AtomicU8::new(u8::MAX);

/// Caps the level the kernels use (benchmarks compare paths with it); `None` lifts the cap.
pub fn set_ceiling(isa: Option<Isa>) {
    CEILING.store(isa.map_or(u8::MAX, |i| i as u8), Ordering::Relaxed);
}

/// The best level of this machine, from the project's one probe (`oswm-cpu`).
fn probe() -> Isa {
    let f = oswm_cpu::features();
    let avx2 = f.avx2 && f.fma && f.f16c;
    if avx2 && f.avx512f && f.avx512bw && f.avx512vl {
        Isa::Avx512
    } else if avx2 {
        Isa::Avx2
    } else {
        Isa::Portable
    }
}

/// The level the kernels use: the best this machine runs (detected on first call, then
/// cached), or lower if [`set_ceiling`] says so.
pub fn detected() -> Isa {
    let best = probed_best();
    match CEILING.load(Ordering::Relaxed) {
        1 => Isa::Portable,
        2 => best.min(Isa::Avx2),
        _ => best,
    }
}

/// The best level this machine runs, ignoring [`set_ceiling`].
pub fn probed_best() -> Isa {
    match DETECTED.load(Ordering::Relaxed) {
        1 => Isa::Portable,
        2 => Isa::Avx2,
        3 => Isa::Avx512,
        _ => {
            let isa = probe();
            DETECTED.store(isa as u8, Ordering::Relaxed);
            isa
        }
    }
}

/// Every level this machine can run, slowest first (for tests that compare paths).
pub fn available() -> impl Iterator<Item = Isa> {
    let best = probed_best();
    [Isa::Portable, Isa::Avx2, Isa::Avx512]
        .into_iter()
        .filter(move |i| *i <= best)
}
