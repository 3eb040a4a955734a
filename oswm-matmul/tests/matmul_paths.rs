//! Every matrix-product path agrees with a plain f64 triple loop: the f32 path to f32
//! rounding; the bf16 paths (AMX, AVX512-BF16, portable) to f32 accumulation once their
//! inputs are rounded to bf16, and to bf16's rounding against the unrounded inputs. Paths
//! this CPU lacks are reported and skipped.

use oswm_matmul::pack::{from_bf16, to_bf16};
use oswm_matmul::{MatmulPath, View};
use proptest::prelude::*;

#[derive(Debug, Clone, Copy)]
struct Case {
    m: usize,
    n: usize,
    k: usize,
    a_t: bool,
    b_t: bool,
    pad: usize,
    accumulate: bool,
}

/// A stored operand of logical shape `[rows, cols]`, read transposed if `t`.
fn stored(
    rows: usize,
    cols: usize,
    t: bool,
    pad: usize,
    next: &mut impl FnMut() -> f32,
) -> (Vec<f32>, usize) {
    let (sr, sc) = if t { (cols, rows) } else { (rows, cols) };
    let ld = sc + pad;
    ((0..sr * ld).map(|_| next()).collect(), ld)
}

fn at(data: &[f32], ld: usize, t: bool, r: usize, c: usize) -> f32 {
    if t {
        data[c * ld + r]
    } else {
        data[r * ld + c]
    }
}

/// `(value, sum of |products|)` of every element of C, in f64.
fn reference(
    c0: &[f32],
    ldc: usize,
    a: (&[f32], usize),
    b: (&[f32], usize),
    s: Case,
    round: bool,
) -> Vec<(f64, f64)> {
    let q = |v: f32| if round { from_bf16(to_bf16(v)) } else { v } as f64;
    let mut out = Vec::new();
    for r in 0..s.m {
        for c in 0..s.n {
            let mut v = if s.accumulate {
                c0[r * ldc + c] as f64
            } else {
                0.0
            };
            let mut mag = v.abs();
            for i in 0..s.k {
                let p = q(at(a.0, a.1, s.a_t, r, i)) * q(at(b.0, b.1, s.b_t, i, c));
                v += p;
                mag += p.abs();
            }
            out.push((v, mag));
        }
    }
    out
}

/// A case's operands, drawn from `seed`: A and B as stored (with their leading
/// dimensions), and C's starting values at row stride `ldc`.
struct Operands {
    a: Vec<f32>,
    lda: usize,
    b: Vec<f32>,
    ldb: usize,
    c0: Vec<f32>,
    ldc: usize,
}

fn operands(seed: u64, s: Case) -> Operands {
    let mut state = seed | 1;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        ((state >> 40) as f32 / (1u64 << 24) as f32) * 4.0 - 2.0
    };
    let (a, lda) = stored(s.m, s.k, s.a_t, s.pad, &mut next);
    let (b, ldb) = stored(s.k, s.n, s.b_t, s.pad, &mut next);
    let ldc = s.n + s.pad;
    let c0: Vec<f32> = (0..s.m * ldc).map(|_| next()).collect();
    Operands {
        a,
        lda,
        b,
        ldb,
        c0,
        ldc,
    }
}

fn run(path: MatmulPath, seed: u64, s: Case) -> Result<(), TestCaseError> {
    let Operands {
        a,
        lda,
        b,
        ldb,
        c0,
        ldc,
    } = operands(seed, s);
    let mut c = c0.clone();
    path.matmul(
        &mut c,
        ldc,
        View {
            data: &a,
            ld: lda,
            t: s.a_t,
        },
        View {
            data: &b,
            ld: ldb,
            t: s.b_t,
        },
        [s.m, s.n, s.k],
        s.accumulate,
    );
    let exact = reference(&c0, ldc, (&a, lda), (&b, ldb), s, false);
    let rounded = reference(&c0, ldc, (&a, lda), (&b, ldb), s, true);
    for r in 0..s.m {
        for col in 0..s.n {
            let got = c[r * ldc + col] as f64;
            let i = r * s.n + col;
            if path.is_bf16() {
                // Same bf16 inputs: only the f32 accumulation differs.
                let (v, mag) = rounded[i];
                prop_assert!(
                    (got - v).abs() <= 1e-5 * mag + 1e-6,
                    "{path:?} {s:?} [{r},{col}]: {got} vs bf16-input {v}"
                );
                // Against the f32 inputs: each product is off by at most two bf16 roundings.
                let (v, mag) = exact[i];
                prop_assert!(
                    (got - v).abs() <= 2f64.powi(-7) * mag + 1e-6,
                    "{path:?} {s:?} [{r},{col}]: {got} vs {v}"
                );
            } else {
                let (v, mag) = exact[i];
                prop_assert!(
                    (got - v).abs() <= 1e-5 * mag + 1e-6,
                    "{path:?} {s:?} [{r},{col}]: {got} vs {v}"
                );
            }
        }
        // Padding columns of C are never written.
        for col in s.n..ldc {
            prop_assert_eq!(c[r * ldc + col].to_bits(), c0[r * ldc + col].to_bits());
        }
    }
    Ok(())
}

fn case() -> impl Strategy<Value = (Case, u64)> {
    (
        1usize..70,
        1usize..70,
        0usize..100,
        any::<bool>(),
        any::<bool>(),
        0usize..3,
        any::<bool>(),
        any::<u64>(),
    )
        .prop_map(|(m, n, k, a_t, b_t, pad, accumulate, seed)| {
            (
                Case {
                    m,
                    n,
                    k,
                    a_t,
                    b_t,
                    pad,
                    accumulate,
                },
                seed,
            )
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn every_available_path_matches_the_triple_loop((s, seed) in case()) {
        for path in MatmulPath::ALL {
            if path.available() {
                run(path, seed, s)?;
            }
        }
    }
}

#[test]
fn training_shapes_on_every_path() {
    // The shapes of the default model's step: projections of 1,001 tokens, attention of a
    // 128-row query tile against 800 context tokens, a weight gradient over 1,001 rows.
    let shapes = [
        (1001, 768, 256, false, true),
        (128, 800, 64, false, true),
        (128, 64, 800, false, false),
        (512, 256, 1001, true, false),
        (45, 50, 300, true, true),
    ];
    for path in MatmulPath::ALL {
        if !path.available() {
            eprintln!("{path:?} not available on this CPU: skipped");
            continue;
        }
        if path == MatmulPath::Bf16Portable {
            continue; // covered by the property test; too slow at these sizes in debug
        }
        for (i, &(m, n, k, a_t, b_t)) in shapes.iter().enumerate() {
            let s = Case {
                m,
                n,
                k,
                a_t,
                b_t,
                pad: 1,
                accumulate: i % 2 == 1,
            };
            run(path, i as u64 + 7, s).unwrap();
        }
    }
}

#[test]
fn an_empty_depth_writes_zeros_or_leaves_c() {
    for path in MatmulPath::ALL.into_iter().filter(|p| p.available()) {
        for accumulate in [false, true] {
            let s = Case {
                m: 33,
                n: 17,
                k: 0,
                a_t: false,
                b_t: false,
                pad: 1,
                accumulate,
            };
            run(path, 3, s).unwrap();
        }
    }
}

#[test]
fn this_machine_reports_its_paths() {
    // AMX implies AVX512-BF16 on every CPU that has it (Sapphire Rapids and later).
    if MatmulPath::AmxBf16.available() {
        assert!(MatmulPath::Avx512Bf16.available());
    }
    // The fastest bf16 path is a bf16 path this CPU runs, AMX wherever it is there, and
    // none only where no bf16 hardware path is.
    match MatmulPath::fastest_bf16() {
        Some(p) => {
            assert!(p.is_bf16() && p.available() && p != MatmulPath::Bf16Portable);
            assert_eq!(p == MatmulPath::AmxBf16, MatmulPath::AmxBf16.available());
        }
        None => assert!(!MatmulPath::AmxBf16.available() && !MatmulPath::Avx512Bf16.available()),
    }
}

/// `matmul_rhs_then` equals `matmul_rhs` followed by the epilogue over C, bit for bit,
/// and calls the epilogue exactly once on every element of C (and on nothing else).
fn epilogue_case(path: MatmulPath, seed: u64, s: Case) -> Result<(), TestCaseError> {
    use oswm_matmul::Finish;
    use std::cell::RefCell;
    let Operands {
        a,
        lda,
        b,
        ldb,
        c0,
        ldc,
    } = operands(seed, s);
    let f = |r: usize, c: usize, v: f32| v * 1.5 - (r * 1000 + c) as f32 * 1e-3;
    let av = View {
        data: &a,
        ld: lda,
        t: s.a_t,
    };
    let bv = View {
        data: &b,
        ld: ldb,
        t: s.b_t,
    };
    let rhs = path.rhs(bv, s.k, s.n);
    let mut want = c0.clone();
    path.matmul_rhs(&mut want, ldc, av, &rhs, s.m, s.accumulate);
    for r in 0..s.m {
        for c in 0..s.n {
            want[r * ldc + c] = f(r, c, want[r * ldc + c]);
        }
    }
    let visits = RefCell::new(vec![0u32; s.m * ldc]);
    let then = |r: usize, c0: usize, v: &mut [f32]| {
        for (j, x) in v.iter_mut().enumerate() {
            *x = f(r, c0 + j, *x);
            visits.borrow_mut()[r * ldc + c0 + j] += 1;
        }
    };
    let mut got = c0.clone();
    let finish = Finish {
        accumulate: s.accumulate,
        then: Some(&then),
    };
    path.matmul_rhs_then(&mut got, ldc, av, &rhs, s.m, finish);
    for r in 0..s.m {
        for c in 0..ldc {
            let (i, once) = (r * ldc + c, u32::from(c < s.n));
            prop_assert_eq!(visits.borrow()[i], once, "{:?} ({}, {}) visits", path, r, c);
            prop_assert_eq!(
                got[i].to_bits(),
                want[i].to_bits(),
                "{:?} ({}, {})",
                path,
                r,
                c
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 100, ..ProptestConfig::default() })]

    #[test]
    fn an_epilogue_sees_every_finished_element_once((s, seed) in case()) {
        for path in MatmulPath::ALL.into_iter().filter(|p| p.available()) {
            epilogue_case(path, seed, s)?;
        }
    }
}

#[test]
fn an_epilogue_sees_every_finished_element_once_over_several_amx_passes() {
    // Depths above one AMX pass (256), with interior and edge blocks.
    for (m, n, k) in [(70, 50, 600), (64, 96, 257), (33, 65, 512)] {
        let s = Case {
            m,
            n,
            k,
            a_t: false,
            b_t: true,
            pad: 1,
            accumulate: true,
        };
        for path in [MatmulPath::F32, MatmulPath::AmxBf16, MatmulPath::Avx512Bf16] {
            if path.available() {
                epilogue_case(path, 7, s).unwrap();
            }
        }
    }
}
