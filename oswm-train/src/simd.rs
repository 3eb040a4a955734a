//! Runtime dispatch of the trainer's element-wise loops to AVX-512 where the CPU has it.
//!
//! Without target-cpu flags the compiler emits SSE2; `oswm_matmul::multiversion!`
//! compiles the same body a second time with AVX-512 enabled and picks it at run time. The matmuls already
//! dispatch inside `gemm`; these loops (softmax, GELU and its derivative, the softmax
//! backward) were about a fifth of a training step with SSE2 (`benches/train_step.rs`).

use oswm_infer::kernels::{exp, gelu, ERF_A, ERF_P};
use oswm_matmul::multiversion;

multiversion! {
    /// Softmax of every row of `cols` scores times `scale`, in place; `lse[r]` receives
    /// row `r`'s log-sum-exp (of the scaled scores), from which
    /// [`softmax_recompute`] rebuilds the probabilities in the backward pass.
    pub fn softmax_rows(s: &mut [f32], cols: usize, scale: f32, lse: &mut [f32]) {
        for (row, lse) in s.chunks_exact_mut(cols).zip(lse.iter_mut()) {
            let mut mx = [f32::NEG_INFINITY; 16];
            let mut it = row.chunks_exact_mut(16);
            for c in &mut it {
                for k in 0..16 {
                    c[k] *= scale;
                    mx[k] = mx[k].max(c[k]);
                }
            }
            let rest = it.into_remainder();
            rest.iter_mut().for_each(|x| *x *= scale);
            let m = rest.iter().chain(mx.iter()).copied().fold(f32::NEG_INFINITY, f32::max);
            let mut acc = [0.0f32; 16];
            let mut it = row.chunks_exact_mut(16);
            for c in &mut it {
                for k in 0..16 {
                    c[k] = exp(c[k] - m);
                    acc[k] += c[k];
                }
            }
            let mut total: f32 = acc.iter().sum();
            for x in it.into_remainder() {
                *x = exp(*x - m);
                total += *x;
            }
            let inv = 1.0 / total;
            row.iter_mut().for_each(|x| *x *= inv);
            *lse = m + total.ln();
        }
    }
}

multiversion! {
    /// The probabilities [`softmax_rows`] made, again from the raw scores:
    /// `s = exp(s * scale - lse[row])`.
    pub fn softmax_recompute(s: &mut [f32], cols: usize, scale: f32, lse: &[f32]) {
        for (row, &l) in s.chunks_exact_mut(cols).zip(lse) {
            row.iter_mut().for_each(|x| *x = exp(*x * scale - l));
        }
    }
}

multiversion! {
    /// `out = gelu(pre)` element-wise.
    pub fn gelu_into(pre: &[f32], out: &mut [f32]) {
        for (o, x) in out.iter_mut().zip(pre) {
            *o = gelu(*x);
        }
    }
}

multiversion! {
    /// `d *= gelu'(pre)` element-wise, with `gelu'(x) = Phi(x) + x phi(x)`.
    ///
    /// `erf`'s Abramowitz-Stegun form (as in `oswm_infer::kernels::erf`) needs
    /// `exp(-(x / sqrt 2)^2) = exp(-x^2 / 2)`, which is also the density's: one `exp`
    /// serves both.
    pub fn gelu_backward(pre: &[f32], d: &mut [f32]) {
        const INV_SQRT_2PI: f32 = 0.398_942_3;
        for (g, &x) in d.iter_mut().zip(pre) {
            let e = exp(-0.5 * x * x);
            let t = 1.0 / (1.0 + ERF_P * x.abs() * std::f32::consts::FRAC_1_SQRT_2);
            let poly = ((((ERF_A[4] * t + ERF_A[3]) * t + ERF_A[2]) * t + ERF_A[1]) * t
                + ERF_A[0])
                * t;
            let erf = (1.0 - poly * e).copysign(x);
            *g *= 0.5 * (1.0 + erf) + x * INV_SQRT_2PI * e;
        }
    }
}

multiversion! {
    /// Softmax backward for rows of `cols`: `ds = a * (ds - rowsum(ds * a)) * scale`,
    /// where `ds` holds the gradient of the probabilities on entry.
    pub fn softmax_backward(ds: &mut [f32], a: &[f32], cols: usize, scale: f32) {
        for (drow, arow) in ds.chunks_exact_mut(cols).zip(a.chunks_exact(cols)) {
            let mut acc = [0.0f32; 16];
            let mut dc = drow.chunks_exact(16);
            let mut ac = arow.chunks_exact(16);
            for (x, y) in (&mut dc).zip(&mut ac) {
                for k in 0..16 {
                    acc[k] += x[k] * y[k];
                }
            }
            let mut dot: f32 = acc.iter().sum();
            for (x, y) in dc.remainder().iter().zip(ac.remainder()) {
                dot += x * y;
            }
            for (dv, av) in drow.iter_mut().zip(arow) {
                *dv = av * (*dv - dot) * scale;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    /// GELU's exact derivative in f64, from libm's `erf` (independent of the kernels).
    fn gelu_derivative(x: f64) -> f64 {
        let cdf = 0.5 * (1.0 + libm::erf(x / std::f64::consts::SQRT_2));
        let pdf = (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt();
        cdf + x * pdf
    }

    #[test]
    fn gelu_backward_is_the_exact_derivative_times_the_gradient() {
        // Dense over [-8, 8] plus the tails, with gradients of both signs.
        let pre: Vec<f32> = (0..=1600)
            .map(|i| -8.0 + i as f32 * 0.01)
            .chain([-30.0, -12.5, 12.5, 30.0])
            .collect();
        let grad: Vec<f32> = (0..pre.len()).map(|i| 1.5 - (i % 3) as f32).collect();
        let mut d = grad.clone();
        super::gelu_backward(&pre, &mut d);
        for ((&x, &g), &got) in pre.iter().zip(&grad).zip(&d) {
            let want = g as f64 * gelu_derivative(x as f64);
            assert!(
                (got as f64 - want).abs() <= 2e-6 * (1.0 + want.abs()),
                "x = {x}: {got} against {want}"
            );
        }
    }
}
