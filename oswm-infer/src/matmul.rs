//! The engine's matrix product, `y = x W (+ bias)`, with `W` packed in panels of 32
//! columns (the last one zero-padded), each stored as two halves of 16 columns: half `h`
//! of panel `b` holds `W[i][32b+16h..32b+16h+16]` for every `i`, contiguously
//! ([`packed_index`]). A kernel then broadcasts one input value and multiplies it into a
//! run of outputs while reading the weights strictly in order, which the hardware
//! prefetchers follow; a batch-1 step is a pure stream of the weights. Halves, not whole
//! panels, are contiguous because AVX2's many-row tile covers one half: a whole-panel row
//! of f32 is two cache lines, so that tile read every other line and the next-line
//! prefetcher fetched the other half's lines for nothing: on an AMD EPYC the paper-size
//! f32 step at batch 64 went from 74-82 % to 92-93 % of the matmul peak measured beside it
//! (`results/bench/step_ab-half-panels.txt`).
//!
//! Three paths compute the same thing: portable Rust (the reference the others are tested
//! against), AVX2+FMA, and AVX-512; [`matmul`] takes the best one [`cpu::detected`] allows.
//! Weights may be f32, f16 or int8 (converted in registers, so an f16 model streams half
//! the bytes and an int8 one a quarter). Int8 weights are symmetric with one f32 scale per
//! output column: `w[i][c] = q[i][c] * scale[c]`, so the kernels sum `x * q` and multiply
//! each column's sum by its scale once, after the loop over the inner dimension.

use crate::cpu::{self, Isa};
use alloc::vec::Vec;

/// Columns per panel (the unit `n` is padded to).
pub const PANEL: usize = 32;
/// Columns per half panel, the run stored contiguously over the inner dimension.
pub const HALF: usize = 16;

/// Elements of a `[k, n]` matrix once packed.
pub fn packed_len(k: usize, n: usize) -> usize {
    k * n.div_ceil(PANEL) * PANEL
}

/// Where element `(i, c)` of a packed matrix with inner dimension `k` lies: row `i` of the
/// half panel holding column `c`.
#[inline(always)]
pub fn packed_index(k: usize, i: usize, c: usize) -> usize {
    ((c / HALF) * k + i) * HALF + c % HALF
}

/// Packs `[k, n]` values given by `at(i, c)` into `dst` (of [`packed_len`] elements).
pub fn pack_into<T: Copy + Default>(
    dst: &mut [T],
    k: usize,
    n: usize,
    at: impl Fn(usize, usize) -> T,
) {
    for h in 0..n.div_ceil(PANEL) * (PANEL / HALF) {
        for i in 0..k {
            let row = &mut dst[packed_index(k, i, h * HALF)..][..HALF];
            for (j, v) in row.iter_mut().enumerate() {
                let c = h * HALF + j;
                *v = if c < n { at(i, c) } else { T::default() };
            }
        }
    }
}

/// The storage type of a model's weight matrices (biases and LayerNorms stay f32).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightDtype {
    /// 32-bit floats.
    F32,
    /// IEEE half precision.
    F16,
    /// Symmetric int8 with an f32 scale per output column.
    Int8,
}

impl WeightDtype {
    /// Bytes of one packed element (the int8 scales are counted by [`Packed::bytes`]).
    pub fn bytes(self) -> usize {
        match self {
            WeightDtype::F32 => 4,
            WeightDtype::F16 => 2,
            WeightDtype::Int8 => 1,
        }
    }

    /// `f32`, `f16` or `int8`.
    pub fn name(self) -> &'static str {
        match self {
            WeightDtype::F32 => "f32",
            WeightDtype::F16 => "f16",
            WeightDtype::Int8 => "int8",
        }
    }
}

/// Largest magnitude of an int8 weight: the range is symmetric, so -128 is never used.
pub const INT8_MAX: i8 = 127;

/// The scale of one output channel holding `values`: its largest magnitude over 127, so
/// that value maps to ±127. An all-zero channel (or one whose scale would underflow to
/// zero) gets scale 1, whose quantised values are all 0; a scale is always finite and > 0.
pub fn int8_scale(values: impl IntoIterator<Item = f32>) -> f32 {
    let max = values.into_iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let s = max / INT8_MAX as f32;
    if s > 0.0 && s.is_finite() {
        s
    } else {
        1.0
    }
}

/// `v / scale` rounded to the nearest integer (ties away from zero), clamped to ±127.
pub fn quantize_int8(v: f32, scale: f32) -> i8 {
    libm::roundf(v / scale).clamp(-(INT8_MAX as f32), INT8_MAX as f32) as i8
}

/// Scales padded to whole panels (zeros past `n`), as the kernels read them.
fn padded_scales(n: usize, scales: &[f32]) -> Vec<f32> {
    let mut s = alloc::vec![0.0f32; n.div_ceil(PANEL) * PANEL];
    s[..n].copy_from_slice(&scales[..n]);
    s
}

/// A packed `[k, n]` matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct Packed {
    /// Rows (the inner dimension of the product).
    pub k: usize,
    /// Columns (outputs).
    pub n: usize,
    /// The panels.
    pub data: PackedData,
}

/// Element type of a packed matrix.
#[derive(Debug, Clone, PartialEq)]
pub enum PackedData {
    /// f32 values.
    F32(Vec<f32>),
    /// IEEE half-precision bit patterns.
    F16(Vec<u16>),
    /// Int8 values and one scale per column (`n` padded to whole panels with zeros).
    Int8 {
        /// [`packed_len`] values in -127..=127.
        values: Vec<i8>,
        /// Scales, finite and > 0 for the `n` real columns.
        scales: Vec<f32>,
    },
}

impl Packed {
    /// Packs a row-major `[k, n]` f32 matrix, keeping it f32 or rounding it to f16.
    pub fn new(k: usize, n: usize, values: &[f32], f16: bool) -> Self {
        let data = if f16 {
            let mut d = alloc::vec![0u16; packed_len(k, n)];
            pack_into(&mut d, k, n, |i, c| {
                half::f16::from_f32(values[i * n + c]).to_bits()
            });
            PackedData::F16(d)
        } else {
            let mut d = alloc::vec![0.0f32; packed_len(k, n)];
            pack_into(&mut d, k, n, |i, c| values[i * n + c]);
            PackedData::F32(d)
        };
        Packed { k, n, data }
    }

    /// Packs row-major `[k, n]` int8 values with one scale per column (`scales.len() >=
    /// n`); the caller has checked the values and scales.
    pub fn from_int8(k: usize, n: usize, values: &[i8], scales: &[f32]) -> Self {
        let mut d = alloc::vec![0i8; packed_len(k, n)];
        pack_into(&mut d, k, n, |i, c| values[i * n + c]);
        Packed {
            k,
            n,
            data: PackedData::Int8 {
                values: d,
                scales: padded_scales(n, scales),
            },
        }
    }

    /// Quantises a row-major `[k, n]` f32 matrix to int8, one scale per column.
    pub fn quantize(k: usize, n: usize, values: &[f32]) -> Self {
        let scales: Vec<f32> = (0..n)
            .map(|c| int8_scale((0..k).map(|i| values[i * n + c])))
            .collect();
        let q: Vec<i8> = (0..k * n)
            .map(|at| quantize_int8(values[at], scales[at % n]))
            .collect();
        Self::from_int8(k, n, &q, &scales)
    }

    /// The storage type.
    pub fn dtype(&self) -> WeightDtype {
        match self.data {
            PackedData::F32(_) => WeightDtype::F32,
            PackedData::F16(_) => WeightDtype::F16,
            PackedData::Int8 { .. } => WeightDtype::Int8,
        }
    }

    /// A borrowed view for [`matmul`].
    pub fn view(&self) -> Weights<'_> {
        match &self.data {
            PackedData::F32(d) => Weights::F32 {
                data: d,
                k: self.k,
                n: self.n,
            },
            PackedData::F16(d) => Weights::F16 {
                data: d,
                k: self.k,
                n: self.n,
            },
            PackedData::Int8 { values, scales } => Weights::Int8 {
                data: values,
                scales,
                k: self.k,
                n: self.n,
            },
        }
    }

    /// Bytes held (padding included: the kernels read it).
    pub fn bytes(&self) -> usize {
        match &self.data {
            PackedData::F32(d) => 4 * d.len(),
            PackedData::F16(d) => 2 * d.len(),
            PackedData::Int8 { values, scales } => values.len() + 4 * scales.len(),
        }
    }
}

/// A borrowed packed `[k, n]` matrix.
#[derive(Debug, Clone, Copy)]
pub enum Weights<'a> {
    /// f32 panels.
    F32 {
        /// [`packed_len`]`(k, n)` values.
        data: &'a [f32],
        /// Rows.
        k: usize,
        /// Columns.
        n: usize,
    },
    /// f16 panels.
    F16 {
        /// [`packed_len`]`(k, n)` bit patterns.
        data: &'a [u16],
        /// Rows.
        k: usize,
        /// Columns.
        n: usize,
    },
    /// Int8 panels with a scale per column.
    Int8 {
        /// [`packed_len`]`(k, n)` values.
        data: &'a [i8],
        /// One scale per column, `n` padded to whole panels.
        scales: &'a [f32],
        /// Rows.
        k: usize,
        /// Columns.
        n: usize,
    },
}

impl Weights<'_> {
    fn dims(&self) -> (usize, usize, usize) {
        match self {
            Weights::F32 { data, k, n } => (data.len(), *k, *n),
            Weights::F16 { data, k, n } => (data.len(), *k, *n),
            Weights::Int8 { data, k, n, .. } => (data.len(), *k, *n),
        }
    }

    /// Columns (`n`).
    pub fn cols(&self) -> usize {
        self.dims().2
    }

    /// Scales of an int8 matrix (padded to whole panels); `None` for float weights.
    fn scales(&self) -> Option<&[f32]> {
        match self {
            Weights::Int8 { scales, .. } => Some(scales),
            _ => None,
        }
    }

    #[inline(always)]
    fn get(&self, i: usize, c: usize) -> f32 {
        let at = |k: usize| packed_index(k, i, c);
        match self {
            Weights::F32 { data, k, .. } => data[at(*k)],
            Weights::F16 { data, k, .. } => half::f16::from_bits(data[at(*k)]).to_f32(),
            // The integer alone: the kernels apply the column's scale after the sum.
            Weights::Int8 { data, k, .. } => data[at(*k)] as f32,
        }
    }
}

/// The left operand of a product: `rows` rows of a row-major matrix whose rows start
/// `stride` floats apart (`stride` >= the row's length, so a row may be a column range of
/// a wider matrix).
#[derive(Debug, Clone, Copy)]
pub struct Rows<'a> {
    /// The rows, from the first one's first element.
    pub data: &'a [f32],
    /// Floats from one row's start to the next's.
    pub stride: usize,
    /// Rows.
    pub rows: usize,
}

impl<'a> Rows<'a> {
    /// `rows` rows of `data`, `stride` floats apart.
    pub fn new(data: &'a [f32], stride: usize, rows: usize) -> Self {
        Rows { data, stride, rows }
    }
}

/// Where a product goes: rows of `data` `stride` floats apart, overwritten or added to.
#[derive(Debug)]
pub struct Out<'a> {
    /// The output rows, from the first one's first element.
    pub data: &'a mut [f32],
    /// Floats from one row's start to the next's.
    pub stride: usize,
    /// Add the product to what the rows hold (a residual connection) instead of
    /// overwriting them.
    pub accumulate: bool,
}

impl<'a> Out<'a> {
    /// Rows of `data`, `stride` apart, that the product overwrites.
    pub fn write(data: &'a mut [f32], stride: usize) -> Self {
        Out {
            data,
            stride,
            accumulate: false,
        }
    }

    /// Rows of `data`, `stride` apart, that the product is added to.
    pub fn add(data: &'a mut [f32], stride: usize) -> Self {
        Out {
            data,
            stride,
            accumulate: true,
        }
    }
}

/// `y[r, c] = (y.accumulate ? y[r, c] : 0) + bias[c] + sum_i x[r, i] * w[i, c]` for the
/// rows of `x`, on the best path.
pub fn matmul(x: Rows, w: Weights, bias: Option<&[f32]>, y: Out) {
    matmul_with(cpu::detected(), x, w, bias, y)
}

/// [`matmul`] on a chosen path; a path above [`cpu::detected`] falls back to the best one.
pub fn matmul_with(isa: Isa, x: Rows, w: Weights, bias: Option<&[f32]>, y: Out) {
    let (len, k, n) = w.dims();
    let (rows, x_stride, y_stride) = (x.rows, x.stride, y.stride);
    let need = |rows: usize, stride: usize, width: usize| {
        if rows == 0 || width == 0 {
            0
        } else {
            (rows - 1) * stride + width
        }
    };
    assert!(len >= packed_len(k, n), "matmul: weights too short");
    assert!(
        x.data.len() >= need(rows, x_stride, k) && x_stride >= k,
        "matmul: input too short"
    );
    assert!(
        y.data.len() >= need(rows, y_stride, n) && y_stride >= n,
        "matmul: output too short"
    );
    assert!(bias.is_none_or(|b| b.len() >= n), "matmul: bias too short");
    assert!(
        w.scales()
            .is_none_or(|s| s.len() >= n.div_ceil(PANEL) * PANEL),
        "matmul: scales too short"
    );
    if rows == 0 || n == 0 {
        return;
    }
    let isa = isa.min(cpu::probed_best());
    #[cfg(target_arch = "x86_64")]
    match isa {
        // SAFETY: the CPU supports AVX-512 F/BW/VL (detected) and the asserts above prove
        // that every element the kernel reads or writes lies inside its slice.
        Isa::Avx512 => return unsafe { x86::avx512(x, w, bias, y) },
        // SAFETY: as above, for AVX2, FMA and F16C.
        Isa::Avx2 => return unsafe { x86::avx2(x, w, bias, y) },
        Isa::Portable => {}
    }
    let _ = isa;
    portable(x, w, bias, y);
}

fn portable(x: Rows, w: Weights, bias: Option<&[f32]>, y: Out) {
    let (_, k, n) = w.dims();
    let Out {
        data: y,
        stride: y_stride,
        accumulate,
    } = y;
    let (rows, x, x_stride) = (x.rows, x.data, x.stride);
    for r in 0..rows {
        let yr = &mut y[r * y_stride..r * y_stride + n];
        if !accumulate {
            yr.iter_mut().for_each(|v| *v = 0.0);
        }
        if let Some(b) = bias {
            yr.iter_mut().zip(b).for_each(|(v, b)| *v += b);
        }
        let xr = &x[r * x_stride..r * x_stride + k];
        for h in 0..n.div_ceil(HALF) {
            let cols = &mut yr[h * HALF..((h + 1) * HALF).min(n)];
            match w {
                Weights::F32 { data, .. } => {
                    for (i, xi) in xr.iter().enumerate() {
                        let run = &data[packed_index(k, i, h * HALF)..][..cols.len()];
                        cols.iter_mut().zip(run).for_each(|(v, p)| *v += xi * p);
                    }
                }
                Weights::F16 { .. } => {
                    for (i, xi) in xr.iter().enumerate() {
                        for (j, v) in cols.iter_mut().enumerate() {
                            *v += xi * w.get(i, h * HALF + j);
                        }
                    }
                }
                Weights::Int8 { scales, .. } => {
                    let mut sum = [0.0f32; HALF];
                    for (i, xi) in xr.iter().enumerate() {
                        for (j, s) in sum.iter_mut().enumerate().take(cols.len()) {
                            *s += xi * w.get(i, h * HALF + j);
                        }
                    }
                    for (j, v) in cols.iter_mut().enumerate() {
                        *v += sum[j] * scales[h * HALF + j];
                    }
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{packed_index, Out, Rows, Weights, HALF, PANEL};
    use core::arch::x86_64::*;

    /// Element kinds, as the kernels' const parameter.
    const F32: u8 = 0;
    const F16: u8 = 1;
    const I8: u8 = 2;
    /// Bytes of one weight of each kind.
    const KIND_BYTES: [usize; 3] = [4, 2, 1];

    /// What every tile of one product shares.
    struct Job {
        x: *const f32,
        x_stride: usize,
        w: *const u8,
        /// Per-column scales of int8 weights (padded to whole panels), else null.
        scales: *const f32,
        /// The inner dimension (a half panel holds `k` rows of `HALF` weights).
        k: usize,
        n: usize,
        bias: *const f32,
        y: *mut f32,
        y_stride: usize,
        accumulate: bool,
    }

    #[inline(always)]
    fn mask16(n: usize, c: usize) -> __mmask16 {
        if c >= n {
            0
        } else if n - c >= 16 {
            0xFFFF
        } else {
            ((1u32 << (n - c)) - 1) as __mmask16
        }
    }

    /// What a sum of 16 columns from `c` of row `r` adds to: the old output (when
    /// accumulating) plus the bias, masked to the real columns.
    #[inline(always)]
    unsafe fn init512(j: &Job, mask: __mmask16, r: usize, c: usize) -> __m512 {
        // SAFETY (whole body): `mask` keeps the loads inside the row and the bias.
        unsafe {
            let mut v = _mm512_setzero_ps();
            if j.accumulate {
                v = _mm512_maskz_loadu_ps(mask, j.y.add(r * j.y_stride + c));
            }
            if !j.bias.is_null() {
                v = _mm512_add_ps(v, _mm512_maskz_loadu_ps(mask, j.bias.add(c)));
            }
            v
        }
    }

    /// `R` rows by `P` consecutive panels (2 registers each) from panel `b0`. With
    /// `PREFETCH`, each step over the inner dimension also asks for the matching 128
    /// bytes of the panel two after these into L2: the many-row path walks the panels in
    /// order, and the weights and key/value cache of a batch-64 step live in L3, so the
    /// first tile of a panel would otherwise wait on them (`examples/profile_step.rs`,
    /// paper size, batch 64: one panel ahead took 12 % off the step against none, two
    /// ahead 3 % more, four and eight less). L2, not L1: the panel in use and its 12 rows
    /// of x fill L1 (into L1, in-cache products lost 10 %).
    #[inline(always)]
    unsafe fn tile512<const R: usize, const P: usize, const KIND: u8, const PREFETCH: bool>(
        j: &Job,
        r0: usize,
        b0: usize,
    ) {
        // SAFETY (whole body): rows r0..r0+R < rows and panels b0..b0+P hold k * 32
        // elements each inside the packed weights; columns >= n are masked off for x, y
        // and bias, as `matmul_with` asserted.
        unsafe {
            let mut m = [[0 as __mmask16; 2]; P];
            for (p, mp) in m.iter_mut().enumerate() {
                mp[0] = mask16(j.n, (b0 + p) * PANEL);
                mp[1] = mask16(j.n, (b0 + p) * PANEL + 16);
            }
            let mut acc = [[[_mm512_setzero_ps(); 2]; P]; R];
            if KIND != I8 {
                for (r, row) in acc.iter_mut().enumerate() {
                    for (p, pan) in row.iter_mut().enumerate() {
                        for (h, a) in pan.iter_mut().enumerate() {
                            *a = init512(j, m[p][h], r0 + r, (b0 + p) * PANEL + 16 * h);
                        }
                    }
                }
            }
            for i in 0..j.k {
                let mut wv = [[_mm512_setzero_ps(); 2]; P];
                if PREFETCH {
                    // A hint only: it never faults, so past the last panel the address
                    // (formed with `wrapping_add`, never read) is harmless.
                    let bytes = KIND_BYTES[KIND as usize];
                    for h in 0..2 {
                        let c = (b0 + 2 * P) * PANEL + HALF * h;
                        let next = packed_index(j.k, i, c) * bytes;
                        _mm_prefetch::<_MM_HINT_T1>(j.w.wrapping_add(next).cast());
                    }
                }
                for (p, pw) in wv.iter_mut().enumerate() {
                    for (h, v) in pw.iter_mut().enumerate() {
                        let at = packed_index(j.k, i, (b0 + p) * PANEL + HALF * h);
                        *v = match KIND {
                            F16 => _mm512_cvtph_ps(_mm256_loadu_si256(
                                j.w.cast::<u16>().add(at).cast(),
                            )),
                            I8 => _mm512_cvtepi32_ps(_mm512_cvtepi8_epi32(_mm_loadu_si128(
                                j.w.cast::<i8>().add(at).cast(),
                            ))),
                            _ => _mm512_loadu_ps(j.w.cast::<f32>().add(at)),
                        };
                    }
                }
                for (r, row) in acc.iter_mut().enumerate() {
                    let xb = _mm512_set1_ps(*j.x.add((r0 + r) * j.x_stride + i));
                    for (pan, pw) in row.iter_mut().zip(&wv) {
                        for (a, v) in pan.iter_mut().zip(pw) {
                            *a = _mm512_fmadd_ps(xb, *v, *a);
                        }
                    }
                }
            }
            for (r, row) in acc.iter().enumerate() {
                for (p, pan) in row.iter().enumerate() {
                    for (h, a) in pan.iter().enumerate() {
                        let c = (b0 + p) * PANEL + 16 * h;
                        let out = if KIND == I8 {
                            let start = init512(j, m[p][h], r0 + r, c);
                            _mm512_fmadd_ps(*a, _mm512_loadu_ps(j.scales.add(c)), start)
                        } else {
                            *a
                        };
                        _mm512_mask_storeu_ps(j.y.add((r0 + r) * j.y_stride + c), m[p][h], out);
                    }
                }
            }
        }
    }

    #[inline(always)]
    unsafe fn run512<const KIND: u8>(j: &Job, rows: usize) {
        let panels = j.n.div_ceil(PANEL);
        // SAFETY (whole body): every tile stays inside rows and panels.
        unsafe {
            if rows < 4 {
                // Few rows: two panels at a time keep four accumulators in flight.
                for r in 0..rows {
                    let mut b = 0;
                    while b + 2 <= panels {
                        tile512::<1, 2, KIND, false>(j, r, b);
                        b += 2;
                    }
                    if b < panels {
                        tile512::<1, 1, KIND, false>(j, r, b);
                    }
                }
                return;
            }
            // Up to 12 rows a tile: 24 accumulators of the 32 registers, so each panel of
            // weights is read once per 12 rows, while the next one is fetched into L2.
            for b in 0..panels {
                let mut r0 = 0;
                while r0 + 12 <= rows {
                    tile512::<12, 1, KIND, true>(j, r0, b);
                    r0 += 12;
                }
                match rows - r0 {
                    11 => tile512::<11, 1, KIND, true>(j, r0, b),
                    10 => tile512::<10, 1, KIND, true>(j, r0, b),
                    9 => tile512::<9, 1, KIND, true>(j, r0, b),
                    8 => tile512::<8, 1, KIND, true>(j, r0, b),
                    7 => tile512::<7, 1, KIND, true>(j, r0, b),
                    6 => tile512::<6, 1, KIND, true>(j, r0, b),
                    5 => tile512::<5, 1, KIND, true>(j, r0, b),
                    4 => tile512::<4, 1, KIND, true>(j, r0, b),
                    3 => tile512::<3, 1, KIND, true>(j, r0, b),
                    2 => tile512::<2, 1, KIND, true>(j, r0, b),
                    1 => tile512::<1, 1, KIND, true>(j, r0, b),
                    _ => {}
                }
            }
        }
    }

    fn job(x: Rows, w: &Weights, bias: Option<&[f32]>, y: Out) -> (Job, u8) {
        let (wp, k, n, kind): (*const u8, usize, usize, u8) = match *w {
            Weights::F32 { data, k, n } => (data.as_ptr().cast(), k, n, F32),
            Weights::F16 { data, k, n } => (data.as_ptr().cast(), k, n, F16),
            Weights::Int8 { data, k, n, .. } => (data.as_ptr().cast(), k, n, I8),
        };
        let scales = w.scales().map_or(core::ptr::null(), <[f32]>::as_ptr);
        let bias = bias.map_or(core::ptr::null(), <[f32]>::as_ptr);
        (
            Job {
                x: x.data.as_ptr(),
                x_stride: x.stride,
                w: wp,
                scales,
                k,
                n,
                bias,
                y: y.data.as_mut_ptr(),
                y_stride: y.stride,
                accumulate: y.accumulate,
            },
            kind,
        )
    }

    #[target_feature(enable = "avx512f,avx512bw,avx512vl,fma,f16c")]
    pub(super) unsafe fn avx512(x: Rows, w: Weights, bias: Option<&[f32]>, y: Out) {
        let rows = x.rows;
        let (j, kind) = job(x, &w, bias, y);
        // SAFETY: the caller checked the shapes (scales included) and the CPU features.
        unsafe {
            match kind {
                F16 => run512::<F16>(&j, rows),
                I8 => run512::<I8>(&j, rows),
                _ => run512::<F32>(&j, rows),
            }
        }
    }

    /// AVX2 tile: `R` rows by `C` registers of 8 columns from column `c0` of panel `b`
    /// (`C` = 4: the whole panel; `C` = 2: one half, `c0` 0 or 16). AVX2 has 16 registers:
    /// the many-row tile, 6 rows by one half, holds 12 accumulators, 2 weight registers and
    /// the broadcast, so each weight loaded (and, for f16 and int8, converted) serves 6
    /// rows; 3 rows by a whole panel would need 17 and reload weights from L1 on every
    /// FMA. Columns past `n` in the last panel go through a bounce buffer, since AVX2 has
    /// no cheap masked load and store. With `PREFETCH`, each step over the inner dimension
    /// asks for the matching weights of the same half one panel ahead into L2, as the
    /// AVX-512 tile does (the weights of a batch-64 step live in L3).
    #[inline(always)]
    unsafe fn tile256<const R: usize, const C: usize, const KIND: u8, const PREFETCH: bool>(
        j: &Job,
        r0: usize,
        (b, c0): (usize, usize),
    ) {
        // SAFETY (whole body): rows and the panel lie inside the slices; the columns past
        // n are read and written only in the local bounce buffers.
        unsafe {
            let col = b * PANEL + c0;
            let valid = (j.n - col).min(8 * C);
            let full = valid == 8 * C;
            // What the sum adds to: the old output (when accumulating) plus the bias.
            let start = |r: usize, h: usize| -> __m256 {
                let at = (r0 + r) * j.y_stride + col + 8 * h;
                if full {
                    let mut v = if j.accumulate {
                        _mm256_loadu_ps(j.y.add(at))
                    } else {
                        _mm256_setzero_ps()
                    };
                    if !j.bias.is_null() {
                        v = _mm256_add_ps(v, _mm256_loadu_ps(j.bias.add(col + 8 * h)));
                    }
                    return v;
                }
                let mut s = [0.0f32; 8];
                for (c, v) in s.iter_mut().enumerate().take(valid.saturating_sub(8 * h)) {
                    if j.accumulate {
                        *v = *j.y.add(at + c);
                    }
                    if !j.bias.is_null() {
                        *v += *j.bias.add(col + 8 * h + c);
                    }
                }
                _mm256_loadu_ps(s.as_ptr())
            };
            let mut acc = [[_mm256_setzero_ps(); C]; R];
            if KIND != I8 {
                for (r, row) in acc.iter_mut().enumerate() {
                    for (h, a) in row.iter_mut().enumerate() {
                        *a = start(r, h);
                    }
                }
            }
            let bytes = KIND_BYTES[KIND as usize];
            // Register `h` covers the 8 columns from `col + 8h`, which lie in one half.
            let run = |i: usize, h: usize| packed_index(j.k, i, col + 8 * h);
            for i in 0..j.k {
                if PREFETCH {
                    // A hint only: it never faults, so past the last panel the address
                    // (formed with `wrapping_add`, never read) is harmless. The same half
                    // of the next panel starts `k * PANEL` elements on.
                    let next = (run(i, 0) + j.k * PANEL) * bytes;
                    _mm_prefetch::<_MM_HINT_T1>(j.w.wrapping_add(next).cast());
                }
                let mut wv = [_mm256_setzero_ps(); C];
                for (h, v) in wv.iter_mut().enumerate() {
                    let at = run(i, h);
                    *v = match KIND {
                        F16 => _mm256_cvtph_ps(_mm_loadu_si128(j.w.cast::<u16>().add(at).cast())),
                        I8 => _mm256_cvtepi32_ps(_mm256_cvtepi8_epi32(_mm_loadl_epi64(
                            j.w.cast::<i8>().add(at).cast(),
                        ))),
                        _ => _mm256_loadu_ps(j.w.cast::<f32>().add(at)),
                    };
                }
                for (r, row) in acc.iter_mut().enumerate() {
                    let xb = _mm256_set1_ps(*j.x.add((r0 + r) * j.x_stride + i));
                    for (a, v) in row.iter_mut().zip(&wv) {
                        *a = _mm256_fmadd_ps(xb, *v, *a);
                    }
                }
            }
            for (r, row) in acc.iter().enumerate() {
                for (h, a) in row.iter().enumerate() {
                    let v = if KIND == I8 {
                        _mm256_fmadd_ps(*a, _mm256_loadu_ps(j.scales.add(col + 8 * h)), start(r, h))
                    } else {
                        *a
                    };
                    let at = (r0 + r) * j.y_stride + col + 8 * h;
                    if full {
                        _mm256_storeu_ps(j.y.add(at), v);
                    } else {
                        let mut out = [0.0f32; 8];
                        _mm256_storeu_ps(out.as_mut_ptr(), v);
                        for (c, o) in out.iter().enumerate().take(valid.saturating_sub(8 * h)) {
                            *j.y.add(at + c) = *o;
                        }
                    }
                }
            }
        }
    }

    #[inline(always)]
    unsafe fn run256<const KIND: u8>(j: &Job, rows: usize) {
        let panels = j.n.div_ceil(PANEL);
        // SAFETY (whole body): every tile stays inside rows and panels; a half starting
        // at or past `n` is skipped.
        unsafe {
            if rows < 3 {
                // Few rows: a whole panel a row keeps four accumulators in flight, and the
                // step streams its weights once.
                for b in 0..panels {
                    for r in 0..rows {
                        tile256::<1, 4, KIND, false>(j, r, (b, 0));
                    }
                }
                return;
            }
            for b in 0..panels {
                for c0 in [0, 16] {
                    if b * PANEL + c0 >= j.n {
                        break;
                    }
                    let mut r0 = 0;
                    while r0 + 6 <= rows {
                        tile256::<6, 2, KIND, true>(j, r0, (b, c0));
                        r0 += 6;
                    }
                    match rows - r0 {
                        5 => tile256::<5, 2, KIND, true>(j, r0, (b, c0)),
                        4 => tile256::<4, 2, KIND, true>(j, r0, (b, c0)),
                        3 => tile256::<3, 2, KIND, true>(j, r0, (b, c0)),
                        2 => tile256::<2, 2, KIND, true>(j, r0, (b, c0)),
                        1 => tile256::<1, 2, KIND, true>(j, r0, (b, c0)),
                        _ => {}
                    }
                }
            }
        }
    }

    #[target_feature(enable = "avx2,fma,f16c")]
    pub(super) unsafe fn avx2(x: Rows, w: Weights, bias: Option<&[f32]>, y: Out) {
        let rows = x.rows;
        let (j, kind) = job(x, &w, bias, y);
        // SAFETY: the caller checked the shapes (scales included) and the CPU features.
        unsafe {
            match kind {
                F16 => run256::<F16>(&j, rows),
                I8 => run256::<I8>(&j, rows),
                _ => run256::<F32>(&j, rows),
            }
        }
    }
}
