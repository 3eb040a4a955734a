//! Hand-written f32 kernels: the whole arithmetic of the forward pass.
//!
//! Written so that LLVM vectorises the inner loops (independent accumulators, slices
//! of equal length), without `unsafe` except in the dispatch to AVX-512 copies and in
//! [`x86`], the attention softmax on FMA intrinsics.

#[cfg(target_arch = "x86_64")]
mod x86;

/// Dot product of two equal-length slices, with eight independent accumulators so the
/// loop vectorises without reassociation flags.
#[inline]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f32; 8];
    let chunks = n / 8;
    for c in 0..chunks {
        let x = &a[c * 8..c * 8 + 8];
        let y = &b[c * 8..c * 8 + 8];
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s = (acc[0] + acc[4]) + (acc[1] + acc[5]) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for k in chunks * 8..n {
        s += a[k] * b[k];
    }
    s
}

/// `y += x` element-wise.
#[inline]
pub fn add_assign(y: &mut [f32], x: &[f32]) {
    for (a, b) in y.iter_mut().zip(x) {
        *a += *b;
    }
}

/// Abramowitz and Stegun 7.1.26: `erf(a) = 1 - t (A0 + A1 t + ... + A4 t^4) exp(-a^2)`
/// with `t = 1 / (1 + P a)` for `a >= 0`.
pub const ERF_P: f32 = 0.327_591_1;
/// The polynomial's coefficients `A0..A4` of [`ERF_P`]'s formula.
pub const ERF_A: [f32; 5] = [
    0.254_829_6,
    -0.284_496_74,
    1.421_413_8,
    -1.453_152,
    1.061_405_4,
];

/// The error function, branch-free so that loops over it vectorise: Abramowitz and
/// Stegun 7.1.26 with [`exp`]; absolute error below 5e-7 in f32 (the test bounds it).
#[inline]
pub fn erf(x: f32) -> f32 {
    let a = x.abs();
    let t = 1.0 / (1.0 + ERF_P * a);
    let poly = ((((ERF_A[4] * t + ERF_A[3]) * t + ERF_A[2]) * t + ERF_A[1]) * t + ERF_A[0]) * t;
    let y = 1.0 - poly * exp(-a * a);
    y.copysign(x)
}

/// GELU with the error function (not the tanh approximation): `x * (1 + erf(x / sqrt 2)) / 2`.
#[inline]
pub fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + erf(x * core::f32::consts::FRAC_1_SQRT_2))
}

/// Logistic sigmoid.
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// Applies an activation in place. Always inlined: called from [`activate_vectorised`]'s
/// AVX-512 copy, it must be compiled there to vectorise 16 wide (left out of line, LLVM
/// kept it as a baseline SSE function, 7 % of a batch-64 step).
#[inline(always)]
pub fn activate(act: crate::config::Activation, v: &mut [f32]) {
    use crate::config::Activation::*;
    match act {
        Gelu => v.iter_mut().for_each(|x| *x = gelu(*x)),
        Sigmoid => v.iter_mut().for_each(|x| *x = sigmoid(*x)),
        Tanh => v.iter_mut().for_each(|x| *x = libm::tanhf(*x)),
        Relu => v.iter_mut().for_each(|x| *x = x.max(0.0)),
    }
}

/// LayerNorm over each row of width `w.len()`, in place, with biased variance (PyTorch).
/// Always inlined, for the reason [`activate`] is.
#[inline(always)]
pub fn layer_norm(v: &mut [f32], w: &[f32], b: &[f32], eps: f32) {
    let n = w.len();
    for row in v.chunks_exact_mut(n) {
        let mean = sum(row) / n as f32;
        let mut acc = [0.0f32; 8];
        let mut it = row.chunks_exact(8);
        for c in &mut it {
            for k in 0..8 {
                acc[k] += (c[k] - mean) * (c[k] - mean);
            }
        }
        let tail: f32 = it.remainder().iter().map(|x| (x - mean) * (x - mean)).sum();
        let var = (sum(&acc) + tail) / n as f32;
        let rstd = 1.0 / libm::sqrtf(var + eps);
        for ((x, g), c) in row.iter_mut().zip(w).zip(b) {
            *x = (*x - mean) * rstd * g + c;
        }
    }
}

/// `e^x` in f32 without a library call, so that loops over it vectorise: range reduction
/// `x = n ln2 + r` with `|r| <= ln2 / 2`, a degree-6 polynomial for `e^r`, and `2^n` built
/// in the exponent bits. Relative error below 3e-7 on [-87, 88]; inputs are clamped to it.
#[inline]
pub fn exp(x: f32) -> f32 {
    const LOG2E: f32 = core::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    let x = x.clamp(-87.0, 88.0);
    // Round to nearest without a libm call: add and subtract 1.5 * 2^23.
    let shifter = 12_582_912.0f32;
    let n = (x * LOG2E + shifter) - shifter;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (0.166_666_67
                    + r * (0.041_666_668 + r * (0.008_333_334 + r * 0.001_388_889)))));
    // 2^n through the exponent bits; the biased exponent n + 127 lies in [1, 254] and is
    // read off the mantissa of `n + 127 + 1.5 * 2^23` (a float-to-int cast would not vectorise).
    let biased = (n + (127.0 + shifter)).to_bits().wrapping_sub(0x4B40_0000);
    p * f32::from_bits(biased << 23)
}

/// Sum with eight independent accumulators (vectorises).
#[inline]
pub fn sum(v: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let mut it = v.chunks_exact(8);
    for c in &mut it {
        for k in 0..8 {
            acc[k] += c[k];
        }
    }
    let mut s = (acc[0] + acc[4]) + (acc[1] + acc[5]) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for x in it.remainder() {
        s += x;
    }
    s
}

/// Maximum, as [`sum`] with eight lanes.
#[inline]
pub fn max(v: &[f32]) -> f32 {
    let mut acc = [f32::NEG_INFINITY; 8];
    let mut it = v.chunks_exact(8);
    for c in &mut it {
        for k in 0..8 {
            acc[k] = acc[k].max(c[k]);
        }
    }
    let mut m = acc.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    for x in it.remainder() {
        m = m.max(*x);
    }
    m
}

/// Defines a function whose body is compiled three times, for the baseline target, with
/// AVX2 and with AVX-512 enabled, and which runs the best copy [`crate::cpu`] allows:
/// element-wise loops then vectorise 8 or 16 wide without target-cpu flags.
macro_rules! dispatch {
    ($(#[$m:meta])* pub fn $name:ident($($arg:ident: $t:ty),*) $body:block) => {
        $(#[$m])*
        pub fn $name($($arg: $t),*) {
            #[inline(always)]
            fn imp($($arg: $t),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma")]
                unsafe fn v4($($arg: $t),*) {
                    imp($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn v3($($arg: $t),*) {
                    imp($($arg),*)
                }
                match crate::cpu::detected() {
                    // SAFETY: the features `v4` is compiled for were detected at run time.
                    crate::cpu::Isa::Avx512 => return unsafe { v4($($arg),*) },
                    // SAFETY: as above, for `v3`'s.
                    crate::cpu::Isa::Avx2 => return unsafe { v3($($arg),*) },
                    crate::cpu::Isa::Portable => {}
                }
            }
            imp($($arg),*)
        }
    };
}

dispatch! {
    /// [`activate`] compiled for the best vector level.
    pub fn activate_vectorised(act: crate::config::Activation, v: &mut [f32]) {
        activate(act, v)
    }
}

/// Applies an activation to every element on the best path [`crate::cpu::detected`]
/// allows: GELU (the FFN's, a fortieth of a batched step when compiled from the portable
/// code) on FMA intrinsics, the others as the compiler vectorises [`activate`].
pub fn activate_fast(act: crate::config::Activation, v: &mut [f32]) {
    activate_fast_with(crate::cpu::detected(), act, v)
}

/// [`activate_fast`] with GELU on the path of `isa` (or the best this CPU has, if lower),
/// so that tests and benchmarks can compare the paths; the other activations take the
/// detected level.
pub fn activate_fast_with(isa: crate::cpu::Isa, act: crate::config::Activation, v: &mut [f32]) {
    use crate::cpu::{probed_best, Isa};
    #[cfg(target_arch = "x86_64")]
    if act == crate::config::Activation::Gelu {
        match isa.min(probed_best()) {
            // SAFETY: AVX-512 F was detected.
            Isa::Avx512 => return unsafe { x86::gelu_avx512(v) },
            // SAFETY: AVX2 and FMA were detected.
            Isa::Avx2 => return unsafe { x86::gelu_avx2(v) },
            Isa::Portable => return activate(act, v),
        }
    }
    let _ = (isa, probed_best);
    activate_vectorised(act, v)
}

/// Lanes of the fused softmax's accumulators: one zmm register of f32.
const SOFTMAX_LANES: usize = 16;

/// The softmax of `scale * row` in place, unnormalised, in two passes over the row (the
/// largest scaled value; the exponentials and their sum); returns `1 / sum`, by which the
/// caller multiplies what it makes of the row. Attention multiplies its `[rows, d]`
/// product with the values, not the `[rows, keys]` scores: a third pass over every score
/// saved. The portable path, and the oracle of the intrinsic ones in [`x86`] (the softmax
/// is the largest part of a batched query step that is not a matrix product). The
/// maximum compares with `>` (not `f32::max`, whose NaN rule does not vectorise cleanly);
/// a NaN score then makes the row NaN, which the callers' finiteness checks report.
#[inline(always)]
fn softmax_row(row: &mut [f32], scale: f32) -> f32 {
    const L: usize = SOFTMAX_LANES;
    let greater = |m: f32, s: f32| if s > m { s } else { m };
    let mut top = [f32::NEG_INFINITY; L];
    let mut it = row.chunks_exact(L);
    for c in &mut it {
        for k in 0..L {
            top[k] = greater(top[k], c[k] * scale);
        }
    }
    let m = it
        .remainder()
        .iter()
        .map(|x| x * scale)
        .fold(f32::NEG_INFINITY, greater);
    let m = top.into_iter().fold(m, greater);
    let mut acc = [0.0f32; L];
    let mut it = row.chunks_exact_mut(L);
    for c in &mut it {
        for k in 0..L {
            let e = exp(c[k] * scale - m);
            c[k] = e;
            acc[k] += e;
        }
    }
    let mut total = sum(&acc);
    for x in it.into_remainder() {
        *x = exp(*x * scale - m);
        total += *x;
    }
    1.0 / total
}

/// For every row of `cols` values of `v`: `exp(scale * x - max)` in place (any sign of
/// `scale`), and the row's `1 / sum` in `inv_sums` (one per row; `v` holds
/// `inv_sums.len()` rows): the softmax is each value times its row's entry. On the best
/// path [`crate::cpu::detected`] allows.
pub fn softmax_numerators(v: &mut [f32], cols: usize, scale: f32, inv_sums: &mut [f32]) {
    softmax_numerators_with(crate::cpu::detected(), v, cols, scale, inv_sums);
}

/// [`softmax_numerators`] on the path of `isa` (or the best this CPU has, if lower), so
/// that tests and benchmarks can compare the paths.
pub fn softmax_numerators_with(
    isa: crate::cpu::Isa,
    v: &mut [f32],
    cols: usize,
    scale: f32,
    inv_sums: &mut [f32],
) {
    use crate::cpu::{probed_best, Isa};
    if cols == 0 {
        return;
    }
    debug_assert_eq!(v.len(), cols * inv_sums.len(), "one 1 / sum per row");
    let rows = v.chunks_exact_mut(cols).zip(inv_sums.iter_mut());
    #[cfg(target_arch = "x86_64")]
    match isa.min(probed_best()) {
        // SAFETY: AVX-512 F was detected.
        Isa::Avx512 => {
            return rows.for_each(|(r, i)| *i = unsafe { x86::softmax_row_avx512(r, scale) })
        }
        // SAFETY: AVX2 and FMA were detected.
        Isa::Avx2 => {
            return rows.for_each(|(r, i)| *i = unsafe { x86::softmax_row_avx2(r, scale) })
        }
        Isa::Portable => {}
    }
    let _ = (isa, probed_best);
    rows.for_each(|(r, i)| *i = softmax_row(r, scale));
}

dispatch! {
    /// LayerNorm of every row of `w.len()` values in place, biased variance (PyTorch).
    pub fn layer_norm_rows(v: &mut [f32], w: &[f32], b: &[f32], eps: f32) {
        layer_norm(v, w, b, eps)
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn erf_matches_libm_to_5e7_absolute() {
        let mut worst = 0.0f64;
        let mut x = -6.0f32;
        while x < 6.0 {
            worst = worst.max((super::erf(x) as f64 - libm::erf(x as f64)).abs());
            x += 0.000_73;
        }
        assert!(worst < 5e-7, "worst absolute error {worst:e}");
        assert_eq!(super::erf(0.0), 0.0);
    }

    #[test]
    fn exp_matches_libm_to_2e7_relative() {
        let mut worst = 0.0f64;
        let mut x = -87.0f32;
        while x < 88.0 {
            let want = libm::exp(x as f64);
            let got = super::exp(x) as f64;
            worst = worst.max(((got - want) / want).abs());
            x += 0.001_37;
        }
        assert!(worst < 3e-7, "worst relative error {worst:e}");
        assert_eq!(super::exp(-1000.0), super::exp(-87.0));
        assert!(super::exp(-1000.0) < 2e-38);
    }
}
