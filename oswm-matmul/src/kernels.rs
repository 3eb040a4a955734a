//! The bf16 inner kernels: each computes one [`BLOCK`] x [`BLOCK`] block of C, f32
//! accumulated, from 32 packed rows of A and two packed B panels (see `pack.rs`), into a
//! row-major `[BLOCK, BLOCK]` buffer that the driver adds into C.

use super::pack::{from_bf16, BLOCK, K_STEP, PANEL};

/// One block's operands: `a` is `[BLOCK, kp]`, `b0` and `b1` the panels of columns
/// `0..16` and `16..32`, each `[kp / 2][PANEL][2]`; the product runs over depths
/// `k_begin..k_end` (multiples of [`K_STEP`]; the whole depth except where AMX splits it).
#[derive(Clone, Copy)]
pub(super) struct BlockOperands<'a> {
    pub a: &'a [u16],
    pub b0: &'a [u16],
    pub b1: &'a [u16],
    pub kp: usize,
    pub k_begin: usize,
    pub k_end: usize,
}

/// The block in plain Rust, products of the bf16 values summed in f32 in k order: the
/// oracle of the vector paths, and a path that runs anywhere.
pub(super) fn block_portable(op: BlockOperands, out: &mut [f32; BLOCK * BLOCK]) {
    for r in 0..BLOCK {
        let a = &op.a[r * op.kp..(r + 1) * op.kp];
        for c in 0..BLOCK {
            let (panel, cc) = if c < PANEL {
                (op.b0, c)
            } else {
                (op.b1, c - PANEL)
            };
            let mut s = 0.0f32;
            for (i, &av) in a.iter().enumerate() {
                s += from_bf16(av) * from_bf16(panel[(i / 2) * 2 * PANEL + cc * 2 + (i & 1)]);
            }
            out[r * BLOCK + c] = s;
        }
    }
}

/// The block with AVX512-BF16: rows in groups of 8, each row's k-pair broadcast against
/// the two panels' k-pair rows, 16 zmm accumulators.
///
/// # Safety
/// The CPU must have AVX-512 F and AVX512-BF16; `op` must hold `BLOCK` rows of `kp`
/// values (`kp` a multiple of [`K_STEP`]) and two panels of `kp * PANEL` values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bf16")]
pub(super) unsafe fn block_avx512bf16(op: BlockOperands, out: &mut [f32; BLOCK * BLOCK]) {
    use core::arch::x86_64::*;
    const ROWS: usize = 8;
    assert!(op.kp.is_multiple_of(K_STEP) && op.a.len() >= BLOCK * op.kp);
    assert!(op.b0.len() >= op.kp * PANEL && op.b1.len() >= op.kp * PANEL);
    for group in 0..BLOCK / ROWS {
        let mut acc = [[_mm512_setzero_ps(); 2]; ROWS];
        let a = op.a[group * ROWS * op.kp..].as_ptr();
        let (p0, p1) = (op.b0.as_ptr(), op.b1.as_ptr());
        for pair in 0..op.kp / 2 {
            // SAFETY: `pair * 2 * PANEL + 32 <= kp * PANEL`, the panels' length, and row
            // `r < ROWS` of the group holds `kp` values, of which this reads two (the
            // caller's contract); unaligned loads.
            unsafe {
                let b0 = core::mem::transmute::<__m512i, __m512bh>(_mm512_loadu_si512(
                    p0.add(pair * 2 * PANEL).cast(),
                ));
                let b1 = core::mem::transmute::<__m512i, __m512bh>(_mm512_loadu_si512(
                    p1.add(pair * 2 * PANEL).cast(),
                ));
                for (r, acc) in acc.iter_mut().enumerate() {
                    let bits = a.add(r * op.kp + pair * 2).cast::<i32>().read_unaligned();
                    let av = core::mem::transmute::<__m512i, __m512bh>(_mm512_set1_epi32(bits));
                    acc[0] = _mm512_dpbf16_ps(acc[0], av, b0);
                    acc[1] = _mm512_dpbf16_ps(acc[1], av, b1);
                }
            }
        }
        for (r, acc) in acc.iter().enumerate() {
            let row = &mut out[(group * ROWS + r) * BLOCK..(group * ROWS + r + 1) * BLOCK];
            // SAFETY: `row` holds 32 f32, two zmm stores of 16.
            unsafe {
                _mm512_storeu_ps(row.as_mut_ptr(), acc[0]);
                _mm512_storeu_ps(row.as_mut_ptr().add(PANEL), acc[1]);
            }
        }
    }
}

/// AMX: tiles 0-3 accumulate the four 16 x 16 quarters of the block, 4-5 hold two A tiles
/// (16 rows x 32 values), 6-7 two B tiles (16 k-pairs x 16 columns).
#[cfg(target_arch = "x86_64")]
pub(super) mod amx {
    use super::*;
    use std::sync::OnceLock;

    /// `ldtilecfg`'s 64-byte operand: palette 1, eight tiles of 16 rows x 64 bytes.
    #[repr(C, align(64))]
    struct TileConfig([u8; 64]);

    const CONFIG: TileConfig = {
        let mut c = [0u8; 64];
        c[0] = 1;
        let mut t = 0;
        while t < 8 {
            c[16 + 2 * t] = 64;
            c[48 + t] = 16;
            t += 1;
        }
        TileConfig(c)
    };

    /// Whether this CPU has AMX-TILE and AMX-BF16 and Linux let this process use the tile
    /// data (`arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA)`, asked once).
    pub fn available() -> bool {
        static AVAILABLE: OnceLock<bool> = OnceLock::new();
        *AVAILABLE.get_or_init(|| {
            let f = oswm_cpu::features();
            f.amx_tile && f.amx_bf16 && f.xsave && request_permission()
        })
    }

    #[cfg(target_os = "linux")]
    fn request_permission() -> bool {
        const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
        const XFEATURE_XTILEDATA: libc::c_long = 18;
        // SAFETY: arch_prctl with ARCH_REQ_XCOMP_PERM only changes which register states
        // the kernel will save for this process; it reads no memory of ours.
        let r = unsafe {
            libc::syscall(
                libc::SYS_arch_prctl,
                ARCH_REQ_XCOMP_PERM,
                XFEATURE_XTILEDATA,
            )
        };
        r == 0
    }

    #[cfg(not(target_os = "linux"))]
    fn request_permission() -> bool {
        false
    }

    /// Holds the tile configuration for one product on this thread (tile state is per
    /// thread, so it is not `Send`); releases the tiles when dropped.
    pub(crate) struct Tiles(core::marker::PhantomData<*const ()>);

    impl Tiles {
        /// Configures the tiles. `None` when AMX is not [`available`].
        pub fn configure() -> Option<Tiles> {
            if !available() {
                return None;
            }
            // SAFETY: AMX is available and permitted (checked above); CONFIG is a valid
            // palette-1 configuration, 64-byte aligned.
            unsafe {
                core::arch::asm!("ldtilecfg [{}]", in(reg) CONFIG.0.as_ptr(), options(nostack, readonly))
            };
            Some(Tiles(core::marker::PhantomData))
        }

        /// One block (see [`block_portable`] for what it computes) into `out`.
        pub fn block(&self, op: BlockOperands, out: &mut [f32; BLOCK * BLOCK]) {
            self.block_into(op, out, BLOCK, false);
        }

        /// One block straight into C: `c[0..]` is the block's top-left element, rows
        /// `ldc` apart; the block's 32 x 32 elements are added to (`accumulate`) or
        /// replace what is there.
        pub fn block_into(&self, op: BlockOperands, c: &mut [f32], ldc: usize, accumulate: bool) {
            assert!(op.kp.is_multiple_of(K_STEP) && op.a.len() >= BLOCK * op.kp);
            assert!(op.b0.len() >= op.kp * PANEL && op.b1.len() >= op.kp * PANEL);
            assert!(ldc >= BLOCK && c.len() >= (BLOCK - 1) * ldc + BLOCK);
            assert!(
                op.k_begin.is_multiple_of(K_STEP) && op.k_begin <= op.k_end && op.k_end <= op.kp
            );
            let a0 = op.a.as_ptr();
            let row_bytes = op.kp * 2;
            let o = c.as_mut_ptr();
            let c_bytes = ldc * 4;
            // SAFETY: tiles are configured (`self` exists); every tile load reads 16 rows
            // of 64 bytes inside the slices asserted above (A: rows `0..32`, columns
            // `kk..kk + 32` of `kp`; panels: bytes `kk * 32 .. kk * 32 + 1024` of
            // `kp * 32`); C's tiles are 16 rows of 16 f32 at row stride `ldc`, inside the
            // 32 x 32 block that `c` holds (asserted).
            unsafe {
                if accumulate {
                    core::arch::asm!(
                        "tileloadd tmm0, [{c00} + {s}*1]",
                        "tileloadd tmm1, [{c01} + {s}*1]",
                        "tileloadd tmm2, [{c10} + {s}*1]",
                        "tileloadd tmm3, [{c11} + {s}*1]",
                        c00 = in(reg) o,
                        c01 = in(reg) o.add(PANEL),
                        c10 = in(reg) o.add(PANEL * ldc),
                        c11 = in(reg) o.add(PANEL * ldc + PANEL),
                        s = in(reg) c_bytes,
                        options(nostack, readonly)
                    );
                } else {
                    core::arch::asm!(
                        "tilezero tmm0",
                        "tilezero tmm1",
                        "tilezero tmm2",
                        "tilezero tmm3",
                        options(nostack, nomem)
                    );
                }
                let a1 = a0.add(16 * op.kp);
                for kk in (op.k_begin..op.k_end).step_by(K_STEP) {
                    core::arch::asm!(
                        "tileloadd tmm4, [{a0} + {sa}*1]",
                        "tileloadd tmm6, [{b0} + {sb}*1]",
                        "tileloadd tmm7, [{b1} + {sb}*1]",
                        "tdpbf16ps tmm0, tmm4, tmm6",
                        "tileloadd tmm5, [{a1} + {sa}*1]",
                        "tdpbf16ps tmm1, tmm4, tmm7",
                        "tdpbf16ps tmm2, tmm5, tmm6",
                        "tdpbf16ps tmm3, tmm5, tmm7",
                        a0 = in(reg) a0.add(kk),
                        a1 = in(reg) a1.add(kk),
                        sa = in(reg) row_bytes,
                        b0 = in(reg) op.b0.as_ptr().add(kk * PANEL),
                        b1 = in(reg) op.b1.as_ptr().add(kk * PANEL),
                        sb = in(reg) 64usize,
                        options(nostack, readonly)
                    );
                }
                core::arch::asm!(
                    "tilestored [{c00} + {s}*1], tmm0",
                    "tilestored [{c01} + {s}*1], tmm1",
                    "tilestored [{c10} + {s}*1], tmm2",
                    "tilestored [{c11} + {s}*1], tmm3",
                    c00 = in(reg) o,
                    c01 = in(reg) o.add(PANEL),
                    c10 = in(reg) o.add(PANEL * ldc),
                    c11 = in(reg) o.add(PANEL * ldc + PANEL),
                    s = in(reg) c_bytes,
                    options(nostack)
                );
            }
        }
    }

    impl Drop for Tiles {
        fn drop(&mut self) {
            // SAFETY: the tiles were configured by `configure`; releasing returns them to
            // the init state.
            unsafe { core::arch::asm!("tilerelease", options(nostack, nomem)) };
        }
    }
}
