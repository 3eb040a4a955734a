//! Runtime dispatch of the trainer's element-wise loops to AVX-512 where the CPU has it.
//!
//! Without target-cpu flags the compiler emits SSE2; `oswm_matmul::multiversion!`
//! compiles the same body a second time with AVX-512 enabled and picks it at run time. The matmuls already
//! dispatch inside `gemm`; these loops (softmax, GELU and its derivative, the softmax
//! backward) were about a fifth of a training step with SSE2 (`benches/train_step.rs`).
//! Sums run over 16 lanes: a plain `iter().sum()` is one sequential chain that the
//! compiler may not reorder, so it stays scalar (LayerNorm's were 5 % of a paper-size
//! bf16 step that way, `perf record` on the `train_step` bench).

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

/// `sum f(a[i], b[i])` over equal-length slices, in 16 lanes.
#[inline(always)]
fn lane_sum(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32) -> f32 {
    let mut s = [0.0f32; 16];
    let (mut ac, mut bc) = (a.chunks_exact(16), b.chunks_exact(16));
    for (x, y) in (&mut ac).zip(&mut bc) {
        for k in 0..16 {
            s[k] += f(x[k], y[k]);
        }
    }
    let tail: f32 = ac
        .remainder()
        .iter()
        .zip(bc.remainder())
        .map(|(x, y)| f(*x, *y))
        .sum();
    s.iter().sum::<f32>() + tail
}

multiversion! {
    /// `y[r][..] += bias` for `rows` rows of `bias.len()` values, `ld` apart.
    pub fn add_bias_rows(y: &mut [f32], ld: usize, bias: &[f32], rows: usize) {
        for r in 0..rows {
            let row = &mut y[r * ld..r * ld + bias.len()];
            row.iter_mut().zip(bias).for_each(|(v, b)| *v += b);
        }
    }
}

multiversion! {
    /// `sums += dy[r][..]` over `rows` rows of `sums.len()` values, `ld` apart: a bias's
    /// gradient.
    pub fn add_row_sums(sums: &mut [f32], dy: &[f32], ld: usize, rows: usize) {
        for r in 0..rows {
            let row = &dy[r * ld..r * ld + sums.len()];
            sums.iter_mut().zip(row).for_each(|(s, d)| *s += d);
        }
    }
}

multiversion! {
    /// LayerNorm forward of every row of `w.len()` values of `v`, in place (biased
    /// variance, as PyTorch): keeps the normalised rows in `xhat` and each row's
    /// `1 / sqrt(var + eps)` in `rstd`.
    pub fn layer_norm_forward(v: &mut [f32], w: &[f32], b: &[f32], eps: f32, xhat: &mut [f32], rstd: &mut [f32]) {
        let e = w.len();
        for ((row, xh), rs) in v.chunks_exact_mut(e).zip(xhat.chunks_exact_mut(e)).zip(rstd) {
            let mean = lane_sum(row, row, |x, _| x) / e as f32;
            let var = lane_sum(row, row, |x, _| (x - mean) * (x - mean)) / e as f32;
            *rs = 1.0 / (var + eps).sqrt();
            for (((x, h), gw), gb) in row.iter_mut().zip(xh.iter_mut()).zip(w).zip(b) {
                *h = (*x - mean) * *rs;
                *x = *h * gw + gb;
            }
        }
    }
}

multiversion! {
    /// LayerNorm backward: turns `d` (the gradient of the output rows) into the gradient
    /// of the input rows, in place, and adds the weight's and bias's gradients into `gw`
    /// and `gb`; `w` is the weight, `xhat` and `rstd` what [`layer_norm_forward`] kept.
    pub fn layer_norm_backward(d: &mut [f32], w: &[f32], gw: &mut [f32], gb: &mut [f32], xhat: &[f32], rstd: &[f32]) {
        let e = w.len();
        for ((row, xh), &rs) in d.chunks_exact_mut(e).zip(xhat.chunks_exact(e)).zip(rstd) {
            for (((g, h), gbv), dv) in gw.iter_mut().zip(xh).zip(gb.iter_mut()).zip(row.iter()) {
                *g += dv * h;
                *gbv += dv;
            }
            // With dxh = d * w: the means of dxh and of dxh * xhat.
            let mean_d = lane_sum(row, w, |dv, wv| dv * wv) / e as f32;
            let dw: &[f32] = row;
            let mut s = [0.0f32; 16];
            let (mut rc, mut wc, mut hc) = (dw.chunks_exact(16), w.chunks_exact(16), xh.chunks_exact(16));
            for ((dv, wv), hv) in (&mut rc).zip(&mut wc).zip(&mut hc) {
                for k in 0..16 {
                    s[k] += dv[k] * wv[k] * hv[k];
                }
            }
            let tail: f32 =
                rc.remainder().iter().zip(wc.remainder()).zip(hc.remainder()).map(|((d, w), h)| d * w * h).sum();
            let mean_dx = (s.iter().sum::<f32>() + tail) / e as f32;
            for ((dv, wv), hv) in row.iter_mut().zip(w).zip(xh) {
                *dv = rs * (*dv * wv - mean_d - hv * mean_dx);
            }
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

    /// LayerNorm of one row in f64, the definition (biased variance).
    fn layer_norm_f64(x: &[f64], w: &[f64], b: &[f64], eps: f64) -> Vec<f64> {
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        let rs = 1.0 / (var + eps).sqrt();
        x.iter()
            .zip(w)
            .zip(b)
            .map(|((v, w), b)| (v - mean) * rs * w + b)
            .collect()
    }

    #[test]
    fn layer_norm_kernels_match_the_definition_and_its_finite_differences() {
        // Rows of 37: two 16-lane chunks and a tail; three rows.
        let (e, rows, eps) = (37, 3, 1e-5f32);
        let x: Vec<f32> = (0..e * rows)
            .map(|i| ((i * 37 % 101) as f32 / 20.0 - 2.5) * (1.0 + (i / e) as f32))
            .collect();
        let w: Vec<f32> = (0..e).map(|i| 0.5 + (i % 7) as f32 * 0.2).collect();
        let b: Vec<f32> = (0..e).map(|i| (i % 5) as f32 * 0.1 - 0.2).collect();
        let c: Vec<f32> = (0..e * rows)
            .map(|i| ((i * 13 % 17) as f32 - 8.0) / 8.0)
            .collect();
        let f64s = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
        let (wd, bd, cd) = (f64s(&w), f64s(&b), f64s(&c));
        // The loss sum(c * y) of rows of x, in f64.
        let loss = |x: &[f64]| -> f64 {
            x.chunks(e)
                .zip(cd.chunks(e))
                .map(|(row, c)| {
                    let y = layer_norm_f64(row, &wd, &bd, eps as f64);
                    y.iter().zip(c).map(|(y, c)| y * c).sum::<f64>()
                })
                .sum()
        };
        let mut y = x.clone();
        let (mut xhat, mut rstd) = (vec![0.0; e * rows], vec![0.0; rows]);
        super::layer_norm_forward(&mut y, &w, &b, eps, &mut xhat, &mut rstd);
        for (row, got) in x.chunks(e).zip(y.chunks(e)) {
            let want = layer_norm_f64(&f64s(row), &wd, &bd, eps as f64);
            for (g, w) in got.iter().zip(&want) {
                assert!((*g as f64 - w).abs() < 1e-5, "forward {g} against {w}");
            }
        }
        let mut d = c.clone();
        let (mut gw, mut gb) = (vec![0.0; e], vec![0.0; e]);
        super::layer_norm_backward(&mut d, &w, &mut gw, &mut gb, &xhat, &rstd);
        let xd = f64s(&x);
        for i in 0..e * rows {
            let h = 1e-5;
            let (mut up, mut down) = (xd.clone(), xd.clone());
            up[i] += h;
            down[i] -= h;
            let want = (loss(&up) - loss(&down)) / (2.0 * h);
            assert!(
                (d[i] as f64 - want).abs() < 1e-4 * (1.0 + want.abs()),
                "d x[{i}]: {} against {want}",
                d[i]
            );
        }
        // The bias's gradient is the column sums of c; the weight's, of c * xhat.
        for j in 0..e {
            let (sb, sw): (f64, f64) = (0..rows).fold((0.0, 0.0), |(sb, sw), r| {
                let row = layer_norm_f64(
                    &xd[r * e..(r + 1) * e],
                    &vec![1.0; e],
                    &vec![0.0; e],
                    eps as f64,
                );
                (sb + cd[r * e + j], sw + cd[r * e + j] * row[j])
            });
            assert!(
                (gb[j] as f64 - sb).abs() < 1e-5 && (gw[j] as f64 - sw).abs() < 1e-4,
                "column {j}"
            );
        }
    }
}
