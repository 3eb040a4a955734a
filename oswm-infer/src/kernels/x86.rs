//! The attention softmax and the FFN's GELU with FMA intrinsics. The portable
//! [`super::exp`] compiles to a separate multiply and add at every step of its polynomial
//! (Rust never fuses them, and `mul_add` is not in `core`), which made the softmax a fifth
//! of a batch-64 query step. Here the same range reduction and degree-6 polynomial run on
//! FMAs, and AVX-512 builds `2^n` with `vscalefps`. Inputs below -87 are clamped to it, as
//! the portable `exp` does; softmax and erf arguments are at most 0, so the upper clamp is
//! not needed.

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

/// Softmax numerators of `scale * row` in place, returning `1 / sum` (see
/// [`super::softmax_numerators`]), 16 lanes, the row's tail under a mask.
///
/// # Safety
/// The CPU must have AVX-512 F.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn softmax_row_avx512(row: &mut [f32], scale: f32) -> f32 {
    /// Vectors in flight per step of both passes: four independent chains hide the
    /// latency of the maximum, of the sum and of the exponential's polynomial (with one
    /// running maximum and one running sum, each vector waited on the one before).
    const U: usize = 4;
    let n = row.len();
    let p = row.as_mut_ptr();
    let tail = n % 16;
    let full = n - tail;
    let blocks = full - full % (16 * U);
    let mask: __mmask16 = ((1u32 << tail) - 1) as __mmask16;
    let s = _mm512_set1_ps(scale);
    // SAFETY: every unmasked access reads or writes 16 f32 at `p + i` with
    // `i + 16 <= full <= n`; the masked ones touch only the `tail` lanes below `n`.
    unsafe {
        let mut top = [_mm512_set1_ps(f32::NEG_INFINITY); U];
        for i in (0..blocks).step_by(16 * U) {
            for (u, t) in top.iter_mut().enumerate() {
                *t = _mm512_max_ps(*t, _mm512_mul_ps(_mm512_loadu_ps(p.add(i + 16 * u)), s));
            }
        }
        for i in (blocks..full).step_by(16) {
            top[0] = _mm512_max_ps(top[0], _mm512_mul_ps(_mm512_loadu_ps(p.add(i)), s));
        }
        let last = _mm512_mul_ps(_mm512_maskz_loadu_ps(mask, p.add(full)), s);
        top[0] = _mm512_mask_max_ps(top[0], mask, top[0], last);
        let top = _mm512_max_ps(_mm512_max_ps(top[0], top[1]), _mm512_max_ps(top[2], top[3]));
        let m = _mm512_set1_ps(_mm512_reduce_max_ps(top));
        let mut acc = [_mm512_setzero_ps(); U];
        for i in (0..blocks).step_by(16 * U) {
            for (u, a) in acc.iter_mut().enumerate() {
                let at = p.add(i + 16 * u);
                let e = exp16(_mm512_fmsub_ps(_mm512_loadu_ps(at), s, m));
                _mm512_storeu_ps(at, e);
                *a = _mm512_add_ps(*a, e);
            }
        }
        for i in (blocks..full).step_by(16) {
            let e = exp16(_mm512_fmsub_ps(_mm512_loadu_ps(p.add(i)), s, m));
            _mm512_storeu_ps(p.add(i), e);
            acc[0] = _mm512_add_ps(acc[0], e);
        }
        let e = exp16(_mm512_fmsub_ps(
            _mm512_maskz_loadu_ps(mask, p.add(full)),
            s,
            m,
        ));
        _mm512_mask_storeu_ps(p.add(full), mask, e);
        acc[0] = _mm512_mask_add_ps(acc[0], mask, acc[0], e);
        let acc = _mm512_add_ps(_mm512_add_ps(acc[0], acc[1]), _mm512_add_ps(acc[2], acc[3]));
        1.0 / _mm512_reduce_add_ps(acc)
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

/// Softmax numerators of `scale * row` in place with AVX2 and FMA, returning `1 / sum`,
/// 8 lanes, the tail in scalar code with the portable `exp`.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn softmax_row_avx2(row: &mut [f32], scale: f32) -> f32 {
    /// Vectors in flight, as in [`softmax_row_avx512`]: a block of four, each with its
    /// own running maximum and sum.
    const U: usize = 4;
    const L: usize = 8;
    let s = _mm256_set1_ps(scale);
    let mut top = [_mm256_set1_ps(f32::NEG_INFINITY); U];
    let mut blocks = row.chunks_exact(L * U);
    for b in &mut blocks {
        for (u, t) in top.iter_mut().enumerate() {
            // SAFETY: `b` holds exactly 32 f32, so 8 from `8 * u`.
            let v = unsafe { _mm256_loadu_ps(b.as_ptr().add(L * u)) };
            *t = _mm256_max_ps(*t, _mm256_mul_ps(v, s));
        }
    }
    let mut it = blocks.remainder().chunks_exact(L);
    for c in &mut it {
        // SAFETY: `c` holds exactly 8 f32.
        let v = unsafe { _mm256_loadu_ps(c.as_ptr()) };
        top[0] = _mm256_max_ps(top[0], _mm256_mul_ps(v, s));
    }
    let greater = |m: f32, v: f32| if v > m { v } else { m };
    let m = it
        .remainder()
        .iter()
        .map(|x| x * scale)
        .fold(f32::NEG_INFINITY, greater);
    let top = _mm256_max_ps(_mm256_max_ps(top[0], top[1]), _mm256_max_ps(top[2], top[3]));
    let m = lanes8(top).into_iter().fold(m, greater);
    let mv = _mm256_set1_ps(m);
    let mut acc = [_mm256_setzero_ps(); U];
    let mut blocks = row.chunks_exact_mut(L * U);
    for b in &mut blocks {
        for (u, a) in acc.iter_mut().enumerate() {
            // SAFETY: `b` holds exactly 32 f32, so 8 from `8 * u`.
            let at = unsafe { b.as_mut_ptr().add(L * u) };
            // SAFETY: as above, read then written unaligned.
            let e = exp8(_mm256_fmsub_ps(unsafe { _mm256_loadu_ps(at) }, s, mv));
            // SAFETY: as above.
            unsafe { _mm256_storeu_ps(at, e) };
            *a = _mm256_add_ps(*a, e);
        }
    }
    let mut it = blocks.into_remainder().chunks_exact_mut(L);
    for c in &mut it {
        // SAFETY: `c` holds exactly 8 f32.
        let v = unsafe { _mm256_loadu_ps(c.as_ptr()) };
        let e = exp8(_mm256_fmsub_ps(v, s, mv));
        // SAFETY: as above.
        unsafe { _mm256_storeu_ps(c.as_mut_ptr(), e) };
        acc[0] = _mm256_add_ps(acc[0], e);
    }
    let acc = _mm256_add_ps(_mm256_add_ps(acc[0], acc[1]), _mm256_add_ps(acc[2], acc[3]));
    let mut total: f32 = lanes8(acc).iter().sum();
    for x in it.into_remainder() {
        *x = super::exp(*x * scale - m);
        total += *x;
    }
    1.0 / total
}

/// `1 / d` of 16 lanes: `vrcp14ps` (relative error 2^-14) and one Newton step, error
/// about 2^-23, a fraction of a division's cost (on Intel cores `vdivps` on 16 lanes
/// issues once in 16 cycles).
#[inline]
#[target_feature(enable = "avx512f")]
fn recip16(d: __m512) -> __m512 {
    let r = _mm512_rcp14_ps(d);
    _mm512_mul_ps(r, _mm512_fnmadd_ps(d, r, _mm512_set1_ps(2.0)))
}

/// [`super::gelu`] of 16 lanes: the same Abramowitz and Stegun erf on FMAs, with
/// [`exp16`] and [`recip16`].
#[inline]
#[target_feature(enable = "avx512f")]
fn gelu16(x: __m512) -> __m512 {
    use super::{ERF_A, ERF_P};
    let a = _mm512_mul_ps(
        _mm512_abs_ps(x),
        _mm512_set1_ps(core::f32::consts::FRAC_1_SQRT_2),
    );
    let t = recip16(_mm512_fmadd_ps(
        _mm512_set1_ps(ERF_P),
        a,
        _mm512_set1_ps(1.0),
    ));
    let mut poly = _mm512_set1_ps(ERF_A[4]);
    for c in ERF_A[..4].iter().rev() {
        poly = _mm512_fmadd_ps(poly, t, _mm512_set1_ps(*c));
    }
    poly = _mm512_mul_ps(poly, t);
    let y = _mm512_fnmadd_ps(
        poly,
        exp16(_mm512_mul_ps(_mm512_sub_ps(_mm512_setzero_ps(), a), a)),
        _mm512_set1_ps(1.0),
    );
    // erf(x / sqrt 2) is y with the sign of x; gelu = x/2 + x/2 * erf.
    let negative = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(x, _mm512_setzero_ps());
    let erf = _mm512_mask_sub_ps(y, negative, _mm512_setzero_ps(), y);
    let half = _mm512_mul_ps(x, _mm512_set1_ps(0.5));
    _mm512_fmadd_ps(half, erf, half)
}

/// GELU of every element in place, 16 lanes, the tail under a mask.
///
/// # Safety
/// The CPU must have AVX-512 F.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn gelu_avx512(v: &mut [f32]) {
    let n = v.len();
    let p = v.as_mut_ptr();
    let tail = n % 16;
    let full = n - tail;
    // SAFETY: every unmasked access touches 16 f32 at `p + i` with `i + 16 <= full <= n`;
    // the masked ones only the `tail` lanes below `n`.
    unsafe {
        for i in (0..full).step_by(16) {
            _mm512_storeu_ps(p.add(i), gelu16(_mm512_loadu_ps(p.add(i))));
        }
        let mask: __mmask16 = ((1u32 << tail) - 1) as __mmask16;
        let x = _mm512_maskz_loadu_ps(mask, p.add(full));
        _mm512_mask_storeu_ps(p.add(full), mask, gelu16(x));
    }
}

/// [`gelu16`] on 8 lanes, the reciprocal from `vrcpps` (relative error 1.5 * 2^-12) and
/// one Newton step.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn gelu8(x: __m256) -> __m256 {
    use super::{ERF_A, ERF_P};
    let sign = _mm256_set1_ps(-0.0);
    let a = _mm256_mul_ps(
        _mm256_andnot_ps(sign, x),
        _mm256_set1_ps(core::f32::consts::FRAC_1_SQRT_2),
    );
    let d = _mm256_fmadd_ps(_mm256_set1_ps(ERF_P), a, _mm256_set1_ps(1.0));
    let r = _mm256_rcp_ps(d);
    let t = _mm256_mul_ps(r, _mm256_fnmadd_ps(d, r, _mm256_set1_ps(2.0)));
    let mut poly = _mm256_set1_ps(ERF_A[4]);
    for c in ERF_A[..4].iter().rev() {
        poly = _mm256_fmadd_ps(poly, t, _mm256_set1_ps(*c));
    }
    poly = _mm256_mul_ps(poly, t);
    let minus_a2 = _mm256_mul_ps(_mm256_xor_ps(a, sign), a);
    let y = _mm256_fnmadd_ps(poly, exp8(minus_a2), _mm256_set1_ps(1.0));
    let erf = _mm256_or_ps(y, _mm256_and_ps(x, sign));
    let half = _mm256_mul_ps(x, _mm256_set1_ps(0.5));
    _mm256_fmadd_ps(half, erf, half)
}

/// GELU of every element in place with AVX2 and FMA, 8 lanes, the tail in scalar code.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn gelu_avx2(v: &mut [f32]) {
    let mut it = v.chunks_exact_mut(8);
    for c in &mut it {
        // SAFETY: `c` holds exactly 8 f32, read and written unaligned.
        unsafe { _mm256_storeu_ps(c.as_mut_ptr(), gelu8(_mm256_loadu_ps(c.as_ptr()))) };
    }
    it.into_remainder()
        .iter_mut()
        .for_each(|x| *x = super::gelu(*x));
}
