//! bf16 operands in the layout the AMX tiles and `vdpbf16ps` read, shared by every bf16
//! path so that they differ only in their inner kernel.
//!
//! - A (`[m, k]`) becomes row-major bf16 `[mp, kp]`, `mp` rounded up to [`BLOCK`] rows and
//!   `kp` to [`K_STEP`] columns, zero-padded: one AMX A tile is 16 rows x 32 values.
//! - B (`[k, n]`) becomes VNNI panels of 16 columns: panel `j` holds `[kp / 2][16][2]`, the
//!   two values of a k-pair side by side, so one 64-byte row of a tile (or one zmm) is a
//!   k-pair of 16 columns; `np` is `n` rounded up to [`BLOCK`].

use super::{Aligned, View};

/// Rows and columns of C one kernel call computes (2 x 2 AMX tiles of 16 x 16).
pub const BLOCK: usize = 32;
/// Depth one AMX step consumes (a tile row of 64 bytes of bf16).
pub const K_STEP: usize = 32;
/// Columns of one B panel (one AMX B tile, one zmm of f32 results).
pub const PANEL: usize = 16;

/// `x` rounded to the nearest bf16, ties to even, as `vcvtne2ps2bf16` does: subnormal
/// inputs become zero of their sign, NaN stays a quiet NaN.
#[inline(always)]
pub fn to_bf16(x: f32) -> u16 {
    let b = x.to_bits();
    if b & 0x7f80_0000 == 0 {
        return (b >> 16) as u16 & 0x8000;
    }
    let rounded = (b.wrapping_add(0x7fff + ((b >> 16) & 1)) >> 16) as u16;
    if x.is_nan() {
        ((b >> 16) as u16) | 0x40
    } else {
        rounded
    }
}

/// The f32 a bf16 stands for (exact).
#[inline(always)]
pub fn from_bf16(h: u16) -> f32 {
    f32::from_bits((h as u32) << 16)
}

pub(super) fn round_up(v: usize, to: usize) -> usize {
    v.div_ceil(to) * to
}

/// The left operand, packed: `[mp, kp]` bf16, row-major.
#[derive(Debug, Clone, Default)]
pub struct PackedA {
    data: Aligned<u16>,
    mp: usize,
    kp: usize,
}

/// The right operand, packed: `[np / PANEL][kp / 2][PANEL][2]` bf16.
#[derive(Debug, Clone, Default)]
pub struct PackedB {
    data: Aligned<u16>,
    np: usize,
    kp: usize,
}

impl PackedA {
    /// Packs `a` (`[m, k]`), reusing the buffer; `vector` asks for the AVX-512 packer
    /// where [`vector_packers_available`], which gives the same bits as the scalar one.
    pub fn pack(&mut self, a: View, m: usize, k: usize, vector: bool) {
        self.mp = round_up(m, BLOCK);
        self.kp = round_up(k, K_STEP);
        let (mp, kp) = (self.mp, self.kp);
        let vector = vector && vector_packers_available();
        // The vector packer writes every value; the scalar one only the real ones.
        let dst = if vector {
            self.data.sized(mp * kp)
        } else {
            self.data.zeroed(mp * kp)
        };
        #[cfg(target_arch = "x86_64")]
        if vector {
            // SAFETY: the features were detected; the buffer holds the padded shape, and
            // the view was bounds-checked by the caller.
            let rows = unsafe { avx512::pack_a(dst, a, m, k, kp) };
            // The packer writes whole groups of 16 rows, pads included; the rows past
            // them may hold an earlier product's values.
            dst[rows * kp..mp * kp].fill(0);
            return;
        }
        pack_a(dst, a, m, k, kp);
    }

    /// Rows padded to a multiple of [`BLOCK`].
    pub fn rows(&self) -> usize {
        self.mp
    }

    /// Depth padded to a multiple of [`K_STEP`].
    pub fn depth(&self) -> usize {
        self.kp
    }

    /// Rows `i0..i0 + BLOCK`.
    pub fn block(&self, i0: usize) -> &[u16] {
        &self.data[i0 * self.kp..(i0 + BLOCK) * self.kp]
    }
}

impl PackedB {
    /// Packs `b` (`[k, n]`), reusing the buffer; `vector` as for [`PackedA::pack`].
    pub fn pack(&mut self, b: View, k: usize, n: usize, vector: bool) {
        self.np = round_up(n, BLOCK);
        self.kp = round_up(k, K_STEP);
        let (np, kp) = (self.np, self.kp);
        let vector = vector && vector_packers_available();
        let dst = if vector {
            self.data.sized(np * kp)
        } else {
            self.data.zeroed(np * kp)
        };
        #[cfg(target_arch = "x86_64")]
        if vector {
            // SAFETY: as in `PackedA::pack`.
            let panels = unsafe { avx512::pack_b(dst, b, n, k, kp) };
            dst[panels * kp * PANEL..np * kp].fill(0);
            return;
        }
        pack_b(dst, b, n, k, kp);
    }

    /// Columns padded to a multiple of [`BLOCK`].
    pub fn cols(&self) -> usize {
        self.np
    }

    /// Depth padded to a multiple of [`K_STEP`].
    pub fn depth(&self) -> usize {
        self.kp
    }

    /// The panel of columns `j0..j0 + PANEL`.
    pub fn panel(&self, j0: usize) -> &[u16] {
        let len = self.kp * PANEL;
        &self.data[(j0 / PANEL) * len..(j0 / PANEL + 1) * len]
    }
}

/// Whether the AVX-512 packers run here (AVX-512 F and BW, AVX512-BF16).
pub fn vector_packers_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        let f = oswm_cpu::features();
        crate::AVX512_BUILT && f.avx512f && f.avx512bw && f.avx512bf16
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// Index of B's value `(i, col)` in the panels (`kp` the padded depth).
#[inline(always)]
fn b_index(i: usize, col: usize, kp: usize) -> usize {
    (col / PANEL) * kp * PANEL + (i / 2) * 2 * PANEL + (col % PANEL) * 2 + (i & 1)
}

fn pack_a(dst: &mut [u16], a: View, m: usize, k: usize, kp: usize) {
    if a.t {
        // A[r][i] = data[i * ld + r]: read each stored row once.
        for i in 0..k {
            let src = &a.data[i * a.ld..i * a.ld + m];
            for (r, &v) in src.iter().enumerate() {
                dst[r * kp + i] = to_bf16(v);
            }
        }
    } else {
        for r in 0..m {
            let src = &a.data[r * a.ld..r * a.ld + k];
            for (d, &v) in dst[r * kp..r * kp + k].iter_mut().zip(src) {
                *d = to_bf16(v);
            }
        }
    }
}

fn pack_b(dst: &mut [u16], b: View, n: usize, k: usize, kp: usize) {
    let at = |i, col| b_index(i, col, kp);
    if b.t {
        // B[i][col] = data[col * ld + i]: a weight matrix `[n, k]` read row by row.
        for col in 0..n {
            let src = &b.data[col * b.ld..col * b.ld + k];
            for (i, &v) in src.iter().enumerate() {
                dst[at(i, col)] = to_bf16(v);
            }
        }
    } else {
        for i in 0..k {
            let src = &b.data[i * b.ld..i * b.ld + n];
            for (col, &v) in src.iter().enumerate() {
                dst[at(i, col)] = to_bf16(v);
            }
        }
    }
}

/// The packers with AVX-512: 32 values converted by one `vcvtne2ps2bf16`, k-pairs
/// interleaved by one `vpermw`, stored whole where the layout is contiguous and scattered
/// (`vpscatterdd`, 16 pairs) where it is transposed.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::*;
    use core::arch::x86_64::*;

    /// `lo` and `hi` (16 f32 each) as 32 bf16, `lo` first.
    #[inline(always)]
    unsafe fn convert(lo: __m512, hi: __m512) -> __m512i {
        // SAFETY: the caller's target features include AVX512-BF16.
        unsafe { core::mem::transmute::<__m512bh, __m512i>(_mm512_cvtne2ps_pbh(hi, lo)) }
    }

    /// 16 f32 of `row` from `at`, zeros past `len`.
    #[inline(always)]
    unsafe fn load16(row: &[f32], at: usize) -> __m512 {
        let left = row.len().saturating_sub(at).min(16);
        let mask: __mmask16 = ((1u32 << left) - 1) as u16;
        // SAFETY: the mask enables only lanes `at..at + left`, all inside `row`.
        unsafe { _mm512_maskz_loadu_ps(mask, row.as_ptr().wrapping_add(at)) }
    }

    /// The 16-bit lanes `e0 o0 e1 o1 ...` from `e0..e15 o0..o15`: k-pairs side by side.
    #[inline(always)]
    unsafe fn interleave(v: __m512i) -> __m512i {
        let idx: [u16; 32] = core::array::from_fn(|j| ((j / 2) + (j % 2) * 16) as u16);
        // SAFETY: plain register permutation; `idx` is 64 bytes.
        unsafe { _mm512_permutexvar_epi16(_mm512_loadu_si512(idx.as_ptr().cast()), v) }
    }

    /// Stored row `i` of a view, as far as `len` values.
    fn row<'a>(v: View<'a>, i: usize, len: usize) -> &'a [f32] {
        &v.data[i * v.ld..i * v.ld + len]
    }

    const EMPTY: &[f32] = &[];

    /// Transposes 16 x 16 u32 in registers: `r[i]` lane `j` goes to `r[j]` lane `i`.
    #[inline(always)]
    unsafe fn transpose16(r: &mut [__m512i; 16]) {
        let mut t = [_mm512_setzero_si512(); 16];
        for i in 0..8 {
            t[2 * i] = _mm512_unpacklo_epi32(r[2 * i], r[2 * i + 1]);
            t[2 * i + 1] = _mm512_unpackhi_epi32(r[2 * i], r[2 * i + 1]);
        }
        for i in 0..4 {
            let (a, b) = (4 * i, 4 * i + 2);
            r[4 * i] = _mm512_unpacklo_epi64(t[a], t[b]);
            r[4 * i + 1] = _mm512_unpackhi_epi64(t[a], t[b]);
            r[4 * i + 2] = _mm512_unpacklo_epi64(t[a + 1], t[b + 1]);
            r[4 * i + 3] = _mm512_unpackhi_epi64(t[a + 1], t[b + 1]);
        }
        for half in 0..2 {
            let o = 8 * half;
            for j in 0..4 {
                t[o + j] = _mm512_shuffle_i32x4::<0x88>(r[o + j], r[o + 4 + j]);
                t[o + 4 + j] = _mm512_shuffle_i32x4::<0xdd>(r[o + j], r[o + 4 + j]);
            }
        }
        for j in 0..8 {
            r[j] = _mm512_shuffle_i32x4::<0x88>(t[j], t[8 + j]);
            r[8 + j] = _mm512_shuffle_i32x4::<0xdd>(t[j], t[8 + j]);
        }
    }

    /// Packs A; returns how many rows it wrote (a multiple of 16, at least `m`).
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub(super) unsafe fn pack_a(dst: &mut [u16], a: View, m: usize, k: usize, kp: usize) -> usize {
        if !a.t {
            for r in 0..m {
                let src = row(a, r, k);
                for i in (0..kp).step_by(32) {
                    // SAFETY: 32 bf16 at `r * kp + i` lie inside row `r` (kp >= i + 32).
                    unsafe {
                        let v = convert(load16(src, i), load16(src, i + 16));
                        _mm512_storeu_si512(dst.as_mut_ptr().add(r * kp + i).cast(), v);
                    }
                }
            }
            return m;
        }
        // A[r][i] = data[i * ld + r]: pair p of rows r0..r0 + 16 comes from stored rows
        // 2p and 2p + 1; 16 pairs of 16 rows are transposed in registers.
        let pairs = k.div_ceil(2);
        let mut v = [_mm512_setzero_si512(); 16];
        for p0 in (0..pairs).step_by(16) {
            for r0 in (0..m).step_by(16) {
                for (j, v) in v.iter_mut().enumerate() {
                    let p = p0 + j;
                    let even = if 2 * p < k { row(a, 2 * p, m) } else { EMPTY };
                    let odd = if 2 * p + 1 < k {
                        row(a, 2 * p + 1, m)
                    } else {
                        EMPTY
                    };
                    // SAFETY: masked loads inside the rows (see `load16`).
                    *v = unsafe { interleave(convert(load16(even, r0), load16(odd, r0))) };
                }
                // SAFETY: register shuffles only.
                unsafe { transpose16(&mut v) };
                for (r, v) in v.iter().enumerate() {
                    // SAFETY: pairs p0..p0 + 16 of row r0 + r: 64 bytes inside the row
                    // (kp / 2 >= p0 + 16), row r0 + r < round_up(m, 16) <= mp.
                    unsafe {
                        _mm512_storeu_si512(dst.as_mut_ptr().add((r0 + r) * kp + 2 * p0).cast(), *v)
                    };
                }
            }
        }
        round_up(m, 16)
    }

    /// Packs B; returns how many panels it wrote (at least `n / 16`, rounded up).
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub(super) unsafe fn pack_b(dst: &mut [u16], b: View, n: usize, k: usize, kp: usize) -> usize {
        if b.t {
            // B[i][col] = data[col * ld + i]: 32 values of a stored row are 16 k-pairs of
            // one column; 16 columns of 16 pairs are transposed in registers.
            let mut v = [_mm512_setzero_si512(); 16];
            for c0 in (0..n).step_by(PANEL) {
                for i0 in (0..kp).step_by(32) {
                    for (j, v) in v.iter_mut().enumerate() {
                        let src = if c0 + j < n { row(b, c0 + j, k) } else { EMPTY };
                        // SAFETY: masked loads inside the row.
                        *v = unsafe { convert(load16(src, i0), load16(src, i0 + 16)) };
                    }
                    // SAFETY: register shuffles only.
                    unsafe { transpose16(&mut v) };
                    for (p, v) in v.iter().enumerate() {
                        // SAFETY: pair i0 / 2 + p of the panel at c0: 64 bytes inside it.
                        unsafe {
                            _mm512_storeu_si512(
                                dst.as_mut_ptr().add(b_index(i0 + 2 * p, c0, kp)).cast(),
                                *v,
                            )
                        };
                    }
                }
            }
            return n.div_ceil(PANEL);
        }
        for p in 0..kp / 2 {
            let even = if 2 * p < k { row(b, 2 * p, n) } else { EMPTY };
            let odd = if 2 * p + 1 < k {
                row(b, 2 * p + 1, n)
            } else {
                EMPTY
            };
            for c0 in (0..n).step_by(PANEL) {
                // SAFETY: pair p of the panel at c0 is 64 contiguous bytes of `dst`.
                unsafe {
                    let v = interleave(convert(load16(even, c0), load16(odd, c0)));
                    _mm512_storeu_si512(dst.as_mut_ptr().add(b_index(2 * p, c0, kp)).cast(), v);
                }
            }
        }
        n.div_ceil(PANEL)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_is_to_nearest_even() {
        // 1 + 2^-8 lies halfway between bf16 1.0 and 1 + 2^-7: ties go to the even 1.0.
        assert_eq!(to_bf16(1.0 + 1.0 / 256.0), 0x3f80);
        // 1 + 3 * 2^-8 lies halfway between 1 + 2^-7 (odd) and 1 + 2^-6: goes up.
        assert_eq!(to_bf16(1.0 + 3.0 / 256.0), 0x3f82);
        assert_eq!(to_bf16(1.0 + 1.0 / 256.0 + 1e-6), 0x3f81);
        assert_eq!(from_bf16(to_bf16(-2.5)), -2.5);
        assert!(from_bf16(to_bf16(f32::NAN)).is_nan());
        assert_eq!(from_bf16(to_bf16(f32::INFINITY)), f32::INFINITY);
        assert_eq!(from_bf16(to_bf16(f32::MAX)), f32::INFINITY);
        assert_eq!(to_bf16(-1e-40), 0x8000);
    }

    /// Every packed block and panel starts a cache line, whatever the allocator returned
    /// and however the buffer grew (packing larger and larger products into one buffer).
    #[test]
    fn packed_operands_start_on_cache_lines() {
        let data = vec![0.5f32; 300 * 300];
        let (mut pa, mut pb) = (PackedA::default(), PackedB::default());
        for (size, vector) in [
            (1, false),
            (33, true),
            (70, false),
            (150, true),
            (300, false),
        ] {
            let v = View {
                data: &data,
                ld: size,
                t: false,
            };
            pa.pack(v, size, size, vector);
            pb.pack(v, size, size, vector);
            for i0 in (0..pa.rows()).step_by(BLOCK) {
                assert_eq!(
                    pa.block(i0).as_ptr() as usize % 64,
                    0,
                    "A {size}, rows {i0}"
                );
            }
            for j0 in (0..pb.cols()).step_by(PANEL) {
                assert_eq!(
                    pb.panel(j0).as_ptr() as usize % 64,
                    0,
                    "B {size}, cols {j0}"
                );
            }
            assert!(pa.block(0).iter().all(|v| from_bf16(*v) == 0.5 || *v == 0));
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn vector_packers_equal_the_scalar_ones() {
        if !vector_packers_available() {
            eprintln!("no AVX512-BF16: skipped");
            return;
        }
        let mut state = 9u64;
        let data: Vec<f32> = (0..80 * 80)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((state >> 33) as f32 / (1u64 << 31) as f32 - 0.5) * 1e3
            })
            .collect();
        for (m, n, k) in [(1, 1, 1), (17, 33, 31), (70, 45, 77), (32, 16, 64)] {
            for (at, bt) in [(false, false), (true, false), (false, true), (true, true)] {
                let ld = 80;
                let a = View {
                    data: &data,
                    ld,
                    t: at,
                };
                let b = View {
                    data: &data[7..],
                    ld,
                    t: bt,
                };
                let (mut sa, mut va) = (PackedA::default(), PackedA::default());
                let (mut sb, mut vb) = (PackedB::default(), PackedB::default());
                sa.pack(a, m, k, false);
                sb.pack(b, k, n, false);
                // Stale values left by a larger product must not survive in the pads.
                let big = View {
                    data: &data,
                    ld,
                    t: false,
                };
                va.pack(big, 80, 80, true);
                vb.pack(big, 80, 80, true);
                va.pack(a, m, k, true);
                vb.pack(b, k, n, true);
                let same_a = (0..sa.rows())
                    .step_by(BLOCK)
                    .all(|i| sa.block(i) == va.block(i));
                let same_b = (0..sb.cols())
                    .step_by(PANEL)
                    .all(|j| sb.panel(j) == vb.panel(j));
                assert!(same_a && same_b, "{m}x{n}x{k} a.t={at} b.t={bt}");
            }
        }
    }
}
