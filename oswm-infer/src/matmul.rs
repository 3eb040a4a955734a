//! The engine's matrix product, `y = x W (+ bias)`, with `W` stored input-major (`[k, n]`,
//! PyTorch's `[n, k]` weight transposed at load time) so that every kernel broadcasts one
//! input value and multiplies it into a contiguous run of outputs.
//!
//! Three paths compute the same thing: portable Rust (the reference the others are tested
//! against), AVX2+FMA, and AVX-512; [`matmul`] takes the best one [`cpu::detected`] allows.
//! Weights may be f32 or f16 (converted in registers, so an f16 model streams half the
//! bytes).

use crate::cpu::{self, Isa};

/// Weights of a product, `[k, n]` with row stride `stride` (>= n).
#[derive(Debug, Clone, Copy)]
pub enum Weights<'a> {
    /// f32 values.
    F32(&'a [f32]),
    /// IEEE half-precision bit patterns.
    F16(&'a [u16]),
}

impl Weights<'_> {
    fn len(&self) -> usize {
        match self {
            Weights::F32(w) => w.len(),
            Weights::F16(w) => w.len(),
        }
    }

    /// The same storage from element `at` on.
    pub fn offset(self, at: usize) -> Self {
        match self {
            Weights::F32(w) => Weights::F32(&w[at..]),
            Weights::F16(w) => Weights::F16(&w[at..]),
        }
    }

    #[inline(always)]
    fn get(&self, i: usize) -> f32 {
        match self {
            Weights::F32(w) => w[i],
            Weights::F16(w) => half::f16::from_bits(w[i]).to_f32(),
        }
    }
}

/// The shape of one product: `rows` input rows of `k` values (`x_stride` apart), `n`
/// outputs per row (`y_stride` apart), weights row stride `w_stride`.
#[derive(Debug, Clone, Copy)]
pub struct Shape {
    /// Input rows.
    pub rows: usize,
    /// Inner dimension.
    pub k: usize,
    /// Outputs per row.
    pub n: usize,
    /// Distance between input rows.
    pub x_stride: usize,
    /// Distance between weight rows.
    pub w_stride: usize,
    /// Distance between output rows.
    pub y_stride: usize,
}

impl Shape {
    /// Contiguous rows everywhere.
    pub fn dense(rows: usize, k: usize, n: usize) -> Self {
        Shape {
            rows,
            k,
            n,
            x_stride: k,
            w_stride: n,
            y_stride: n,
        }
    }

    fn check(&self, x: usize, w: usize, y: usize, bias: Option<usize>) {
        let need = |rows: usize, stride: usize, width: usize| {
            if rows == 0 || width == 0 {
                0
            } else {
                (rows - 1) * stride + width
            }
        };
        assert!(
            x >= need(self.rows, self.x_stride, self.k),
            "matmul: input too short"
        );
        assert!(
            w >= need(self.k, self.w_stride, self.n),
            "matmul: weights too short"
        );
        assert!(
            y >= need(self.rows, self.y_stride, self.n),
            "matmul: output too short"
        );
        assert!(bias.is_none_or(|b| b >= self.n), "matmul: bias too short");
        assert!(
            self.x_stride >= self.k && self.w_stride >= self.n && self.y_stride >= self.n,
            "matmul: strides"
        );
    }
}

/// `y[r, c] = (accumulate ? y[r, c] : 0) + bias[c] + sum_i x[r, i] * w[i, c]` on the best
/// path of this CPU.
pub fn matmul(
    x: &[f32],
    w: Weights,
    bias: Option<&[f32]>,
    y: &mut [f32],
    s: Shape,
    accumulate: bool,
) {
    matmul_with(cpu::detected(), x, w, bias, y, s, accumulate)
}

/// [`matmul`] on a chosen path; a path above [`cpu::detected`] falls back to the best one.
pub fn matmul_with(
    isa: Isa,
    x: &[f32],
    w: Weights,
    bias: Option<&[f32]>,
    y: &mut [f32],
    s: Shape,
    accumulate: bool,
) {
    s.check(x.len(), w.len(), y.len(), bias.map(<[f32]>::len));
    if s.rows == 0 || s.n == 0 {
        return;
    }
    let isa = isa.min(cpu::detected());
    #[cfg(target_arch = "x86_64")]
    match isa {
        // SAFETY: the CPU supports AVX-512 F/BW/VL (detected) and `check` proved every
        // index the kernel touches lies inside its slice.
        Isa::Avx512 => return unsafe { x86::avx512(x, w, bias, y, s, accumulate) },
        // SAFETY: as above, for AVX2, FMA and F16C.
        Isa::Avx2 => return unsafe { x86::avx2(x, w, bias, y, s, accumulate) },
        Isa::Portable => {}
    }
    let _ = isa;
    portable(x, w, bias, y, s, accumulate, 0..s.n);
}

/// The portable path, over the columns `cols` only (the SIMD paths use it for tails).
fn portable(
    x: &[f32],
    w: Weights,
    bias: Option<&[f32]>,
    y: &mut [f32],
    s: Shape,
    accumulate: bool,
    cols: core::ops::Range<usize>,
) {
    for r in 0..s.rows {
        let yr = &mut y[r * s.y_stride + cols.start..r * s.y_stride + cols.end];
        if !accumulate {
            yr.iter_mut().for_each(|v| *v = 0.0);
        }
        if let Some(b) = bias {
            yr.iter_mut()
                .zip(&b[cols.clone()])
                .for_each(|(v, b)| *v += b);
        }
        let xr = &x[r * s.x_stride..r * s.x_stride + s.k];
        match w {
            Weights::F32(wf) => {
                for (i, xi) in xr.iter().enumerate() {
                    let wr = &wf[i * s.w_stride + cols.start..i * s.w_stride + cols.end];
                    yr.iter_mut().zip(wr).for_each(|(v, wv)| *v += xi * wv);
                }
            }
            Weights::F16(_) => {
                for (i, xi) in xr.iter().enumerate() {
                    for (j, v) in yr.iter_mut().enumerate() {
                        *v += xi * w.get(i * s.w_stride + cols.start + j);
                    }
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{portable, Shape, Weights};
    use core::arch::x86_64::*;

    /// One tile: `R` rows by `NB` vectors of 16 columns starting at column `c0`, lanes
    /// past the end masked off.
    #[inline(always)]
    unsafe fn tile512<const R: usize, const NB: usize, const HALF: bool>(
        x: *const f32,
        w: *const u8,
        bias: *const f32,
        y: *mut f32,
        s: &Shape,
        r0: usize,
        c0: usize,
        masks: &[__mmask16; NB],
        accumulate: bool,
    ) {
        // SAFETY (whole body): the caller guarantees the tile's rows and masked columns
        // lie inside x, w, y and bias, as `Shape::check` established.
        unsafe {
            let mut acc = [[_mm512_setzero_ps(); NB]; R];
            for (r, row) in acc.iter_mut().enumerate() {
                for (j, a) in row.iter_mut().enumerate() {
                    let c = c0 + 16 * j;
                    let mut v = _mm512_setzero_ps();
                    if accumulate {
                        v = _mm512_maskz_loadu_ps(masks[j], y.add((r0 + r) * s.y_stride + c));
                    }
                    if !bias.is_null() {
                        v = _mm512_add_ps(v, _mm512_maskz_loadu_ps(masks[j], bias.add(c)));
                    }
                    *a = v;
                }
            }
            for i in 0..s.k {
                let mut wv = [_mm512_setzero_ps(); NB];
                for (j, v) in wv.iter_mut().enumerate() {
                    let at = i * s.w_stride + c0 + 16 * j;
                    *v = if HALF {
                        _mm512_cvtph_ps(_mm256_maskz_loadu_epi16(
                            masks[j],
                            w.cast::<i16>().add(at).cast(),
                        ))
                    } else {
                        _mm512_maskz_loadu_ps(masks[j], w.cast::<f32>().add(at))
                    };
                }
                for (r, row) in acc.iter_mut().enumerate() {
                    let xb = _mm512_set1_ps(*x.add((r0 + r) * s.x_stride + i));
                    for (a, v) in row.iter_mut().zip(&wv) {
                        *a = _mm512_fmadd_ps(xb, *v, *a);
                    }
                }
            }
            for (r, row) in acc.iter().enumerate() {
                for (j, a) in row.iter().enumerate() {
                    _mm512_mask_storeu_ps(y.add((r0 + r) * s.y_stride + c0 + 16 * j), masks[j], *a);
                }
            }
        }
    }

    #[inline(always)]
    unsafe fn run512<const HALF: bool>(
        x: *const f32,
        w: *const u8,
        bias: *const f32,
        y: *mut f32,
        s: &Shape,
        acc: bool,
    ) {
        let mask = |c: usize| -> __mmask16 {
            if c >= s.n {
                0
            } else if s.n - c >= 16 {
                0xFFFF
            } else {
                ((1u32 << (s.n - c)) - 1) as __mmask16
            }
        };
        // SAFETY (whole body): tiles cover rows < s.rows and mask off columns >= s.n.
        unsafe {
            if s.rows < 4 {
                // Few rows: wide tiles keep enough independent accumulators in flight.
                let mut c0 = 0;
                while c0 < s.n {
                    let m = [mask(c0), mask(c0 + 16), mask(c0 + 32), mask(c0 + 48)];
                    for r in 0..s.rows {
                        tile512::<1, 4, HALF>(x, w, bias, y, s, r, c0, &m, acc);
                    }
                    c0 += 64;
                }
                return;
            }
            let mut c0 = 0;
            while c0 < s.n {
                let m = [mask(c0), mask(c0 + 16)];
                let mut r0 = 0;
                while r0 + 6 <= s.rows {
                    tile512::<6, 2, HALF>(x, w, bias, y, s, r0, c0, &m, acc);
                    r0 += 6;
                }
                match s.rows - r0 {
                    5 => tile512::<5, 2, HALF>(x, w, bias, y, s, r0, c0, &m, acc),
                    4 => tile512::<4, 2, HALF>(x, w, bias, y, s, r0, c0, &m, acc),
                    3 => tile512::<3, 2, HALF>(x, w, bias, y, s, r0, c0, &m, acc),
                    2 => tile512::<2, 2, HALF>(x, w, bias, y, s, r0, c0, &m, acc),
                    1 => tile512::<1, 2, HALF>(x, w, bias, y, s, r0, c0, &m, acc),
                    _ => {}
                }
                c0 += 32;
            }
        }
    }

    #[target_feature(enable = "avx512f,avx512bw,avx512vl,fma,f16c")]
    pub(super) unsafe fn avx512(
        x: &[f32],
        w: Weights,
        bias: Option<&[f32]>,
        y: &mut [f32],
        s: Shape,
        acc: bool,
    ) {
        let b = bias.map_or(core::ptr::null(), <[f32]>::as_ptr);
        // SAFETY: the caller checked the shapes and the CPU features.
        unsafe {
            match w {
                Weights::F32(wf) => {
                    run512::<false>(x.as_ptr(), wf.as_ptr().cast(), b, y.as_mut_ptr(), &s, acc)
                }
                Weights::F16(wh) => {
                    run512::<true>(x.as_ptr(), wh.as_ptr().cast(), b, y.as_mut_ptr(), &s, acc)
                }
            }
        }
    }

    /// AVX2 tile: `R` rows by `NB` vectors of 8 full columns.
    #[inline(always)]
    unsafe fn tile256<const R: usize, const NB: usize, const HALF: bool>(
        x: *const f32,
        w: *const u8,
        bias: *const f32,
        y: *mut f32,
        s: &Shape,
        r0: usize,
        c0: usize,
        accumulate: bool,
    ) {
        // SAFETY (whole body): the caller guarantees the tile lies inside every slice.
        unsafe {
            let mut acc = [[_mm256_setzero_ps(); NB]; R];
            for (r, row) in acc.iter_mut().enumerate() {
                for (j, a) in row.iter_mut().enumerate() {
                    let c = c0 + 8 * j;
                    let mut v = _mm256_setzero_ps();
                    if accumulate {
                        v = _mm256_loadu_ps(y.add((r0 + r) * s.y_stride + c));
                    }
                    if !bias.is_null() {
                        v = _mm256_add_ps(v, _mm256_loadu_ps(bias.add(c)));
                    }
                    *a = v;
                }
            }
            for i in 0..s.k {
                let mut wv = [_mm256_setzero_ps(); NB];
                for (j, v) in wv.iter_mut().enumerate() {
                    let at = i * s.w_stride + c0 + 8 * j;
                    *v = if HALF {
                        _mm256_cvtph_ps(_mm_loadu_si128(w.cast::<i16>().add(at).cast()))
                    } else {
                        _mm256_loadu_ps(w.cast::<f32>().add(at))
                    };
                }
                for (r, row) in acc.iter_mut().enumerate() {
                    let xb = _mm256_set1_ps(*x.add((r0 + r) * s.x_stride + i));
                    for (a, v) in row.iter_mut().zip(&wv) {
                        *a = _mm256_fmadd_ps(xb, *v, *a);
                    }
                }
            }
            for (r, row) in acc.iter().enumerate() {
                for (j, a) in row.iter().enumerate() {
                    _mm256_storeu_ps(y.add((r0 + r) * s.y_stride + c0 + 8 * j), *a);
                }
            }
        }
    }

    #[inline(always)]
    unsafe fn run256<const HALF: bool>(
        x: *const f32,
        w: *const u8,
        bias: *const f32,
        y: *mut f32,
        s: &Shape,
        acc: bool,
    ) -> usize {
        // Full 16-column blocks only; the caller finishes the tail columns.
        let full = s.n / 16 * 16;
        // SAFETY (whole body): tiles cover rows < s.rows and columns < full <= s.n.
        unsafe {
            let mut c0 = 0;
            while c0 < full {
                let mut r0 = 0;
                while r0 + 6 <= s.rows {
                    tile256::<6, 2, HALF>(x, w, bias, y, s, r0, c0, acc);
                    r0 += 6;
                }
                while r0 < s.rows {
                    tile256::<1, 2, HALF>(x, w, bias, y, s, r0, c0, acc);
                    r0 += 1;
                }
                c0 += 16;
            }
        }
        full
    }

    #[target_feature(enable = "avx2,fma,f16c")]
    pub(super) unsafe fn avx2(
        x: &[f32],
        w: Weights,
        bias: Option<&[f32]>,
        y: &mut [f32],
        s: Shape,
        acc: bool,
    ) {
        let b = bias.map_or(core::ptr::null(), <[f32]>::as_ptr);
        // SAFETY: the caller checked the shapes and the CPU features.
        let done = unsafe {
            match w {
                Weights::F32(wf) => {
                    run256::<false>(x.as_ptr(), wf.as_ptr().cast(), b, y.as_mut_ptr(), &s, acc)
                }
                Weights::F16(wh) => {
                    run256::<true>(x.as_ptr(), wh.as_ptr().cast(), b, y.as_mut_ptr(), &s, acc)
                }
            }
        };
        if done < s.n {
            portable(x, w, bias, y, s, acc, done..s.n);
        }
    }
}
