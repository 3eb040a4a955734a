//! The random numbers of oswm (the prior, the trainer, PPO, the experiments):
//! xoshiro256++ seeded through splitmix64, so that every stream (a dataset of a batch, an
//! initialisation, a PPO run) is derived from a seed and a path of integers, and results
//! do not depend on the thread count or on call order elsewhere. Its own crate, so that
//! PPO and the engine's users need no trainer to draw them; `no_std` with `alloc`.
#![no_std]

extern crate alloc;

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
}
