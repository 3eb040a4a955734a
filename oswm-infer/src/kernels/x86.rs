//! The attention softmax with FMA intrinsics. The portable [`super::exp`] compiles to a
//! separate multiply and add at every step of its polynomial (Rust never fuses them, and
//! `mul_add` is not in `core`), which made the softmax a fifth of a batch-64 query step.
//! Here the same range reduction and degree-6 polynomial run on FMAs, and AVX-512 builds
//! `2^n` with `vscalefps`. Inputs below -87 are clamped to it, as the portable `exp` does;
//! softmax arguments are at most 0, so the upper clamp is not needed.

use core::arch::x86_64::*;

const LOG2E: f32 = core::f32::consts::LOG2_E;
const LN2_HI: f32 = 0.693_145_75;
const LN2_LO: f32 = 1.428_606_8e-6;
/// `1/k!` for k = 6 down to 2: the polynomial's coefficients above its `1 + r`.
const TAYLOR: [f32; 5] = [
    0.001_388_889,
    0.008_333_334,
    0.041_666_668,
    0.166_666_67,
    0.5,
];
const FLOOR: f32 = -87.0;

/// `e^x` of 16 lanes, `x <= 0`.
#[inline]
#[target_feature(enable = "avx512f")]
fn exp16(x: __m512) -> __m512 {
    let x = _mm512_max_ps(x, _mm512_set1_ps(FLOOR));
    let n = _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(
        _mm512_mul_ps(x, _mm512_set1_ps(LOG2E)),
    );
    let r = _mm512_fnmadd_ps(n, _mm512_set1_ps(LN2_HI), x);
    let r = _mm512_fnmadd_ps(n, _mm512_set1_ps(LN2_LO), r);
    let mut p = _mm512_set1_ps(TAYLOR[0]);
    for c in &TAYLOR[1..] {
        p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(*c));
    }
    p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.0));
    p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.0));
    _mm512_scalef_ps(p, n)
}

/// Softmax of `scale * row` in place (see [`super::softmax_rows`]), 16 lanes, the row's
/// tail under a mask.
///
/// # Safety
/// The CPU must have AVX-512 F.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn softmax_row_avx512(row: &mut [f32], scale: f32) {
    let n = row.len();
    let p = row.as_mut_ptr();
    let tail = n % 16;
    let full = n - tail;
    let mask: __mmask16 = ((1u32 << tail) - 1) as __mmask16;
    let s = _mm512_set1_ps(scale);
    // SAFETY: every unmasked access reads or writes 16 f32 at `p + i` with
    // `i + 16 <= full <= n`; the masked ones touch only the `tail` lanes below `n`.
    unsafe {
        let mut top = _mm512_set1_ps(f32::NEG_INFINITY);
        for i in (0..full).step_by(16) {
            top = _mm512_max_ps(top, _mm512_mul_ps(_mm512_loadu_ps(p.add(i)), s));
        }
        let last = _mm512_mul_ps(_mm512_maskz_loadu_ps(mask, p.add(full)), s);
        top = _mm512_mask_max_ps(top, mask, top, last);
        let m = _mm512_set1_ps(_mm512_reduce_max_ps(top));
        let mut acc = _mm512_setzero_ps();
        for i in (0..full).step_by(16) {
            let e = exp16(_mm512_fmsub_ps(_mm512_loadu_ps(p.add(i)), s, m));
            _mm512_storeu_ps(p.add(i), e);
            acc = _mm512_add_ps(acc, e);
        }
        let e = exp16(_mm512_fmsub_ps(
            _mm512_maskz_loadu_ps(mask, p.add(full)),
            s,
            m,
        ));
        _mm512_mask_storeu_ps(p.add(full), mask, e);
        acc = _mm512_mask_add_ps(acc, mask, acc, e);
        let inv = _mm512_set1_ps(1.0 / _mm512_reduce_add_ps(acc));
        for i in (0..full).step_by(16) {
            _mm512_storeu_ps(p.add(i), _mm512_mul_ps(_mm512_loadu_ps(p.add(i)), inv));
        }
        let v = _mm512_mul_ps(_mm512_maskz_loadu_ps(mask, p.add(full)), inv);
        _mm512_mask_storeu_ps(p.add(full), mask, v);
    }
}

/// `e^x` of 8 lanes, `x <= 0`: [`exp16`] with `2^n` built in the exponent bits.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn exp8(x: __m256) -> __m256 {
    let x = _mm256_max_ps(x, _mm256_set1_ps(FLOOR));
    let n = _mm256_round_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(_mm256_mul_ps(
        x,
        _mm256_set1_ps(LOG2E),
    ));
    let r = _mm256_fnmadd_ps(n, _mm256_set1_ps(LN2_HI), x);
    let r = _mm256_fnmadd_ps(n, _mm256_set1_ps(LN2_LO), r);
    let mut p = _mm256_set1_ps(TAYLOR[0]);
    for c in &TAYLOR[1..] {
        p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(*c));
    }
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.0));
    // n lies in [-126, 0] (x was clamped to [-87, 0]): 2^n is a normal f32.
    let bits = _mm256_slli_epi32::<23>(_mm256_add_epi32(
        _mm256_cvtps_epi32(n),
        _mm256_set1_epi32(127),
    ));
    _mm256_mul_ps(p, _mm256_castsi256_ps(bits))
}

/// The 8 lanes of `v`.
#[inline]
#[target_feature(enable = "avx")]
fn lanes8(v: __m256) -> [f32; 8] {
    let mut out = [0.0f32; 8];
    // SAFETY: an unaligned store of 8 f32 into an array of 8.
    unsafe { _mm256_storeu_ps(out.as_mut_ptr(), v) };
    out
}

/// Softmax of `scale * row` in place with AVX2 and FMA, 8 lanes, the tail in scalar code
/// with the portable `exp`.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn softmax_row_avx2(row: &mut [f32], scale: f32) {
    const L: usize = 8;
    let s = _mm256_set1_ps(scale);
    let mut top = _mm256_set1_ps(f32::NEG_INFINITY);
    let mut it = row.chunks_exact(L);
    for c in &mut it {
        // SAFETY: `c` holds exactly 8 f32.
        let v = unsafe { _mm256_loadu_ps(c.as_ptr()) };
        top = _mm256_max_ps(top, _mm256_mul_ps(v, s));
    }
    let greater = |m: f32, v: f32| if v > m { v } else { m };
    let m = it
        .remainder()
        .iter()
        .map(|x| x * scale)
        .fold(f32::NEG_INFINITY, greater);
    let m = lanes8(top).into_iter().fold(m, greater);
    let mv = _mm256_set1_ps(m);
    let mut acc = _mm256_setzero_ps();
    let mut it = row.chunks_exact_mut(L);
    for c in &mut it {
        // SAFETY: `c` holds exactly 8 f32.
        let v = unsafe { _mm256_loadu_ps(c.as_ptr()) };
        let e = exp8(_mm256_fmsub_ps(v, s, mv));
        // SAFETY: as above.
        unsafe { _mm256_storeu_ps(c.as_mut_ptr(), e) };
        acc = _mm256_add_ps(acc, e);
    }
    let mut total: f32 = lanes8(acc).iter().sum();
    for x in it.into_remainder() {
        *x = super::exp(*x * scale - m);
        total += *x;
    }
    let inv = 1.0 / total;
    let iv = _mm256_set1_ps(inv);
    let mut it = row.chunks_exact_mut(L);
    for c in &mut it {
        // SAFETY: `c` holds exactly 8 f32.
        let v = _mm256_mul_ps(unsafe { _mm256_loadu_ps(c.as_ptr()) }, iv);
        // SAFETY: as above.
        unsafe { _mm256_storeu_ps(c.as_mut_ptr(), v) };
    }
    it.into_remainder().iter_mut().for_each(|x| *x *= inv);
}
