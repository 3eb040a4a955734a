//! Buffers whose first value starts a 64-byte cache line, for the products' operands and
//! results. An AMX tile row is 64 bytes (32 bf16 or 16 f32); a row that starts off a line
//! touches two lines instead of one, and the allocator promises only 16 bytes. Measured
//! on the 2-core AMX Xeon (`PAUSE=PID bash tools/experiments/bench/train_step_ab.sh 20206bf c600fd8`,
//! `results/bench/train_step_ab.txt`): with the packed operands, the trainer's activations
//! and its weight gradients on lines, the paper-size bf16 training step went from about
//! 2.0 s to about 1.4 s.

use core::ops::{Deref, DerefMut};

/// `len` values of `T` starting on a 64-byte line; they deref to a slice. The storage
/// grows and is never given back, so a buffer reused for the same sizes allocates once.
#[derive(Debug, Clone, Default)]
pub struct Aligned<T> {
    raw: Vec<T>,
    /// Values of `raw` before the first line start.
    start: usize,
    len: usize,
}

impl<T: Copy + Default> Aligned<T> {
    /// Values that fit before a line start, at most.
    const SLACK: usize = 64 / core::mem::size_of::<T>() - 1;

    /// `n` values, holding whatever they held (the caller overwrites all `n`; values may
    /// move when the storage grows).
    pub fn sized(&mut self, n: usize) -> &mut [T] {
        self.raw
            .resize(self.raw.len().max(n + Self::SLACK), T::default());
        // `align_offset` may answer "unknown" only in const evaluation; a line start is
        // then at most SLACK values on.
        self.start = self.raw.as_ptr().align_offset(64).min(Self::SLACK);
        self.len = n;
        &mut self.raw[self.start..self.start + n]
    }

    /// `n` default values (zeros), for buffers accumulated into or written in part.
    pub fn zeroed(&mut self, n: usize) -> &mut [T] {
        let v = self.sized(n);
        v.fill(T::default());
        v
    }
}

impl<T> Deref for Aligned<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        &self.raw[self.start..self.start + self.len]
    }
}

impl<T> DerefMut for Aligned<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        &mut self.raw[self.start..self.start + self.len]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_size_starts_on_a_line_and_zeroed_means_zeros() {
        let mut b = Aligned::<f32>::default();
        let mut h = Aligned::<u16>::default();
        for n in [0, 1, 15, 16, 17, 1000, 3, 100_000, 7] {
            b.sized(n).fill(1.0);
            assert_eq!(b.len(), n);
            assert_eq!(b.as_ptr() as usize % 64, 0, "f32 x {n}");
            assert!(b.zeroed(n).iter().all(|v| *v == 0.0));
            h.sized(n);
            assert_eq!(h.as_ptr() as usize % 64, 0, "u16 x {n}");
        }
    }
}
