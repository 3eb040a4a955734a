//! Small dense networks with tanh hidden layers, forward and backward by hand.

use oswm_rng::Rng;

/// A dense layer `y = W x + b`, `W` row-major `[out, inp]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Dense {
    /// Weights `[out, inp]`.
    pub w: Vec<f64>,
    /// Biases `[out]`.
    pub b: Vec<f64>,
    /// Inputs.
    pub inp: usize,
    /// Outputs.
    pub out: usize,
}

impl Dense {
    /// Orthogonal weights scaled by `gain`, zero biases (PyTorch's `orthogonal_`, as
    /// stable-baselines3 initialises its policies).
    pub fn orthogonal(inp: usize, out: usize, gain: f64, rng: &mut Rng) -> Self {
        let (rows, cols) = (out.max(inp), out.min(inp));
        // Columns of a Gaussian rows x cols matrix, orthonormalised (modified Gram-Schmidt:
        // the QR factor with a positive diagonal).
        let mut q: Vec<Vec<f64>> = (0..cols)
            .map(|_| (0..rows).map(|_| rng.normal()).collect())
            .collect();
        for j in 0..cols {
            let (done, rest) = q.split_at_mut(j);
            let col = &mut rest[0];
            for prev in done.iter() {
                let d: f64 = col.iter().zip(prev).map(|(a, b)| a * b).sum();
                col.iter_mut().zip(prev).for_each(|(a, b)| *a -= d * b);
            }
            let norm = col.iter().map(|v| v * v).sum::<f64>().sqrt();
            col.iter_mut().for_each(|v| *v /= norm);
        }
        let mut w = vec![0.0; out * inp];
        for o in 0..out {
            for i in 0..inp {
                // q is rows x cols (column-major in q); W is out x inp.
                w[o * inp + i] = gain * if out >= inp { q[i][o] } else { q[o][i] };
            }
        }
        Dense {
            w,
            b: vec![0.0; out],
            inp,
            out,
        }
    }

    /// `y = W x + b`.
    pub fn forward(&self, x: &[f64], y: &mut [f64]) {
        for (o, yo) in y.iter_mut().enumerate() {
            *yo = self.b[o]
                + self.w[o * self.inp..(o + 1) * self.inp]
                    .iter()
                    .zip(x)
                    .map(|(a, b)| a * b)
                    .sum::<f64>();
        }
    }

    /// Adds the gradients of `dy . y` into `gw`, `gb`, and writes `dx` if given.
    pub fn backward(
        &self,
        x: &[f64],
        dy: &[f64],
        gw: &mut [f64],
        gb: &mut [f64],
        dx: Option<&mut [f64]>,
    ) {
        for (o, d) in dy.iter().enumerate() {
            gb[o] += d;
            for (g, xi) in gw[o * self.inp..(o + 1) * self.inp].iter_mut().zip(x) {
                *g += d * xi;
            }
        }
        if let Some(dx) = dx {
            dx.iter_mut().for_each(|v| *v = 0.0);
            for (o, d) in dy.iter().enumerate() {
                for (v, w) in dx.iter_mut().zip(&self.w[o * self.inp..(o + 1) * self.inp]) {
                    *v += d * w;
                }
            }
        }
    }

    /// Parameters.
    pub fn len(&self) -> usize {
        self.w.len() + self.b.len()
    }

    /// Whether it has no parameters.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// `[in] -> tanh(64) -> tanh(64) -> [out]`, stable-baselines3's default `MlpPolicy` body
/// plus a linear head.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    /// Hidden layers then the head.
    pub layers: Vec<Dense>,
}

/// Activations of one forward pass, for the backward pass.
#[derive(Debug, Clone, Default)]
pub struct Trace {
    acts: Vec<Vec<f64>>,
}

impl Mlp {
    /// Hidden widths `hidden`, hidden gain sqrt 2, head gain `head_gain`.
    pub fn new(inp: usize, hidden: &[usize], out: usize, head_gain: f64, rng: &mut Rng) -> Self {
        let mut layers = Vec::new();
        let mut last = inp;
        for &h in hidden {
            layers.push(Dense::orthogonal(last, h, std::f64::consts::SQRT_2, rng));
            last = h;
        }
        layers.push(Dense::orthogonal(last, out, head_gain, rng));
        Mlp { layers }
    }

    /// Output for `x`, keeping the activations in `trace`.
    pub fn forward(&self, x: &[f64], trace: &mut Trace) -> Vec<f64> {
        trace.acts.clear();
        trace.acts.push(x.to_vec());
        let n = self.layers.len();
        for (i, l) in self.layers.iter().enumerate() {
            let mut y = vec![0.0; l.out];
            l.forward(trace.acts.last().expect("input pushed"), &mut y);
            if i + 1 < n {
                y.iter_mut().for_each(|v| *v = v.tanh());
            }
            trace.acts.push(y);
        }
        trace.acts.last().expect("output pushed").clone()
    }

    /// Accumulates into `grad` (laid out as [`Mlp::params`]) the gradient of `dout . out`.
    pub fn backward(&self, trace: &Trace, dout: &[f64], grad: &mut [f64]) {
        let n = self.layers.len();
        let mut offsets = Vec::with_capacity(n);
        let mut at = 0;
        for l in &self.layers {
            offsets.push(at);
            at += l.len();
        }
        let mut d = dout.to_vec();
        for i in (0..n).rev() {
            let l = &self.layers[i];
            let (gw, gb) = grad[offsets[i]..offsets[i] + l.len()].split_at_mut(l.w.len());
            let mut dx = vec![0.0; l.inp];
            l.backward(
                &trace.acts[i],
                &d,
                gw,
                gb,
                if i > 0 { Some(&mut dx) } else { None },
            );
            if i > 0 {
                // Through the tanh of the previous layer's output.
                for (v, a) in dx.iter_mut().zip(&trace.acts[i]) {
                    *v *= 1.0 - a * a;
                }
                d = dx;
            }
        }
    }

    /// Parameter count.
    pub fn len(&self) -> usize {
        self.layers.iter().map(Dense::len).sum()
    }

    /// Whether it has no parameters.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// All parameters, layer by layer (weights then biases).
    pub fn params(&self) -> Vec<f64> {
        self.layers
            .iter()
            .flat_map(|l| l.w.iter().chain(&l.b).copied())
            .collect()
    }

    /// Sets all parameters from the [`Mlp::params`] layout.
    pub fn set_params(&mut self, p: &[f64]) {
        let mut at = 0;
        for l in &mut self.layers {
            let (nw, nb) = (l.w.len(), l.b.len());
            l.w.copy_from_slice(&p[at..at + nw]);
            l.b.copy_from_slice(&p[at + nw..at + nw + nb]);
            at += nw + nb;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orthogonal_init_is_orthogonal_with_the_gain() {
        let mut rng = Rng::new(1, &[]);
        for (inp, out) in [(4, 64), (64, 64), (64, 2)] {
            let d = Dense::orthogonal(inp, out, 2.0, &mut rng);
            // Rows (if out <= inp) or columns (otherwise) are orthogonal with norm `gain`.
            let (n, m) = if out <= inp { (out, inp) } else { (inp, out) };
            for a in 0..n {
                for b in 0..n {
                    let dot: f64 = (0..m)
                        .map(|k| {
                            if out <= inp {
                                d.w[a * inp + k] * d.w[b * inp + k]
                            } else {
                                d.w[k * inp + a] * d.w[k * inp + b]
                            }
                        })
                        .sum();
                    let want = if a == b { 4.0 } else { 0.0 };
                    assert!((dot - want).abs() < 1e-9, "{inp}x{out}: {dot}");
                }
            }
            assert!(d.b.iter().all(|b| *b == 0.0));
        }
    }

    #[test]
    fn backward_matches_finite_differences() {
        let mut rng = Rng::new(2, &[]);
        let mut net = Mlp::new(3, &[5, 4], 2, 1.0, &mut rng);
        let x = [0.3, -0.7, 1.1];
        let dout = [0.6, -1.3];
        let f = |net: &Mlp| -> f64 {
            let y = net.forward(&x, &mut Trace::default());
            y.iter().zip(&dout).map(|(a, b)| a * b).sum()
        };
        let mut trace = Trace::default();
        net.forward(&x, &mut trace);
        let mut g = vec![0.0; net.len()];
        net.backward(&trace, &dout, &mut g);
        let p = net.params();
        for j in 0..p.len() {
            let mut q = p.clone();
            q[j] += 1e-6;
            net.set_params(&q);
            let up = f(&net);
            q[j] -= 2e-6;
            net.set_params(&q);
            let down = f(&net);
            let fd = (up - down) / 2e-6;
            assert!((fd - g[j]).abs() < 1e-7, "param {j}: {fd} vs {}", g[j]);
        }
    }
}
