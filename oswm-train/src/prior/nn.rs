//! The NN prior's small random networks (SPEC §5): `Linear(in, w, no bias)`, activation,
//! one block `Linear(w, w) -> LayerNorm(w) -> activation` plus the first linear's output,
//! then `Linear(w, 1)`. Activations are drawn per layer from {sin, tanh}; weights from
//! PyTorch's default Linear init.

use crate::rng::Rng;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Act {
    Sin,
    Tanh,
}

fn apply(act: Act, v: &mut [f32]) {
    match act {
        Act::Sin => v.iter_mut().for_each(|x| *x = x.sin()),
        Act::Tanh => v.iter_mut().for_each(|x| *x = x.tanh()),
    }
}

/// One random network with a scalar output.
#[derive(Debug, Clone)]
pub struct SmallNet {
    inp: usize,
    width: usize,
    w1: Vec<f32>,
    act1: Act,
    w2: Vec<f32>,
    b2: Vec<f32>,
    act2: Act,
    w3: Vec<f32>,
    b3: f32,
}

fn uniform(rng: &mut Rng, n: usize, fan_in: usize) -> Vec<f32> {
    let b = 1.0 / (fan_in as f64).sqrt();
    (0..n).map(|_| rng.range(-b, b) as f32).collect()
}

impl SmallNet {
    /// A network on `inp` inputs with hidden width `width`.
    pub fn random(rng: &mut Rng, inp: usize, width: usize) -> Self {
        let act = |rng: &mut Rng| if rng.chance(0.5) { Act::Sin } else { Act::Tanh };
        SmallNet {
            inp,
            width,
            w1: uniform(rng, width * inp, inp),
            act1: act(rng),
            w2: uniform(rng, width * width, width),
            b2: uniform(rng, width, width),
            act2: act(rng),
            w3: uniform(rng, width, width),
            b3: uniform(rng, 1, width)[0],
        }
    }

    /// Output for input `x` (length `inp`); `scratch` holds at least `3 * width` floats.
    pub fn eval(&self, x: &[f32], scratch: &mut [f32]) -> f32 {
        let w = self.width;
        let (r, rest) = scratch[..3 * w].split_at_mut(w);
        let (a, h) = rest.split_at_mut(w);
        for (o, ro) in r.iter_mut().enumerate() {
            let row = &self.w1[o * self.inp..(o + 1) * self.inp];
            *ro = row.iter().zip(x).map(|(p, q)| p * q).sum();
        }
        a.copy_from_slice(r);
        apply(self.act1, a);
        for (o, ho) in h.iter_mut().enumerate() {
            let row = &self.w2[o * w..(o + 1) * w];
            *ho = self.b2[o] + row.iter().zip(a.iter()).map(|(p, q)| p * q).sum::<f32>();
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
