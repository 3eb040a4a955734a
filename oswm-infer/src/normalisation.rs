//! Per-feature z-scoring of a dataset, shared by the trainer and the engine.
//!
//! The reference maps a zero-std feature through `nan_to_num`, which turns any value that
//! differs from the mean into ±3.4e38. Here a feature that does not vary normalises to 0,
//! always, and de-normalises to its mean. "Does not vary" is judged against the feature's
//! own magnitude, never an absolute size: its std is at most [`ZERO_STD_EPS`] times the
//! largest magnitude among its values, which is what f32 rounding alone can produce. So
//! a context in other units (every value times 1e-20 or 1e20) or far from zero (an offset
//! of a million times its spread) is read as the same context: predictions do not depend
//! on the units.

use alloc::vec::Vec;

/// Under this std relative to a feature's largest magnitude, the feature counts as
/// constant: four f32 rounding steps, so values that differ only by rounding are
/// constant and any real variation at an offset up to about 2e6 times it is not.
pub const ZERO_STD_EPS: f64 = 4.0 * f32::EPSILON as f64;

/// Under this std relative to the target's, a residual counts as constant (a fit that
/// leaves nothing the model could read).
pub const RESIDUAL_ZERO_STD: f64 = 1e-6;

/// Mean and unbiased standard deviation of each feature of a dataset; a std of exactly 0
/// marks a constant feature.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureStats {
    /// Per-feature mean, in the feature's raw units.
    pub mean: Vec<f32>,
    /// Per-feature unbiased (N-1) standard deviation, or 0 for a constant feature.
    pub std: Vec<f32>,
}

impl FeatureStats {
    /// Statistics of `rows` rows of `cols` features, row-major. Needs `rows >= 2`
    /// (callers check; with fewer every feature is reported constant).
    pub fn from_rows(data: &[f32], rows: usize, cols: usize) -> Self {
        let (mean, var) = Self::sums(data, rows, cols);
        let mut peak = alloc::vec![0.0f64; cols];
        for row in data.chunks_exact(cols.max(1)).take(rows) {
            for (p, v) in peak.iter_mut().zip(row) {
                *p = p.max(libm::fabs(*v as f64));
            }
        }
        let std = var
            .iter()
            .zip(&peak)
            .map(|(s, p)| {
                let sd = if rows < 2 {
                    0.0
                } else {
                    libm::sqrt(s / (rows - 1) as f64)
                };
                // `<=`: a column of zeros (peak 0) is constant too.
                if sd <= ZERO_STD_EPS * p || (sd as f32) == 0.0 {
                    0.0
                } else {
                    sd as f32
                }
            })
            .collect();
        FeatureStats {
            mean: mean.iter().map(|m| *m as f32).collect(),
            std,
        }
    }

    /// Statistics of residuals (a target less its closed-form baseline), `rows` rows of
    /// `cols` features: the mean and std of each, where a residual counts as constant only
    /// if its std is below [`RESIDUAL_ZERO_STD`] times the std of the target it is left from
    /// (`target`), so that a good fit's small residual stays visible to the model in any
    /// units, and a constant target's residual stays constant.
    pub fn from_residual_rows(
        data: &[f32],
        rows: usize,
        cols: usize,
        target: &FeatureStats,
    ) -> Self {
        let mut s = Self::from_rows_unthresholded(data, rows, cols);
        for (sd, t) in s.std.iter_mut().zip(&target.std) {
            if (*sd as f64) < RESIDUAL_ZERO_STD * *t as f64 || *t == 0.0 {
                *sd = 0.0;
            }
        }
        s
    }

    fn from_rows_unthresholded(data: &[f32], rows: usize, cols: usize) -> Self {
        let (mean, var) = Self::sums(data, rows, cols);
        let std = var
            .iter()
            .map(|s| {
                if rows < 2 {
                    0.0
                } else {
                    libm::sqrt(s / (rows - 1) as f64) as f32
                }
            })
            .collect();
        FeatureStats {
            mean: mean.iter().map(|m| *m as f32).collect(),
            std,
        }
    }

    /// Per-feature means and sums of squared deviations, in f64.
    fn sums(data: &[f32], rows: usize, cols: usize) -> (Vec<f64>, Vec<f64>) {
        let mut mean = alloc::vec![0.0f64; cols];
        for r in 0..rows {
            for (m, v) in mean.iter_mut().zip(&data[r * cols..(r + 1) * cols]) {
                *m += *v as f64;
            }
        }
        mean.iter_mut().for_each(|m| *m /= rows.max(1) as f64);
        let mut var = alloc::vec![0.0f64; cols];
        for r in 0..rows {
            for ((s, m), v) in var
                .iter_mut()
                .zip(&mean)
                .zip(&data[r * cols..(r + 1) * cols])
            {
                let d = *v as f64 - m;
                *s += d * d;
            }
        }
        (mean, var)
    }

    /// Normalised value of feature `i`.
    #[inline]
    pub fn normalise(&self, i: usize, v: f32) -> f32 {
        let s = self.std[i];
        if s == 0.0 {
            0.0
        } else {
            (v - self.mean[i]) / s
        }
    }

    /// Raw value of feature `i` from a normalised one (the mean for a constant feature).
    #[inline]
    pub fn denormalise(&self, i: usize, z: f32) -> f32 {
        z * self.std[i] + self.mean[i]
    }

    /// Normalises rows of `mean.len()` features in place.
    pub fn normalise_rows(&self, data: &mut [f32]) {
        let cols = self.mean.len();
        for row in data.chunks_exact_mut(cols) {
            for (i, v) in row.iter_mut().enumerate() {
                *v = self.normalise(i, *v);
            }
        }
    }
}
