//! Which vector instructions this CPU and OS support, found once with `cpuid` and
//! `xgetbv` (no std needed), so the kernels can take their fastest path at run time
//! while the crate itself is compiled for the baseline target (SSE2 on x86-64).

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

#[cfg(target_arch = "x86_64")]
fn probe() -> Isa {
    use core::arch::x86_64::{__cpuid, __cpuid_count};
    let leaf0 = __cpuid(0);
    if leaf0.eax < 7 {
        return Isa::Portable;
    }
    let (l1, l7) = (__cpuid(1), __cpuid_count(7, 0));
    let osxsave = l1.ecx & (1 << 27) != 0;
    let avx = l1.ecx & (1 << 28) != 0;
    let fma = l1.ecx & (1 << 12) != 0;
    let f16c = l1.ecx & (1 << 29) != 0;
    if !(osxsave && avx && fma && f16c) {
        return Isa::Portable;
    }
    // SAFETY: OSXSAVE is set, so `xgetbv` is enabled; it reads which register states the
    // OS saves on context switches.
    let xcr0 = unsafe { xgetbv0() };
    let ymm_saved = xcr0 & 0b110 == 0b110;
    let zmm_saved = xcr0 & 0b1110_0110 == 0b1110_0110;
    let avx2 = l7.ebx & (1 << 5) != 0;
    let avx512 = l7.ebx & (1 << 16) != 0 && l7.ebx & (1 << 30) != 0 && l7.ebx & (1 << 31) != 0;
    if avx512 && zmm_saved && avx2 {
        Isa::Avx512
    } else if avx2 && ymm_saved {
        Isa::Avx2
    } else {
        Isa::Portable
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "xsave")]
unsafe fn xgetbv0() -> u64 {
    // SAFETY: the caller checked OSXSAVE; register 0 always exists.
    unsafe { core::arch::x86_64::_xgetbv(0) }
}

#[cfg(not(target_arch = "x86_64"))]
fn probe() -> Isa {
    Isa::Portable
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
