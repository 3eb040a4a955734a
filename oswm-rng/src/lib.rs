//! The random numbers of oswm (the prior, the trainer, PPO, the experiments):
//! xoshiro256++ seeded through splitmix64, so that every stream (a dataset of a batch, an
//! initialisation, a PPO run) is derived from a seed and a path of integers, and results
//! do not depend on the thread count or on call order elsewhere. Its own crate, so that
//! PPO and the engine's users need no trainer to draw them; `no_std` with `alloc`.
#![no_std]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

use alloc::vec::Vec;

/// xoshiro256++ generator.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rng {
    s: [u64; 4],
}

fn splitmix(x: &mut u64) -> u64 {
    *x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Rng {
    /// A generator for `seed` and a stream path (for example `[step, dataset]`).
    pub fn new(seed: u64, path: &[u64]) -> Self {
        let mut x = seed;
        let mut h = splitmix(&mut x);
        for p in path {
            let mut y = h ^ p.wrapping_mul(0xD6E8_FEB8_6659_FD93);
            h = splitmix(&mut y);
        }
        let mut st = h;
        let s = [
            splitmix(&mut st),
            splitmix(&mut st),
            splitmix(&mut st),
            splitmix(&mut st),
        ];
        Rng { s }
    }

    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let r = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        r
    }

    /// Uniform in [0, 1) with 53 bits.
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    #[inline]
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Uniform f32 in [lo, hi).
    #[inline]
    pub fn range_f32(&mut self, lo: f32, hi: f32) -> f32 {
        self.range(lo as f64, hi as f64) as f32
    }

    /// Uniform integer in `0..n` (n > 0).
    #[inline]
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// True with probability `p`.
    #[inline]
    pub fn chance(&mut self, p: f64) -> bool {
        self.uniform() < p
    }

    /// A uniformly random permutation of `0..n` (Fisher-Yates).
    pub fn permutation(&mut self, n: usize) -> Vec<usize> {
        let mut v: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            let j = self.below(i + 1);
            v.swap(i, j);
        }
        v
    }
}

/// A float the Box-Muller transform is written for, with the math it takes: `f32` through
/// libm always (the engine's planner is `no_std`), `f64` through std with the `std`
/// feature (PPO's draws: std's and libm's `ln` and `cos` can differ in the last bit, so
/// the feature keeps the streams its figures were measured with)
/// and through libm without it.
pub trait NormalFloat: Copy + core::ops::Mul<Output = Self> {
    /// The smallest first uniform taken: a draw of 0 would make `ln` infinite.
    const TINY: Self;
    /// -2 ln(max(u, TINY)), the squared radius.
    fn squared_radius(u: Self) -> Self;
    /// The square root.
    fn sqrt(self) -> Self;
    /// cos(2 pi u), the angle's cosine.
    fn cos_turn(u: Self) -> Self;
}

impl NormalFloat for f32 {
    const TINY: f32 = 1e-7;
    fn squared_radius(u: f32) -> f32 {
        -2.0 * libm::logf(u.max(Self::TINY))
    }
    fn sqrt(self) -> f32 {
        libm::sqrtf(self)
    }
    fn cos_turn(u: f32) -> f32 {
        libm::cosf(core::f32::consts::TAU * u)
    }
}

impl NormalFloat for f64 {
    const TINY: f64 = 1e-300;
    #[cfg(feature = "std")]
    fn squared_radius(u: f64) -> f64 {
        -2.0 * u.max(Self::TINY).ln()
    }
    #[cfg(not(feature = "std"))]
    fn squared_radius(u: f64) -> f64 {
        -2.0 * libm::log(u.max(Self::TINY))
    }
    #[cfg(feature = "std")]
    fn sqrt(self) -> f64 {
        f64::sqrt(self)
    }
    #[cfg(not(feature = "std"))]
    fn sqrt(self) -> f64 {
        libm::sqrt(self)
    }
    #[cfg(feature = "std")]
    fn cos_turn(u: f64) -> f64 {
        (core::f64::consts::TAU * u).cos()
    }
    #[cfg(not(feature = "std"))]
    fn cos_turn(u: f64) -> f64 {
        libm::cos(core::f64::consts::TAU * u)
    }
}

/// A standard normal draw from two uniforms in [0, 1) by the Box-Muller transform (its
/// cosine half): `sqrt(-2 ln u1) cos(2 pi u2)`. The one normal of oswm: the planner's
/// sampling (f32) and PPO's initialisation and exploration (f64) both draw through it.
pub fn box_muller<F: NormalFloat>(u1: F, u2: F) -> F {
    F::squared_radius(u1).sqrt() * F::cos_turn(u2)
}

impl Rng {
    /// A standard normal draw ([`box_muller`] of two [`Rng::uniform`]s, in that order).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform();
        box_muller(u1, self.uniform())
    }
}

impl rand_core::RngCore for Rng {
    fn next_u32(&mut self) -> u32 {
        (Rng::next_u64(self) >> 32) as u32
    }
    fn next_u64(&mut self) -> u64 {
        Rng::next_u64(self)
    }
    fn fill_bytes(&mut self, dest: &mut [u8]) {
        for c in dest.chunks_mut(8) {
            let v = Rng::next_u64(self).to_le_bytes();
            c.copy_from_slice(&v[..c.len()]);
        }
    }
    fn try_fill_bytes(&mut self, dest: &mut [u8]) -> Result<(), rand_core::Error> {
        self.fill_bytes(dest);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::Rng;
    use alloc::vec::Vec;

    #[test]
    fn a_stream_is_a_function_of_its_seed_and_path() {
        let draw = |seed, path: &[u64]| {
            let mut r = Rng::new(seed, path);
            [r.next_u64(), r.next_u64(), r.next_u64()]
        };
        assert_eq!(draw(7, &[1, 2]), draw(7, &[1, 2]));
        for other in [
            draw(8, &[1, 2]),
            draw(7, &[2, 1]),
            draw(7, &[1]),
            draw(7, &[1, 2, 0]),
        ] {
            assert_ne!(draw(7, &[1, 2]), other);
        }
    }

    #[test]
    fn draws_stay_in_their_ranges() {
        let mut r = Rng::new(1, &[]);
        for n in [1usize, 2, 3, 1000] {
            assert!((0..2000).all(|_| r.below(n) < n));
        }
        assert!((0..2000).all(|_| (0.0..1.0).contains(&r.uniform())));
        let mut p = r.permutation(500);
        p.sort_unstable();
        assert_eq!(p, (0..500).collect::<Vec<_>>());
    }

    /// Mean and variance of `n` draws.
    fn moments(n: usize, mut draw: impl FnMut() -> f64) -> (f64, f64) {
        let v: Vec<f64> = (0..n).map(|_| draw()).collect();
        let mean = v.iter().sum::<f64>() / n as f64;
        let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1) as f64;
        (mean, var)
    }

    #[test]
    fn box_muller_draws_are_standard_normal_in_both_precisions() {
        // 200,000 draws: the mean's standard error is 0.0022, the variance's 0.0032.
        let mut rng = Rng::new(5, &[]);
        let (m, v) = moments(200_000, || rng.normal());
        assert!(m.abs() < 0.01 && (v - 1.0).abs() < 0.015, "f64: {m} {v}");
        let mut rng = Rng::new(6, &[]);
        let (m, v) = moments(200_000, || {
            let u1 = rng.uniform() as f32;
            super::box_muller(u1, rng.uniform() as f32) as f64
        });
        assert!(m.abs() < 0.01 && (v - 1.0).abs() < 0.015, "f32: {m} {v}");
        // A quarter of the mass lies beyond the quartile 0.6745, in each tail.
        let mut rng = Rng::new(7, &[]);
        let tail = (0..100_000).filter(|_| rng.normal() > 0.6745).count();
        assert!((24_000..26_000).contains(&tail), "{tail}");
    }

    #[test]
    fn box_muller_is_the_formula_each_caller_drew_before_it() {
        // The planner's f32 (libm) and PPO's f64 (std, with the feature) normals were
        // written out at their call sites; the one transform must give their bits, or
        // every reported MPC and PPO figure would move.
        let mut rng = Rng::new(8, &[]);
        for _ in 0..10_000 {
            let (a, b) = ((rng.next_u64() >> 40) as f32, (rng.next_u64() >> 40) as f32);
            let (u1, u2) = (a / (1u32 << 24) as f32, b / (1u32 << 24) as f32);
            let planner = libm::sqrtf(-2.0 * libm::logf(u1.max(1e-7)))
                * libm::cosf(core::f32::consts::TAU * u2);
            assert_eq!(super::box_muller(u1, u2).to_bits(), planner.to_bits());
            let (u1, u2) = (rng.uniform(), rng.uniform());
            #[cfg(feature = "std")]
            let ppo = (-2.0 * u1.max(1e-300).ln()).sqrt() * (core::f64::consts::TAU * u2).cos();
            #[cfg(not(feature = "std"))]
            let ppo = libm::sqrt(-2.0 * libm::log(u1.max(1e-300)))
                * libm::cos(core::f64::consts::TAU * u2);
            assert_eq!(super::box_muller(u1, u2).to_bits(), ppo.to_bits());
        }
        // A zero first uniform is clipped, not infinite.
        assert!(super::box_muller(0.0f32, 0.3).is_finite());
        assert!(super::box_muller(0.0f64, 0.3).is_finite());
    }
}
