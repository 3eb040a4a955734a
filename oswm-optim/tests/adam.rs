//! The update against PyTorch's documented Adam/AdamW algorithm written out in f64 for a
//! few steps of known gradients, and the clip against its definition.

use oswm_optim::{clip_grad_norm, Adam, AdamState};

/// torch.optim.AdamW's algorithm (its documentation's pseudo-code), in f64.
fn torch_adamw(p0: &[f64], grads: &[Vec<f64>], a: Adam, lr: f64) -> Vec<f64> {
    let mut p = p0.to_vec();
    let (mut m, mut v) = (vec![0.0; p.len()], vec![0.0; p.len()]);
    for (t, g) in grads.iter().enumerate() {
        let t = t as i32 + 1;
        for i in 0..p.len() {
            p[i] -= lr * a.weight_decay * p[i];
            m[i] = a.beta1 * m[i] + (1.0 - a.beta1) * g[i];
            v[i] = a.beta2 * v[i] + (1.0 - a.beta2) * g[i] * g[i];
            let mhat = m[i] / (1.0 - a.beta1.powi(t));
            let vhat = v[i] / (1.0 - a.beta2.powi(t));
            p[i] -= lr * mhat / (vhat.sqrt() + a.eps);
        }
    }
    p
}

fn grads(n: usize, steps: usize) -> Vec<Vec<f64>> {
    (0..steps)
        .map(|s| {
            (0..n)
                .map(|i| ((i * 7 + s * 3) % 11) as f64 / 5.0 - 1.0)
                .collect()
        })
        .collect()
}

#[test]
fn adam_follows_torch_in_f64_and_f32() {
    for weight_decay in [0.0, 0.1] {
        let a = Adam {
            lr: 1e-2,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay,
        };
        let p0: Vec<f64> = (0..9).map(|i| i as f64 / 4.0 - 1.0).collect();
        let gs = grads(9, 12);
        let want = torch_adamw(&p0, &gs, a, a.lr);
        let mut p = p0.clone();
        let mut st = AdamState::new(9);
        for g in &gs {
            a.update(&mut p, g, &mut st, a.lr);
        }
        assert_eq!(st.t, 12);
        for (x, y) in p.iter().zip(&want) {
            assert!((x - y).abs() < 1e-12, "f64: {x} vs {y}");
        }
        let mut p32: Vec<f32> = p0.iter().map(|v| *v as f32).collect();
        let mut st32 = AdamState::new(9);
        for g in &gs {
            let g32: Vec<f32> = g.iter().map(|v| *v as f32).collect();
            a.update(&mut p32, &g32, &mut st32, a.lr);
        }
        for (x, y) in p32.iter().zip(&want) {
            assert!((*x as f64 - y).abs() < 1e-5, "f32: {x} vs {y}");
        }
    }
}

#[test]
fn one_step_at_a_time_equals_the_slice_update() {
    let a = Adam {
        lr: 3e-3,
        beta1: 0.9,
        beta2: 0.99,
        eps: 1e-6,
        weight_decay: 0.01,
    };
    let gs = grads(5, 4);
    let (mut p, mut q) = (vec![0.5f32; 5], vec![0.5f32; 5]);
    let (mut sp, mut sq) = (AdamState::new(5), AdamState::new(5));
    for g in &gs {
        let g: Vec<f32> = g.iter().map(|v| *v as f32).collect();
        a.update(&mut p, &g, &mut sp, a.lr);
        let step = a.begin(&mut sq, a.lr);
        for i in 0..5 {
            step.apply(&mut q[i], g[i], &mut sq.m[i], &mut sq.v[i]);
        }
    }
    assert_eq!(p, q);
    assert_eq!(sp, sq);
}

#[test]
fn clip_scales_to_the_norm_and_leaves_small_gradients() {
    let mut g = vec![3.0f64, 4.0];
    assert_eq!(clip_grad_norm(&mut g, 10.0), 5.0);
    assert_eq!(g, vec![3.0, 4.0]);
    let n = clip_grad_norm(&mut g, 1.0);
    assert_eq!(n, 5.0);
    let after = (g[0] * g[0] + g[1] * g[1]).sqrt();
    assert!((after - 1.0).abs() < 1e-6, "{after}");
    let mut g32 = vec![1e20f32, 1e20];
    let n = clip_grad_norm(&mut g32, 1.0);
    assert!(
        n.is_finite() && (n - 1.4142135e20).abs() / n < 1e-6,
        "summed in f64: {n}"
    );
}

#[test]
fn clip_norm_of_a_long_gradient_is_its_f64_norm() {
    // 1,003 values: whole groups of 8 and a tail of 3.
    let g: Vec<f32> = (0..1003)
        .map(|i| ((i * 7919 % 2003) as f32 - 1001.0) * 1e-3)
        .collect();
    let want = g.iter().map(|v| (*v as f64).powi(2)).sum::<f64>().sqrt();
    let mut h = g.clone();
    let n = clip_grad_norm(&mut h, 1e9);
    assert!((n - want).abs() <= 1e-12 * want, "{n} against {want}");
    assert_eq!(h, g);
}
