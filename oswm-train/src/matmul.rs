//! Row-major matrix products over the `gemm` crate (AVX-512 microkernels with the
//! `x86-v4` feature), single-threaded: the trainer parallelises over sequences instead.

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

/// `c[m, n] = acc * c + a[m, k] * b[k, n]` with `acc` 0 or 1; `c` has row stride `ldc`.
pub fn matmul(
    c: &mut [f32],
    ldc: usize,
    a: View,
    b: View,
    mdim: usize,
    ndim: usize,
    kdim: usize,
    accumulate: bool,
) {
    if mdim == 0 || ndim == 0 {
        return;
    }
    let (ars, acs) = strides(&a);
    let (brs, bcs) = strides(&b);
    check(a.data.len(), mdim, kdim, ars, acs, "lhs");
    check(b.data.len(), kdim, ndim, brs, bcs, "rhs");
    check(c.len(), mdim, ndim, ldc as isize, 1, "dst");
    if kdim == 0 {
        if !accumulate {
            for r in 0..mdim {
                c[r * ldc..r * ldc + ndim].iter_mut().for_each(|v| *v = 0.0);
            }
        }
        return;
    }
    // SAFETY: the three `check` calls prove that every element the product reads or
    // writes lies inside its slice; `c` is borrowed mutably, so it cannot alias `a` or `b`.
    unsafe {
        gemm::gemm(
            mdim,
            ndim,
            kdim,
            c.as_mut_ptr(),
            1,
            ldc as isize,
            accumulate,
            a.data.as_ptr(),
            acs,
            ars,
            b.data.as_ptr(),
            bcs,
            brs,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        )
    }
}
