//! The momentum prior (docs/design.md §5): position/velocity pairs driven by one action dimension,
//! with gravity, damping, bounces and clamping. Implements the intent where the
//! reference's code is wrong (it zeroes the velocity in one branch and takes a cosine for
//! `rad`).

use super::config::MomentumConfig;
use oswm_rng::Rng;
use std::f64::consts::TAU;

/// How a pair's position is bounded and observed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PairKind {
    /// An angle observed as its sine.
    Sin,
    /// An angle observed as its cosine.
    Cos,
    /// An angle observed as its cosine and its sine (three dims with the velocity; drawn
    /// in place of `Sin` or `Cos` with probability `p_angle_both`).
    CosSin,
    /// An angle observed wrapped, to `[0, 2 pi)` if `positive`, else to `(-pi, pi]`.
    Rad { positive: bool },
    /// A position in [-1, 1], observed raw.
    X,
    /// A height in [0, 1] with gravity pulling towards 0, observed raw.
    Y,
}

/// One position/velocity pair.
#[derive(Debug, Clone)]
pub struct Pair {
    /// Its kind.
    pub kind: PairKind,
    /// The action dimension that pushes it.
    pub control: usize,
    gravity: Option<f64>,
    damping: f64,
    /// Integration step of this pair.
    dt: f64,
    restitution: f64,
    velocity_sign: f64,
    cfg: MomentumConfig,
    /// Position (an angle for the angular kinds).
    pub p: f64,
    /// Velocity.
    pub v: f64,
}

impl Pair {
    /// A random pair controlled by one of `action_dims` action dimensions. The options
    /// beyond the paper's prior (`p_angle_both`, `dt_max`) draw from `rng` only when set,
    /// so that without them every dataset is the paper prior's, bit for bit.
    pub fn random(rng: &mut Rng, cfg: &MomentumConfig, action_dims: usize) -> Self {
        let mut kind = match rng.below(5) {
            0 => PairKind::Sin,
            1 => PairKind::Cos,
            2 => PairKind::Rad {
                positive: rng.chance(0.5),
            },
            3 => PairKind::X,
            _ => PairKind::Y,
        };
        if matches!(kind, PairKind::Sin | PairKind::Cos)
            && cfg.p_angle_both > 0.0
            && rng.chance(cfg.p_angle_both)
        {
            kind = PairKind::CosSin;
        }
        let dt = match cfg.dt_max {
            Some(hi) if hi > cfg.dt => (rng.range(cfg.dt.ln(), hi.ln())).exp(),
            _ => cfg.dt,
        };
        let gravity = rng
            .chance(cfg.p_gravity)
            .then(|| rng.range(cfg.gravity_min, cfg.gravity_max));
        let damping = rng.range(cfg.damping_min, cfg.damping_max);
        let restitution = match kind {
            PairKind::X if rng.chance(cfg.p_inelastic_x) => 0.0,
            _ => rng.range(cfg.restitution_min, cfg.restitution_max),
        };
        let velocity_sign = if rng.chance(0.5) { 1.0 } else { -1.0 };
        Pair {
            kind,
            control: rng.below(action_dims),
            gravity,
            damping,
            dt,
            restitution,
            velocity_sign,
            cfg: cfg.clone(),
            p: 0.0,
            v: 0.0,
        }
    }

    /// Draws a start position and velocity.
    pub fn reset(&mut self, rng: &mut Rng) {
        self.p = match self.kind {
            PairKind::X => rng.range(-1.0, 1.0),
            PairKind::Y => rng.range(0.0, 1.0),
            _ => rng.range(0.0, TAU),
        };
        self.v = rng.range(-self.cfg.reset_velocity, self.cfg.reset_velocity);
    }

    /// One integration step under the action vector `a`.
    pub fn step(&mut self, a: &[f32]) {
        let c = &self.cfg;
        let dt = self.dt;
        self.v += a[self.control] as f64 * dt;
        match self.kind {
            PairKind::Sin | PairKind::Cos | PairKind::CosSin | PairKind::Rad { .. } => {
                if let Some(g) = self.gravity {
                    self.v -= g * self.p.cos() * dt * 5.0;
                }
                self.v *= self.damping;
            }
            PairKind::Y => {
                if let Some(g) = self.gravity {
                    self.v -= g * self.p * dt;
                }
            }
            PairKind::X => {}
        }
        self.v = self.v.clamp(-c.max_velocity, c.max_velocity);
        self.p += self.v * dt;
        let bounds = match self.kind {
            PairKind::X => Some((-1.0, 1.0)),
            PairKind::Y => Some((0.0, 1.0)),
            _ => None,
        };
        if let Some((lo, hi)) = bounds {
            if self.p < lo || self.p > hi {
                self.p = self.p.clamp(lo, hi);
                self.v *= -self.restitution;
            }
        }
    }

    /// Whether the position is an angle (the sine, cosine and wrapped kinds).
    pub fn is_angle(&self) -> bool {
        !matches!(self.kind, PairKind::X | PairKind::Y)
    }

    /// State dims the pair is observed in: 3 for `CosSin`, else 2.
    pub fn dims(&self) -> usize {
        if self.kind == PairKind::CosSin {
            3
        } else {
            2
        }
    }

    /// An angle observed as both its cosine and its sine becomes one observed as its
    /// cosine (for a state with no room for the third dim).
    pub fn observe_cosine_only(&mut self) {
        if self.kind == PairKind::CosSin {
            self.kind = PairKind::Cos;
        }
    }

    /// Writes the observed position (one value, or the cosine and the sine) and then the
    /// velocity into `out[..self.dims()]`.
    pub fn observe_into(&self, out: &mut [f32]) {
        let pos = match self.kind {
            PairKind::Sin => self.p.sin(),
            PairKind::Cos | PairKind::CosSin => self.p.cos(),
            PairKind::Rad { positive: true } => self.p.rem_euclid(TAU),
            PairKind::Rad { positive: false } => self.p.sin().atan2(self.p.cos()),
            PairKind::X | PairKind::Y => self.p,
        };
        out[0] = pos as f32;
        if self.kind == PairKind::CosSin {
            out[1] = self.p.sin() as f32;
        }
        out[self.dims() - 1] = (self.velocity_sign * self.v) as f32;
    }
}
