//! The `avx512` feature decides whether any AVX-512 code can run: built without it
//! (`cargo test -p oswm-matmul --no-default-features`, which CI runs), an AVX-512 machine
//! must run what an AVX2-only one runs, or timings taken that way measure nothing.

#[cfg(not(feature = "avx512"))]
use oswm_matmul::MatmulPath;
use oswm_matmul::{avx512_copies_run, vector_isa, AVX512_BUILT};

#[cfg(target_arch = "x86_64")]
fn cpu_has_avx512() -> bool {
    std::is_x86_feature_detected!("avx512f")
        && std::is_x86_feature_detected!("avx512vl")
        && std::is_x86_feature_detected!("fma")
}

#[cfg(not(target_arch = "x86_64"))]
fn cpu_has_avx512() -> bool {
    false
}

#[test]
fn avx512_copies_run_only_when_built_and_present() {
    assert_eq!(avx512_copies_run(), AVX512_BUILT && cpu_has_avx512());
    assert_eq!(vector_isa() == "AVX-512", avx512_copies_run());
}

/// Exists only in the build without the feature (CI's `--no-default-features` run).
#[cfg(not(feature = "avx512"))]
#[test]
fn without_the_feature_no_bf16_hardware_path_is_offered() {
    assert!(!MatmulPath::AmxBf16.available());
    assert!(!MatmulPath::Avx512Bf16.available());
    assert_eq!(MatmulPath::fastest_bf16(), None);
    assert!(!oswm_matmul::pack::vector_packers_available());
    assert!(MatmulPath::F32.available() && MatmulPath::Bf16Portable.available());
}

oswm_matmul::multiversion! {
    /// A dot product through the macro, checked against a plain loop on either build.
    pub fn dot(a: &[f32], b: &[f32]) -> f32 {
        a.iter().zip(b).map(|(x, y)| x * y).sum()
    }
}

#[test]
fn multiversion_functions_give_the_plain_loops_bits_on_either_build() {
    let a: Vec<f32> = (0..1000).map(|i| (i as f32 * 0.37).sin()).collect();
    let b: Vec<f32> = (0..1000).map(|i| (i as f32 * 0.11).cos()).collect();
    let mut plain = 0.0f32;
    for (x, y) in a.iter().zip(&b) {
        plain += x * y;
    }
    assert_eq!(dot(&a, &b).to_bits(), plain.to_bits());
}
