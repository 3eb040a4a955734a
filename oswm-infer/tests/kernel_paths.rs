//! Every vector path of the matrix product and of the element-wise kernels agrees with the
//! portable one (and the portable one with a plain triple loop).

use oswm_infer::cpu::{self, Isa};
use oswm_infer::matmul::{matmul_with, Out, Packed, PackedData, Rows};
use proptest::prelude::*;

#[derive(Clone, Copy)]
struct Shape {
    rows: usize,
    k: usize,
    n: usize,
    x_stride: usize,
    y_stride: usize,
}

fn reference(
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    y0: &[f32],
    s: Shape,
    acc: bool,
) -> Vec<f32> {
    let mut y = y0.to_vec();
    for r in 0..s.rows {
        for c in 0..s.n {
            let mut v = if acc {
                y[r * s.y_stride + c] as f64
            } else {
                0.0
            };
            v += bias.map_or(0.0, |b| b[c] as f64);
            for i in 0..s.k {
                v += x[r * s.x_stride + i] as f64 * w[i * s.n + c] as f64;
            }
            y[r * s.y_stride + c] = v as f32;
        }
    }
    y
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    /// Rows up to 40: several whole many-row tiles of both paths and every remainder
    /// tile. `k` up to 600 too, as long as the model's products (512 to 1,024, a context of
    /// 1,000 keys), where a tile's weights no longer fit in L1.
    #[test]
    fn all_paths_match_the_reference(
        rows in prop_oneof![1usize..14, 14usize..40], k in prop_oneof![1usize..70, 250usize..600], n in 1usize..100,
        xpad in 0usize..3, ypad in 0usize..3,
        acc in any::<bool>(), with_bias in any::<bool>(), dtype in 0u8..3, seed in any::<u64>(),
    ) {
        let s = Shape { rows, k, n, x_stride: k + xpad, y_stride: n + ypad };
        let mut state = seed | 1;
        let mut next = || {
            state ^= state << 13; state ^= state >> 7; state ^= state << 17;
            ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        };
        let x: Vec<f32> = (0..rows * s.x_stride).map(|_| next()).collect();
        let mut w: Vec<f32> = (0..k * n).map(|_| next()).collect();
        let packed = match dtype {
            0 => Packed::new(k, n, &w, false),
            1 => {
                w = w.iter().map(|v| half::f16::from_f32(*v).to_f32()).collect();
                Packed::new(k, n, &w, true)
            }
            _ => {
                // Any integers in the symmetric range and any positive scales: the
                // reference multiplies them out in f64.
                let q: Vec<i8> = w.iter().map(|v| (v * 127.0).round() as i8).collect();
                let scales: Vec<f32> = (0..n).map(|_| 0.01 + next().abs() * 0.05).collect();
                w = q.iter().enumerate().map(|(at, q)| (*q as f64 * scales[at % n] as f64) as f32).collect();
                Packed::from_int8(k, n, &q, &scales)
            }
        };
        let bias: Vec<f32> = (0..n).map(|_| next()).collect();
        let y0: Vec<f32> = (0..rows * s.y_stride).map(|_| next()).collect();
        let b = with_bias.then_some(bias.as_slice());
        let want = reference(&x, &w, b, &y0, s, acc);
        for isa in cpu::available() {
            let mut y = y0.clone();
            let out = Out { data: &mut y, stride: s.y_stride, accumulate: acc };
            matmul_with(isa, Rows::new(&x, s.x_stride, rows), packed.view(), b, out);
            for (i, (g, e)) in y.iter().zip(&want).enumerate() {
                prop_assert!((g - e).abs() <= 1e-5 * (1.0 + k as f32), "{isa:?} element {i}: {g} vs {e}");
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn int8_quantisation_is_within_half_a_step(
        k in 1usize..40, n in 1usize..40, seed in any::<u64>(), zero_col in any::<bool>(),
    ) {
        let mut state = seed | 1;
        let mut next = || {
            state ^= state << 13; state ^= state >> 7; state ^= state << 17;
            ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        };
        let mut w: Vec<f32> = (0..k * n).map(|_| next() * 3.0).collect();
        if zero_col {
            (0..k).for_each(|i| w[i * n] = 0.0);
        }
        let p = Packed::quantize(k, n, &w);
        let PackedData::Int8 { values, scales } = &p.data else { panic!("not int8") };
        for c in 0..n {
            let max = (0..k).map(|i| w[i * n + c].abs()).fold(0.0f32, f32::max);
            let s = scales[c];
            prop_assert!(s > 0.0 && s.is_finite());
            if max > 0.0 {
                prop_assert!((s * 127.0 - max).abs() <= 1e-6 * max, "scale {s} for max {max}");
            }
            for i in 0..k {
                // Half-panel layout, written out: column c of row i lies in row i of
                // the 16-column run holding c.
                let q = values[((c / 16) * k + i) * 16 + c % 16];
                prop_assert!((-127..=127).contains(&q));
                // Half a step, plus f32 rounding: `v / s` carries a relative error of
                // eps/2, so near a tie it may round to the farther integer, by up to
                // 127 * eps/2 steps (= eps/2 * max); forming `q * s` and the difference
                // here adds about eps * max more.
                let err = (w[i * n + c] - q as f32 * s).abs();
                let bound = 0.5 * s + 2.0 * f32::EPSILON * max;
                prop_assert!(err <= bound, "{} vs {q} * {s}", w[i * n + c]);
            }
        }
        prop_assert!(scales[n..].iter().all(|s| *s == 0.0), "padding scales are zero");
    }
}

#[test]
fn this_machine_runs_a_vector_path() {
    // Not a requirement of the crate, but of this check: on the project's machines the
    // fast paths must actually be exercised by the test above.
    if std::env::var_os("OSWM_ALLOW_PORTABLE_ONLY").is_none() && cfg!(target_arch = "x86_64") {
        assert!(
            cpu::detected() >= Isa::Avx2,
            "detected {:?}",
            cpu::detected()
        );
    }
}

#[test]
fn elementwise_kernels_match_scalar_definitions() {
    use oswm_infer::kernels;
    // 1,037 values: every vector width's tail; beyond ±6 and near 0 of both signs too.
    let mut v: Vec<f32> = (0..1037).map(|i| (i as f32 * 0.37).sin() * 6.0).collect();
    v.extend([-40.0, -9.5, -1e-30, -0.0, 0.0, 1e-30, 9.5, 40.0]);
    for isa in cpu::available() {
        let mut g = v.clone();
        kernels::activate_fast_with(isa, oswm_infer::Activation::Gelu, &mut g);
        for (a, x) in g.iter().zip(&v) {
            let exact = 0.5 * *x as f64 * (1.0 + libm::erf(*x as f64 / std::f64::consts::SQRT_2));
            assert!(
                (*a as f64 - exact).abs() < 3e-6,
                "{isa:?}: gelu({x}) = {a}, want {exact}"
            );
        }
    }
}

#[test]
fn every_softmax_path_matches_the_definition() {
    use oswm_infer::kernels;
    // Row lengths around both vector widths (8 and 16 lanes) and their tails, a context's
    // 1,000 keys, and scales of both signs; scores up to 100 in magnitude, so that some
    // exponentials fall below the -87 clamp.
    let v: Vec<f32> = (0..3000).map(|i| (i as f32 * 0.37).sin() * 6.0).collect();
    for isa in cpu::available() {
        for cols in [1, 7, 8, 9, 15, 16, 17, 61, 1000] {
            for scale in [0.5f32, -0.125, 16.0] {
                let src = &v[..(3000 / cols) * cols];
                let mut s = src.to_vec();
                let mut inv_sums = vec![f32::NAN; src.len() / cols];
                kernels::softmax_numerators_with(isa, &mut s, cols, scale, &mut inv_sums);
                for ((row, src), inv) in s.chunks(cols).zip(src.chunks(cols)).zip(&inv_sums) {
                    let scaled = |x: &f32| *x as f64 * scale as f64;
                    let m = src.iter().map(scaled).fold(f64::MIN, f64::max);
                    let z: f64 = src.iter().map(|x| (scaled(x) - m).exp()).sum();
                    for (e, x) in row.iter().zip(src) {
                        let p = e * inv;
                        let want = (scaled(x) - m).exp() / z;
                        assert!(
                            (p as f64 - want).abs() < 1e-6,
                            "{isa:?}, {cols} columns, scale {scale}: {p} against {want}"
                        );
                    }
                }
            }
        }
    }
}
