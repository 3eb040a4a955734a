//! `oswm-matmul`: the row-major matrix products of training (the trainer, the MLP
//! baselines, the benchmarks' matmul peak), single-threaded (the trainer parallelises
//! over sequences instead), on one of several paths:
//! - f32 over the `gemm` crate (AVX-512 or AVX2 microkernels, picked at run time): the
//!   reference, the fallback, and what the gradient check runs against;
//! - bf16 inputs with f32 accumulation (the operands rounded to nearest-even bf16 once,
//!   packed as in `pack.rs`), on AMX tiles, on AVX512-BF16's `vdpbf16ps`, or in plain
//!   Rust as their oracle.

pub mod aligned;
mod kernels;
pub mod pack;

pub use aligned::Aligned;

use kernels::BlockOperands;
use pack::{PackedA, PackedB, BLOCK, PANEL};
use std::cell::RefCell;

/// A row-major matrix view: `data[row * ld + col]`, optionally read transposed.
#[derive(Clone, Copy)]
pub struct View<'a> {
    /// The storage.
    pub data: &'a [f32],
    /// Leading dimension (row stride).
    pub ld: usize,
    /// Read as the transpose.
    pub t: bool,
}

/// `v` as a plain matrix with row stride `ld`.
pub fn m(data: &[f32], ld: usize) -> View<'_> {
    View { data, ld, t: false }
}

/// `v` transposed, with row stride `ld` in storage.
pub fn mt(data: &[f32], ld: usize) -> View<'_> {
    View { data, ld, t: true }
}

fn strides(v: &View) -> (isize, isize) {
    if v.t {
        (1, v.ld as isize)
    } else {
        (v.ld as isize, 1)
    }
}

fn check(len: usize, rows: usize, cols: usize, rs: isize, cs: isize, what: &str) {
    if rows == 0 || cols == 0 {
        return;
    }
    let last = (rows - 1) as isize * rs + (cols - 1) as isize * cs;
    assert!(
        last >= 0 && (last as usize) < len,
        "{what}: matrix view out of bounds"
    );
}

/// Which kernels a product runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MatmulPath {
    /// f32 over `gemm`.
    F32,
    /// bf16 products in plain Rust (slow; the oracle of the two below).
    Bf16Portable,
    /// bf16 with AVX512-BF16 (`vdpbf16ps`, 16 lanes of f32 a step).
    Avx512Bf16,
    /// bf16 on AMX tiles (`tdpbf16ps`, a 16 x 16 x 32 product a step).
    AmxBf16,
}

impl MatmulPath {
    /// Every path, slowest bf16 first.
    pub const ALL: [MatmulPath; 4] = [
        MatmulPath::F32,
        MatmulPath::Bf16Portable,
        MatmulPath::Avx512Bf16,
        MatmulPath::AmxBf16,
    ];

    /// Whether this CPU (and OS) runs the path.
    pub fn available(self) -> bool {
        match self {
            MatmulPath::F32 | MatmulPath::Bf16Portable => true,
            #[cfg(target_arch = "x86_64")]
            MatmulPath::Avx512Bf16 => {
                AVX512_BUILT && {
                    let f = oswm_cpu::features();
                    f.avx512f && f.avx512bf16
                }
            }
            #[cfg(target_arch = "x86_64")]
            MatmulPath::AmxBf16 => AVX512_BUILT && kernels::amx::available(),
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The fastest bf16 path this machine has in hardware: AMX, else AVX512-BF16.
    pub fn fastest_bf16() -> Option<MatmulPath> {
        [MatmulPath::AmxBf16, MatmulPath::Avx512Bf16]
            .into_iter()
            .find(|p| p.available())
    }

    /// Whether the operands are rounded to bf16.
    pub fn is_bf16(self) -> bool {
        self != MatmulPath::F32
    }

    /// A short description, for progress lines and benchmarks.
    pub fn describe(self) -> &'static str {
        match self {
            MatmulPath::F32 => "f32 (gemm)",
            MatmulPath::Bf16Portable => "bf16 (portable)",
            MatmulPath::Avx512Bf16 => "bf16 (AVX512-BF16)",
            MatmulPath::AmxBf16 => "bf16 (AMX)",
        }
    }

    /// [`matmul`] on this path. Panics if the path is not [`MatmulPath::available`] or a
    /// view is out of bounds.
    pub fn matmul(
        self,
        c: &mut [f32],
        ldc: usize,
        a: View,
        b: View,
        [mdim, ndim, kdim]: [usize; 3],
        accumulate: bool,
    ) {
        match self {
            MatmulPath::F32 => matmul(c, ldc, a, b, [mdim, ndim, kdim], accumulate),
            _ => bf16_matmul(
                self,
                (c, ldc),
                a,
                Operand::View(b),
                [mdim, ndim, kdim],
                Finish {
                    accumulate,
                    then: None,
                },
            ),
        }
    }
}

/// A right-hand operand `[k, n]` prepared once for several products on one path (the
/// keys and values of attention, which every query tile multiplies): packed to bf16 for
/// the bf16 paths, borrowed as it is for f32.
pub struct Rhs<'a> {
    view: View<'a>,
    k: usize,
    n: usize,
    path: MatmulPath,
    packed: Option<PackedB>,
}

impl MatmulPath {
    /// `b` (`[k, n]`) prepared for [`MatmulPath::matmul_rhs`] on this path.
    pub fn rhs<'a>(self, b: View<'a>, k: usize, n: usize) -> Rhs<'a> {
        let (brs, bcs) = strides(&b);
        check(b.data.len(), k, n, brs, bcs, "rhs");
        let packed = self.is_bf16().then(|| {
            let mut p = PackedB::default();
            p.pack(b, k, n, self != MatmulPath::Bf16Portable);
            p
        });
        Rhs {
            view: b,
            k,
            n,
            path: self,
            packed,
        }
    }

    /// [`MatmulPath::matmul`] with a prepared right-hand operand; `a` is `[m, b.k]`.
    pub fn matmul_rhs(
        self,
        c: &mut [f32],
        ldc: usize,
        a: View,
        b: &Rhs,
        mdim: usize,
        accumulate: bool,
    ) {
        self.matmul_rhs_then(
            c,
            ldc,
            a,
            b,
            mdim,
            Finish {
                accumulate,
                then: None,
            },
        );
    }

    /// [`MatmulPath::matmul_rhs`], then `finish.then` over every row of C once (see
    /// [`Epilogue`]); `finish.accumulate` as `accumulate` there.
    pub fn matmul_rhs_then(
        self,
        c: &mut [f32],
        ldc: usize,
        a: View,
        b: &Rhs,
        mdim: usize,
        finish: Finish,
    ) {
        assert_eq!(self, b.path, "operand prepared for another path");
        match &b.packed {
            None => {
                matmul(c, ldc, a, b.view, [mdim, b.n, b.k], finish.accumulate);
                if let Some(then) = finish.then {
                    for r in 0..mdim {
                        then(r, 0, &mut c[r * ldc..r * ldc + b.n]);
                    }
                }
            }
            Some(packed) => bf16_matmul(
                self,
                (c, ldc),
                a,
                Operand::Packed(packed),
                [mdim, b.n, b.k],
                finish,
            ),
        }
    }
}

/// An element-wise step fused into a product (the activation's derivative after the
/// backward product of the layer above it): called as `then(row, col, values)` with
/// `values` the finished `C[row][col..col + values.len()]`, once for every element of C.
/// The bf16 paths call it on each 32 x 32 block as soon as the block is final, while it
/// is in L1, instead of in a separate pass over C from memory; the f32 path after the
/// product, a row at a time.
pub type Epilogue<'a> = &'a dyn Fn(usize, usize, &mut [f32]);

/// How a product ends: added to C or written over it, and an optional [`Epilogue`].
#[derive(Clone, Copy)]
pub struct Finish<'a> {
    /// `C += A B` instead of `C = A B`.
    pub accumulate: bool,
    /// Applied to C's finished values.
    pub then: Option<Epilogue<'a>>,
}

/// Whether this build holds the AVX-512 code (the `avx512` feature, on by default). Off,
/// no AVX-512 instruction runs whatever the CPU: gemm has only its AVX2 + FMA
/// microkernels, the bf16 paths are not [`MatmulPath::available`] and
/// [`multiversion!`] skips its AVX-512 copy, so an AVX-512 machine runs what an AVX2-only
/// one runs (for timing that machine's paths where none is at hand).
pub const AVX512_BUILT: bool = cfg!(feature = "avx512");

/// Whether [`multiversion!`] functions run their AVX-512 copy here: the build holds it
/// and the CPU has AVX-512 F and VL and FMA.
#[inline]
pub fn avx512_copies_run() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        let f = oswm_cpu::features();
        AVX512_BUILT && f.avx512f && f.avx512vl && f.fma
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// Whether [`multiversion!`] functions run their AVX2 + FMA copy here (where they run no
/// AVX-512 one): the CPU has AVX2 and FMA.
#[inline]
pub fn avx2_copies_run() -> bool {
    let f = oswm_cpu::features();
    f.avx2 && f.fma
}

/// What the element-wise and f32 kernels of this build run on here, for figures that must
/// say which code gave them: "AVX-512", "AVX2 + FMA" or "baseline".
pub fn vector_isa() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if avx512_copies_run() {
            return "AVX-512";
        }
        if avx2_copies_run() {
            return if AVX512_BUILT {
                "AVX2 + FMA"
            } else {
                "AVX2 + FMA (built without AVX-512)"
            };
        }
    }
    "baseline"
}

/// The CPU's model name as Linux reports it (`/proc/cpuinfo`), for figures that must
/// say which CPU gave them; "unknown CPU" elsewhere.
pub fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            let line = s.lines().find(|l| l.starts_with("model name"))?;
            Some(line.split(':').nth(1)?.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

/// Depth of one AMX pass over C: a block of A is then 32 x 256 bf16 (16 KB, in L1).
const K_CHUNK: usize = 256;

/// B as given, or packed already.
#[derive(Clone, Copy)]
enum Operand<'a> {
    View(View<'a>),
    Packed(&'a PackedB),
}

/// Packed operands and one block of C, reused by every bf16 product of a thread.
struct Scratch {
    a: PackedA,
    b: PackedB,
    block: Box<[f32; BLOCK * BLOCK]>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = RefCell::new(Scratch {
        a: PackedA::default(),
        b: PackedB::default(),
        block: Box::new([0.0; BLOCK * BLOCK]),
    });
}

fn bf16_matmul(
    path: MatmulPath,
    (c, ldc): (&mut [f32], usize),
    a: View,
    b: Operand,
    [mdim, ndim, kdim]: [usize; 3],
    Finish { accumulate, then }: Finish,
) {
    if mdim == 0 || ndim == 0 {
        return;
    }
    let b_view = match b {
        Operand::View(b) => Some(b),
        Operand::Packed(_) => None,
    };
    check_views((c, ldc), a, b_view, [mdim, ndim, kdim]);
    assert!(
        path.available(),
        "{} is not available here",
        path.describe()
    );
    let vector = path != MatmulPath::Bf16Portable;
    SCRATCH.with_borrow_mut(|scratch| {
        let Scratch {
            a: pa,
            b: own_b,
            block,
        } = scratch;
        pa.pack(a, mdim, kdim, vector);
        let pb: &PackedB = match b {
            Operand::Packed(p) => p,
            Operand::View(b) => {
                own_b.pack(b, kdim, ndim, vector);
                own_b
            }
        };
        assert_eq!(pa.depth(), pb.depth(), "operands of different depth");
        #[cfg(target_arch = "x86_64")]
        let tiles = match path {
            MatmulPath::AmxBf16 => kernels::amx::Tiles::configure(),
            _ => None,
        };
        let kp = pa.depth();
        // AMX splits the depth into chunks of K_CHUNK so that a block of A stays in L1
        // across the columns; the other kernels and the edge blocks take it whole.
        // (A depth of 0 still takes one pass, which writes the zeros or leaves C as is.)
        let chunk = match path {
            MatmulPath::AmxBf16 => K_CHUNK,
            _ => kp.max(1),
        };
        for k0 in (0..kp.max(1)).step_by(chunk) {
            for i0 in (0..pa.rows()).step_by(BLOCK) {
                for j0 in (0..pb.cols()).step_by(BLOCK) {
                    let interior = i0 + BLOCK <= mdim && j0 + BLOCK <= ndim;
                    let mut op = BlockOperands {
                        a: pa.block(i0),
                        b0: pb.panel(j0),
                        b1: pb.panel(j0 + PANEL),
                        kp,
                        k_begin: 0,
                        k_end: kp,
                    };
                    match path {
                        #[cfg(target_arch = "x86_64")]
                        MatmulPath::AmxBf16 if interior => {
                            (op.k_begin, op.k_end) = (k0, (k0 + K_CHUNK).min(kp));
                            let tiles = tiles.as_ref().expect("AMX configured");
                            let acc = accumulate || k0 > 0;
                            tiles.block_into(op, &mut c[i0 * ldc + j0..], ldc, acc);
                            if let (Some(then), true) = (then, op.k_end == kp) {
                                for r in i0..i0 + BLOCK {
                                    then(r, j0, &mut c[r * ldc + j0..r * ldc + j0 + BLOCK]);
                                }
                            }
                            continue;
                        }
                        _ if k0 > 0 => continue,
                        #[cfg(target_arch = "x86_64")]
                        MatmulPath::AmxBf16 => {
                            tiles.as_ref().expect("AMX configured").block(op, block)
                        }
                        #[cfg(target_arch = "x86_64")]
                        // SAFETY: `available()` confirmed AVX-512 F and AVX512-BF16 above;
                        // the packed operands have the block's shape (the packers pad them).
                        MatmulPath::Avx512Bf16 => unsafe { kernels::block_avx512bf16(op, block) },
                        _ => kernels::block_portable(op, block),
                    }
                    let rows = BLOCK.min(mdim - i0);
                    let cols = BLOCK.min(ndim - j0);
                    for r in 0..rows {
                        let dst = &mut c[(i0 + r) * ldc + j0..(i0 + r) * ldc + j0 + cols];
                        let src = &block[r * BLOCK..r * BLOCK + cols];
                        if accumulate {
                            dst.iter_mut().zip(src).for_each(|(d, s)| *d += s);
                        } else {
                            dst.copy_from_slice(src);
                        }
                        if let Some(then) = then {
                            then(i0 + r, j0, dst);
                        }
                    }
                }
            }
        }
    });
}

/// Panics unless `a` (`[m, k]`), `b` (`[k, n]`, when given as a view) and `c` (`[m, n]`
/// at row stride `ldc`) lie inside their slices.
fn check_views(
    (c, ldc): (&[f32], usize),
    a: View,
    b: Option<View>,
    [mdim, ndim, kdim]: [usize; 3],
) {
    let (ars, acs) = strides(&a);
    check(a.data.len(), mdim, kdim, ars, acs, "lhs");
    if let Some(b) = b {
        let (brs, bcs) = strides(&b);
        check(b.data.len(), kdim, ndim, brs, bcs, "rhs");
    }
    check(c.len(), mdim, ndim, ldc as isize, 1, "dst");
}

/// `c[m, n] = acc * c + a[m, k] * b[k, n]` with `acc` 0 or 1 and `dims = [m, n, k]`; `c`
/// has row stride `ldc`.
pub fn matmul(
    c: &mut [f32],
    ldc: usize,
    a: View,
    b: View,
    [mdim, ndim, kdim]: [usize; 3],
    accumulate: bool,
) {
    if mdim == 0 || ndim == 0 {
        return;
    }
    check_views((c, ldc), a, Some(b), [mdim, ndim, kdim]);
    let (ars, acs) = strides(&a);
    let (brs, bcs) = strides(&b);
    if kdim == 0 {
        if !accumulate {
            for r in 0..mdim {
                c[r * ldc..r * ldc + ndim].iter_mut().for_each(|v| *v = 0.0);
            }
        }
        return;
    }
    // gemm's kernels prefer a column-major destination: as its `gemm::gemm` front end
    // does, a row-major C (column stride 1 below its row stride) is computed as
    // C^T = B^T A^T, the operands' roles and strides swapped, so the products are
    // bit for bit the front end's. The strides here are never negative (views).
    let (dst_cs, dst_rs) = (1isize, ldc as isize);
    let transpose = dst_cs < dst_rs;
    let (m, n, dst_cs, dst_rs, lhs, lhs_cs, lhs_rs, rhs, rhs_cs, rhs_rs) = if transpose {
        (
            ndim,
            mdim,
            dst_rs,
            dst_cs,
            b.data.as_ptr(),
            brs,
            bcs,
            a.data.as_ptr(),
            ars,
            acs,
        )
    } else {
        (
            mdim,
            ndim,
            dst_cs,
            dst_rs,
            a.data.as_ptr(),
            acs,
            ars,
            b.data.as_ptr(),
            bcs,
            brs,
        )
    };
    // SAFETY: the three `check` calls prove that every element the product reads or
    // writes lies inside its slice; `c` is borrowed mutably, so it cannot alias `a` or `b`.
    unsafe {
        gemm_f32::gemm::f32::get_gemm_fn()(
            m,
            n,
            kdim,
            c.as_mut_ptr(),
            dst_cs,
            dst_rs,
            accumulate,
            lhs,
            lhs_cs,
            lhs_rs,
            rhs,
            rhs_cs,
            rhs_rs,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm_common::Parallelism::None,
        )
    }
}

/// Defines `pub fn $name(args)` running `$body` through an AVX-512 copy where available,
/// else an AVX2 + FMA copy, else the baseline build. Rust contracts no multiply-add into
/// an FMA and reorders no float sums, so every copy computes the same bits.
#[macro_export]
macro_rules! multiversion {
    ($(#[$m:meta])* pub fn $name:ident($($arg:ident: $t:ty),*) $body:block) => {
        $crate::multiversion! { $(#[$m])* pub fn $name($($arg: $t),*) -> () $body }
    };
    ($(#[$m:meta])* pub fn $name:ident($($arg:ident: $t:ty),*) -> $ret:ty $body:block) => {
        $(#[$m])*
        pub fn $name($($arg: $t),*) -> $ret {
            #[inline(always)]
            fn imp($($arg: $t),*) -> $ret $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
                unsafe fn v4($($arg: $t),*) -> $ret {
                    imp($($arg),*)
                }
                if $crate::avx512_copies_run() {
                    // SAFETY: `avx512_copies_run` detected the features `v4` is compiled for.
                    return unsafe { v4($($arg),*) };
                }
                // The AMD EPYC machines this project also gets have AVX2 and FMA only.
                #[target_feature(enable = "avx2,fma")]
                unsafe fn v3($($arg: $t),*) -> $ret {
                    imp($($arg),*)
                }
                if $crate::avx2_copies_run() {
                    // SAFETY: the features `v3` is compiled for were detected just above.
                    return unsafe { v3($($arg),*) };
                }
            }
            imp($($arg),*)
        }
    };
}
