//! The one CPU feature probe of oswm: which vector and matrix instructions this x86-64 CPU
//! has and its OS saves the registers of, read once with `cpuid` and `xgetbv` and cached,
//! with no std (the engine runs freestanding). The engine's kernels (`oswm-infer`) and the
//! trainer's matrix products (`oswm-matmul`) both choose their paths from it; asking Linux
//! for AMX's tile data (a system call) stays with the one that uses AMX.
#![no_std]

#[cfg(test)]
extern crate std;

use core::sync::atomic::{AtomicU32, Ordering};

/// What this machine runs. A vector feature is set only where the OS also saves its
/// registers (XCR0: YMM for AVX2, FMA and F16C; ZMM and the opmasks for AVX-512), as
/// std's `is_x86_feature_detected!` reports them; the AMX bits are the CPU's alone
/// (Linux must still grant the tile data to the process).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Features {
    /// AVX2.
    pub avx2: bool,
    /// FMA3.
    pub fma: bool,
    /// F16C (f16 <-> f32 conversions).
    pub f16c: bool,
    /// AVX-512 Foundation.
    pub avx512f: bool,
    /// AVX-512 byte and word instructions.
    pub avx512bw: bool,
    /// AVX-512 vector-length extensions (the 256- and 128-bit forms).
    pub avx512vl: bool,
    /// AVX512-BF16 (bf16 dot products).
    pub avx512bf16: bool,
    /// `xsave` (the OS-managed register state AMX needs).
    pub xsave: bool,
    /// AMX tiles.
    pub amx_tile: bool,
    /// AMX bf16 tile products.
    pub amx_bf16: bool,
}

/// The flags of [`Features`] in the cache word, in field order; bit 31 says "probed".
const PROBED: u32 = 1 << 31;
static CACHE: AtomicU32 = AtomicU32::new(0);

impl Features {
    fn to_bits(self) -> u32 {
        [
            self.avx2,
            self.fma,
            self.f16c,
            self.avx512f,
            self.avx512bw,
            self.avx512vl,
            self.avx512bf16,
            self.xsave,
            self.amx_tile,
            self.amx_bf16,
        ]
        .iter()
        .enumerate()
        .fold(PROBED, |bits, (i, &on)| bits | (u32::from(on) << i))
    }

    fn from_bits(bits: u32) -> Self {
        let on = |i: u32| bits & (1 << i) != 0;
        Features {
            avx2: on(0),
            fma: on(1),
            f16c: on(2),
            avx512f: on(3),
            avx512bw: on(4),
            avx512vl: on(5),
            avx512bf16: on(6),
            xsave: on(7),
            amx_tile: on(8),
            amx_bf16: on(9),
        }
    }
}

/// This machine's features: probed on the first call, then one atomic load.
#[inline]
pub fn features() -> Features {
    let bits = CACHE.load(Ordering::Relaxed);
    if bits & PROBED != 0 {
        return Features::from_bits(bits);
    }
    let f = probe();
    CACHE.store(f.to_bits(), Ordering::Relaxed);
    f
}

#[cfg(target_arch = "x86_64")]
fn probe() -> Features {
    use core::arch::x86_64::{__cpuid, __cpuid_count};
    let max_leaf = __cpuid(0).eax;
    let l1 = __cpuid(1);
    let bit = |reg: u32, i: u32| reg & (1 << i) != 0;
    let xsave = bit(l1.ecx, 26);
    let osxsave = bit(l1.ecx, 27);
    let avx = bit(l1.ecx, 28);
    // Without OSXSAVE, `xgetbv` faults and the OS saves no vector state beyond SSE.
    let xcr0 = if osxsave {
        // SAFETY: OSXSAVE is set, so `xgetbv` is enabled; register 0 always exists.
        unsafe { xgetbv0() }
    } else {
        0
    };
    let ymm = avx && xcr0 & 0b110 == 0b110;
    let zmm = ymm && xcr0 & 0b1110_0000 == 0b1110_0000;
    let zero = core::arch::x86_64::CpuidResult {
        eax: 0,
        ebx: 0,
        ecx: 0,
        edx: 0,
    };
    // Leaf 7 where the CPU has it; its sub-leaf 1 where leaf 7 says it has one.
    let l7 = if max_leaf >= 7 {
        __cpuid_count(7, 0)
    } else {
        zero
    };
    let l7_1 = if l7.eax >= 1 {
        __cpuid_count(7, 1)
    } else {
        zero
    };
    let avx512f = zmm && bit(l7.ebx, 16);
    Features {
        avx2: ymm && bit(l7.ebx, 5),
        fma: ymm && bit(l1.ecx, 12),
        f16c: ymm && bit(l1.ecx, 29),
        avx512f,
        avx512bw: avx512f && bit(l7.ebx, 30),
        avx512vl: avx512f && bit(l7.ebx, 31),
        avx512bf16: avx512f && bit(l7_1.eax, 5),
        xsave,
        amx_tile: bit(l7.edx, 24),
        amx_bf16: bit(l7.edx, 22),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "xsave")]
unsafe fn xgetbv0() -> u64 {
    // SAFETY: the caller checked OSXSAVE; register 0 always exists.
    unsafe { core::arch::x86_64::_xgetbv(0) }
}

#[cfg(not(target_arch = "x86_64"))]
fn probe() -> Features {
    Features::default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_probe_agrees_with_std_on_every_feature() {
        // std's detection is an independent implementation of the same cpuid and XCR0
        // rules (it also asks the OS), so each flag must equal it on any machine.
        #[cfg(target_arch = "x86_64")]
        {
            let f = features();
            assert_eq!(f.avx2, std::is_x86_feature_detected!("avx2"));
            assert_eq!(f.fma, std::is_x86_feature_detected!("fma"));
            assert_eq!(f.f16c, std::is_x86_feature_detected!("f16c"));
            assert_eq!(f.avx512f, std::is_x86_feature_detected!("avx512f"));
            assert_eq!(f.avx512bw, std::is_x86_feature_detected!("avx512bw"));
            assert_eq!(f.avx512vl, std::is_x86_feature_detected!("avx512vl"));
            assert_eq!(f.avx512bf16, std::is_x86_feature_detected!("avx512bf16"));
            assert_eq!(f.xsave, std::is_x86_feature_detected!("xsave"));
        }
    }

    #[test]
    fn the_cache_word_round_trips_every_flag() {
        for i in 0..10u32 {
            let bits = PROBED | (1 << i);
            let f = Features::from_bits(bits);
            assert_eq!(f.to_bits(), bits, "flag {i}");
        }
        assert_eq!(Features::from_bits(PROBED), Features::default());
        // The cached answer is the probed one.
        assert_eq!(features(), features());
        assert_eq!(features(), probe());
    }
}
