//! The NN prior's small random networks (docs/design.md §5): `Linear(in, w, no bias)`, activation,
//! one block `Linear(w, w) -> LayerNorm(w) -> activation` plus the first linear's output,
//! then `Linear(w, 1)`. Activations are drawn per layer from {sin, tanh}; weights from
//! PyTorch's default Linear init, `U(±1/sqrt(fan_in))`.
//!
//! Weights are stored input-major so that every inner loop runs over the hidden width
//! (16 lanes: one AVX-512 register), and sin and tanh are branch-free polynomials
//! ([`fast_sin`], [`fast_tanh`]), so a network evaluation vectorises.

use oswm_infer::kernels::exp;
use oswm_rng::Rng;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Act {
    Sin,
    Tanh,
}

/// sin(x) by reduction to [-pi/2, pi/2] and an odd polynomial of degree 11; absolute
/// error below 2e-5 for |x| < 200 (the f32 reduction's error grows with |x|).
#[inline(always)]
pub fn fast_sin(x: f32) -> f32 {
    use std::f32::consts::FRAC_1_PI;
    let shifter = 12_582_912.0f32;
    // x = k pi + r with |r| <= pi/2; sin(x) = (-1)^k sin(r).
    let k = (x * FRAC_1_PI + shifter) - shifter;
    let r = (x - k * 3.140_625) - k * 9.676_536e-4;
    let odd = ((k + shifter).to_bits() & 1) << 31;
    let r2 = r * r;
    let p = r
        * (1.0
            + r2 * (-0.166_666_67
                + r2 * (0.008_333_331
                    + r2 * (-1.984_090_4e-4 + r2 * (2.752_397e-6 - r2 * 2.386_834_6e-8)))));
    f32::from_bits(p.to_bits() ^ odd)
}

/// tanh(x) as `1 - 2 / (e^{2|x|} + 1)` with the sign restored; absolute error below 1e-6.
#[inline(always)]
pub fn fast_tanh(x: f32) -> f32 {
    let e = exp(2.0 * x.abs().min(20.0));
    (1.0 - 2.0 / (e + 1.0)).copysign(x)
}

#[inline(always)]
fn apply(act: Act, v: &mut [f32]) {
    match act {
        Act::Sin => v.iter_mut().for_each(|x| *x = fast_sin(*x)),
        Act::Tanh => v.iter_mut().for_each(|x| *x = fast_tanh(*x)),
    }
}

/// One random network with a scalar output.
#[derive(Debug, Clone)]
pub struct SmallNet {
    inp: usize,
    width: usize,
    /// `[inp, width]`: column `i` of PyTorch's `[width, inp]` weight is row `i` here.
    w1t: Vec<f32>,
    act1: Act,
    /// `[width, width]`, input-major.
    w2t: Vec<f32>,
    b2: Vec<f32>,
    act2: Act,
    w3: Vec<f32>,
    b3: f32,
}

fn uniform(rng: &mut Rng, n: usize, fan_in: usize) -> Vec<f32> {
    let b = 1.0 / (fan_in as f64).sqrt();
    (0..n).map(|_| rng.range(-b, b) as f32).collect()
}

fn transpose(w: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0.0; w.len()];
    for r in 0..rows {
        for c in 0..cols {
            t[c * rows + r] = w[r * cols + c];
        }
    }
    t
}

impl SmallNet {
    /// A network on `inp` inputs with hidden width `width`.
    pub fn random(rng: &mut Rng, inp: usize, width: usize) -> Self {
        let act = |rng: &mut Rng| if rng.chance(0.5) { Act::Sin } else { Act::Tanh };
        let w1 = uniform(rng, width * inp, inp);
        let act1 = act(rng);
        let w2 = uniform(rng, width * width, width);
        let b2 = uniform(rng, width, width);
        let act2 = act(rng);
        let w3 = uniform(rng, width, width);
        let b3 = uniform(rng, 1, width)[0];
        SmallNet {
            inp,
            width,
            w1t: transpose(&w1, width, inp),
            act1,
            w2t: transpose(&w2, width, width),
            b2,
            act2,
            w3,
            b3,
        }
    }

    /// Output for input `x` (length `inp`); `scratch` holds at least `3 * width` floats.
    #[inline(always)]
    pub fn eval(&self, x: &[f32], scratch: &mut [f32]) -> f32 {
        // The paper's width gets a fixed-size copy that the compiler fully vectorises.
        if self.width == 16 {
            return self.eval_fixed::<16>(x);
        }
        let w = self.width;
        let (r, rest) = scratch[..3 * w].split_at_mut(w);
        let (a, h) = rest.split_at_mut(w);
        self.eval_in(x, r, a, h)
    }

    #[inline(always)]
    fn eval_fixed<const W: usize>(&self, x: &[f32]) -> f32 {
        let (mut r, mut a, mut h) = ([0.0f32; W], [0.0f32; W], [0.0f32; W]);
        self.eval_in(x, &mut r, &mut a, &mut h)
    }

    #[inline(always)]
    fn eval_in(&self, x: &[f32], r: &mut [f32], a: &mut [f32], h: &mut [f32]) -> f32 {
        let w = self.width;
        r.iter_mut().for_each(|v| *v = 0.0);
        for (i, xi) in x[..self.inp].iter().enumerate() {
            for (rv, wv) in r.iter_mut().zip(&self.w1t[i * w..(i + 1) * w]) {
                *rv += wv * xi;
            }
        }
        a.copy_from_slice(r);
        apply(self.act1, a);
        h.copy_from_slice(&self.b2);
        for (j, aj) in a.iter().enumerate() {
            for (hv, wv) in h.iter_mut().zip(&self.w2t[j * w..(j + 1) * w]) {
                *hv += wv * aj;
            }
        }
        let mean = h.iter().sum::<f32>() / w as f32;
        let var = h.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / w as f32;
        let rstd = 1.0 / (var + 1e-5).sqrt();
        h.iter_mut().for_each(|v| *v = (*v - mean) * rstd);
        apply(self.act2, h);
        let mut out = self.b3;
        for ((hv, rv), wv) in h.iter().zip(r.iter()).zip(&self.w3) {
            out += (hv + rv) * wv;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn fast_sin_and_tanh_are_accurate() {
        let mut x = -200.0f32;
        let (mut es, mut et) = (0.0f64, 0.0f64);
        while x < 200.0 {
            es = es.max((super::fast_sin(x) as f64 - (x as f64).sin()).abs());
            et = et.max((super::fast_tanh(x) as f64 - (x as f64).tanh()).abs());
            x += 0.0037;
        }
        assert!(es < 2e-5, "sin error {es:e}");
        assert!(et < 1e-6, "tanh error {et:e}");
    }
}
