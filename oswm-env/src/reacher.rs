//! Reacher-v4 as gymnasium 1.x runs it on MuJoCo, in plain Rust.
//!
//! The model is gymnasium's `reacher.xml`: a two-link planar arm (capsules of radius 0.01
//! and length 0.1, hinge axes along z, so gravity does no work) and a target on two slide
//! joints. Everything MuJoCo derives from that file is derived here the same way: the link
//! masses and inertias from the geoms at density 1000, the mass matrix of the chain with
//! the joints' armature, the Coriolis forces, the damping, the motors (gear 200, control
//! clamped to [-1, 1]), the soft joint limits (`solref` 0.02 1, `solimp` 0.9 0.95 0.001
//! 0.5 2, regularised by `dof_invweight0`) and MuJoCo's four-stage Runge-Kutta step of
//! 0.01 s, taken twice per environment step.
//!
//! One MuJoCo detail shows in the rewards: gymnasium measures the fingertip from
//! `data.xpos`, which after `mj_step` holds the kinematics of the last Runge-Kutta stage
//! (the state `q0 + h v2`), not of the state the step ends in. The environment keeps that
//! stage's joint angles, as MuJoCo keeps its `xpos`, and [`Env::set_state`] refreshes them
//! the way gymnasium's `set_state` (through `mj_forward`) does.

use crate::{check_state, continuous, uniform, Env, EnvError, Space, Step};
use alloc::vec;
use alloc::vec::Vec;
use core::f64::consts::PI;
use rand_core::RngCore;

/// MuJoCo's integration step, seconds.
const TIMESTEP: f64 = 0.01;
/// MuJoCo steps per environment step.
const FRAME_SKIP: usize = 2;
/// Motor gear: torque per unit of control, N m.
const GEAR: f64 = 200.0;
/// Joint armature of both arm joints, kg m².
const ARMATURE: f64 = 1.0;
/// Joint damping of both arm joints, N m s / rad.
const DAMPING: f64 = 1.0;
/// Geom density MuJoCo assumes when none is given, kg / m³.
const DENSITY: f64 = 1000.0;
/// Link length (capsule `fromto` 0 to 0.1) and the elbow's offset from the shoulder, m.
const LINK: f64 = 0.1;
/// Capsule radius of both links, m.
const LINK_RADIUS: f64 = 0.01;
/// Fingertip sphere: its offset from the elbow and its radius, m.
const FINGERTIP_OFFSET: f64 = 0.11;
const FINGERTIP_RADIUS: f64 = 0.01;
/// Target sphere radius, m.
const TARGET_RADIUS: f64 = 0.009;
/// Height of the arm's and the target's bodies above the floor, m.
const HEIGHT: f64 = 0.01;
/// The target body's position in the model (its slide joints' `ref`), m.
const TARGET_REF: [f64; 2] = [0.1, -0.1];
/// Joint ranges: the elbow, then the target's x and y (the shoulder is unlimited).
const ELBOW_RANGE: [f64; 2] = [-3.0, 3.0];
const TARGET_RANGE: [f64; 2] = [-0.27, 0.27];
/// The joints' `solref` (time constant s, damping ratio) and `solimp`.
const SOLREF: [f64; 2] = [0.02, 1.0];
const SOLIMP: [f64; 5] = [0.9, 0.95, 0.001, 0.5, 2.0];
/// MuJoCo's `mjMINVAL`.
const MINVAL: f64 = 1e-15;
/// Steps per episode.
const MAX_STEPS: usize = 50;

/// Mass and moment of inertia about the hinge axis (through the centre of mass) of a
/// capsule lying across the axis, as MuJoCo computes them (cylinder plus two hemispheres).
fn capsule(radius: f64, length: f64) -> (f64, f64) {
    let cylinder = DENSITY * PI * radius * radius * length;
    let sphere = DENSITY * 4.0 / 3.0 * PI * radius * radius * radius;
    let transverse = cylinder * (length * length / 12.0 + radius * radius / 4.0)
        + sphere
            * (2.0 * radius * radius / 5.0 + length * length / 4.0 + 3.0 * length * radius / 8.0);
    (cylinder + sphere, transverse)
}

/// Mass and central moment of inertia of a solid sphere.
fn sphere(radius: f64) -> (f64, f64) {
    let mass = DENSITY * 4.0 / 3.0 * PI * radius * radius * radius;
    (mass, 2.0 / 5.0 * mass * radius * radius)
}

/// The arm's inertial constants, derived from the geoms of `reacher.xml`.
#[derive(Debug, Clone, Copy)]
struct Inertia {
    /// Upper link about the shoulder: `I + m c²`, kg m².
    upper: f64,
    /// Lower link and fingertip together: mass (kg), first moment about the elbow along
    /// the link (kg m), moment of inertia about the elbow (kg m²).
    lower_mass: f64,
    lower_first: f64,
    lower_moment: f64,
    /// Target body mass (both slide joints), kg.
    target_mass: f64,
    /// `dof_invweight0` of the elbow and of the target's joints: the diagonal of the
    /// inverse mass matrix at `qpos0`, MuJoCo's scale for the limits' regularisation.
    elbow_invweight0: f64,
    target_invweight0: f64,
}

impl Inertia {
    fn derive() -> Self {
        let (m_link, i_link) = capsule(LINK_RADIUS, LINK);
        let (m_tip, i_tip) = sphere(FINGERTIP_RADIUS);
        let (m_target, _) = sphere(TARGET_RADIUS);
        let c = LINK / 2.0;
        let mut inertia = Inertia {
            upper: i_link + m_link * c * c,
            lower_mass: m_link + m_tip,
            lower_first: m_link * c + m_tip * FINGERTIP_OFFSET,
            lower_moment: i_link
                + m_link * c * c
                + i_tip
                + m_tip * FINGERTIP_OFFSET * FINGERTIP_OFFSET,
            target_mass: m_target,
            elbow_invweight0: 0.0,
            target_invweight0: 1.0 / m_target,
        };
        let m = inertia.mass_matrix(0.0);
        inertia.elbow_invweight0 = m[0] / (m[0] * m[2] - m[1] * m[1]);
        inertia
    }

    /// The arm's mass matrix `[M00, M01, M11]` at elbow angle `q1`, armature included.
    fn mass_matrix(&self, q1: f64) -> [f64; 3] {
        let coupling = LINK * self.lower_first * libm::cos(q1);
        let m11 = self.lower_moment + ARMATURE;
        let m01 = self.lower_moment + coupling;
        let m00 = self.upper
            + self.lower_moment
            + self.lower_mass * LINK * LINK
            + 2.0 * coupling
            + ARMATURE;
        [m00, m01, m11]
    }
}

/// MuJoCo's impedance `d(r)` of a constraint violated by `pos` (m or rad), for `SOLIMP`.
fn impedance(pos: f64) -> f64 {
    let [d0, dwidth, width, mid, power] = SOLIMP;
    let mut x = pos / width;
    if x < 0.0 {
        x = -x;
    }
    if x >= 1.0 || x <= 0.0 {
        return if x >= 1.0 { dwidth } else { d0 };
    }
    debug_assert!(power == 2.0);
    let y = if x <= mid {
        x * x / mid
    } else {
        1.0 - (1.0 - x) * (1.0 - x) / (1.0 - mid)
    };
    d0 + y * (dwidth - d0)
}

/// The generalised force (N m for a hinge, N for a slide) that a joint's soft limit
/// applies along its own degree of freedom, given the joint's value and velocity, its
/// unconstrained acceleration, `a = J M⁻¹ Jᵀ` (the joint's diagonal of the inverse mass
/// matrix) and its `invweight0`; zero while the limit is not violated or not pushing.
///
/// With one active row, MuJoCo's soft-constraint problem (minimise
/// `½‖q̈ - q̈₀‖²_M + ½ D (J q̈ - a_ref)²`, the second term only while `J q̈ < a_ref`) has
/// the closed-form solution `f = -(J q̈₀ - a_ref) / (A + R)`, which its Newton solver
/// converges to. The elbow's and the target's limits act on separate blocks of the mass
/// matrix, so each is solved on its own.
fn limit_force(range: [f64; 2], q: f64, v: f64, acc: f64, a: f64, invweight0: f64) -> f64 {
    let timeconst = SOLREF[0].max(2.0 * TIMESTEP);
    let dampratio = SOLREF[1];
    let dmax = SOLIMP[1];
    let k = 1.0 / (dmax * dmax * timeconst * timeconst * dampratio * dampratio).max(MINVAL);
    let b = 2.0 / (dmax * timeconst).max(MINVAL);
    for (side, bound) in [(-1.0, range[0]), (1.0, range[1])] {
        let dist = side * (bound - q);
        if dist < 0.0 {
            let jac = -side;
            let imp = impedance(dist);
            let r = ((1.0 - imp) * invweight0 / imp).max(MINVAL);
            let aref = -b * (jac * v) - k * imp * dist;
            let jar = jac * acc - aref;
            if jar < 0.0 {
                return jac * (-jar / (a + r));
            }
        }
    }
    0.0
}

/// The reaching task: move the fingertip to the target.
#[derive(Debug, Clone)]
pub struct Reacher {
    inertia: Inertia,
    /// MuJoCo's `qpos` (shoulder, elbow, target x, target y) and `qvel`.
    qpos: [f64; 4],
    qvel: [f64; 4],
    /// The `qpos` at which MuJoCo last evaluated the kinematics (what `data.xpos` shows).
    kinematics_qpos: [f64; 4],
    steps: usize,
    reset: bool,
}

impl Default for Reacher {
    fn default() -> Self {
        Reacher {
            inertia: Inertia::derive(),
            qpos: [0.0, 0.0, TARGET_REF[0], TARGET_REF[1]],
            qvel: [0.0; 4],
            kinematics_qpos: [0.0, 0.0, TARGET_REF[0], TARGET_REF[1]],
            steps: 0,
            reset: false,
        }
    }
}

impl Reacher {
    /// The fingertip minus the target (m, world frame) from the kinematics at `qpos`.
    pub fn fingertip_to_target(qpos: &[f64; 4]) -> [f64; 3] {
        let (s0, c0) = (libm::sin(qpos[0]), libm::cos(qpos[0]));
        let (s01, c01) = (libm::sin(qpos[0] + qpos[1]), libm::cos(qpos[0] + qpos[1]));
        let tip = [
            LINK * c0 + FINGERTIP_OFFSET * c01,
            LINK * s0 + FINGERTIP_OFFSET * s01,
            HEIGHT,
        ];
        let target = [
            TARGET_REF[0] + (qpos[2] - TARGET_REF[0]),
            TARGET_REF[1] + (qpos[3] - TARGET_REF[1]),
            HEIGHT,
        ];
        [tip[0] - target[0], tip[1] - target[1], tip[2] - target[2]]
    }

    /// MuJoCo's forward dynamics: `qacc` at a state, for motor controls `ctrl`.
    fn acceleration(&self, qpos: &[f64; 4], qvel: &[f64; 4], ctrl: [f64; 2]) -> [f64; 4] {
        let inertia = &self.inertia;
        let [m00, m01, m11] = inertia.mass_matrix(qpos[1]);
        let h = LINK * inertia.lower_first * libm::sin(qpos[1]);
        let bias = [
            -h * (2.0 * qvel[0] * qvel[1] + qvel[1] * qvel[1]),
            h * qvel[0] * qvel[0],
        ];
        let force = [
            GEAR * ctrl[0] - DAMPING * qvel[0] - bias[0],
            GEAR * ctrl[1] - DAMPING * qvel[1] - bias[1],
        ];
        let det = m00 * m11 - m01 * m01;
        let inv = [m11 / det, -m01 / det, m00 / det];
        let mut acc = [
            inv[0] * force[0] + inv[1] * force[1],
            inv[1] * force[0] + inv[2] * force[1],
            0.0,
            0.0,
        ];
        let f = limit_force(
            ELBOW_RANGE,
            qpos[1],
            qvel[1],
            acc[1],
            inv[2],
            inertia.elbow_invweight0,
        );
        acc[0] += inv[1] * f;
        acc[1] += inv[2] * f;
        for i in 2..4 {
            let a = 1.0 / inertia.target_mass;
            acc[i] += a * limit_force(
                TARGET_RANGE,
                qpos[i],
                qvel[i],
                acc[i],
                a,
                inertia.target_invweight0,
            );
        }
        acc
    }

    /// One `mj_step` with MuJoCo's RK4 tableau; leaves `kinematics_qpos` at the last
    /// stage, as MuJoCo leaves `xpos`.
    fn mj_step(&mut self, ctrl: [f64; 2]) {
        const A: [f64; 3] = [0.5, 0.5, 1.0];
        const B: [f64; 4] = [1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0];
        let h = TIMESTEP;
        let (q0, v0) = (self.qpos, self.qvel);
        let mut vel = [[0.0f64; 4]; 4];
        let mut acc = [[0.0f64; 4]; 4];
        vel[0] = v0;
        acc[0] = self.acceleration(&q0, &v0, ctrl);
        let mut stage_q = q0;
        for i in 1..4 {
            let mut q = q0;
            let mut v = v0;
            for j in 0..4 {
                q[j] += h * (A[i - 1] * vel[i - 1][j]);
                v[j] += h * (A[i - 1] * acc[i - 1][j]);
            }
            vel[i] = v;
            acc[i] = self.acceleration(&q, &v, ctrl);
            stage_q = q;
        }
        for j in 0..4 {
            let (mut dq, mut dv) = (0.0, 0.0);
            for s in 0..4 {
                dq += vel[s][j] * B[s];
                dv += acc[s][j] * B[s];
            }
            self.qvel[j] = v0[j] + dv * h;
            self.qpos[j] = q0[j] + dq * h;
        }
        self.kinematics_qpos = stage_q;
    }
}

impl Env for Reacher {
    fn name(&self) -> &'static str {
        "Reacher-v4"
    }
    fn observation_space(&self) -> Space {
        Space::Box {
            low: vec![f32::MIN; 11],
            high: vec![f32::MAX; 11],
        }
    }
    fn action_space(&self) -> Space {
        Space::Box {
            low: vec![-1.0; 2],
            high: vec![1.0; 2],
        }
    }
    fn max_episode_steps(&self) -> usize {
        MAX_STEPS
    }
    fn reset(&mut self, rng: &mut dyn RngCore) -> Vec<f32> {
        let init = [0.0, 0.0, TARGET_REF[0], TARGET_REF[1]];
        let mut qpos = [0.0; 4];
        for (q, q0) in qpos.iter_mut().zip(init) {
            *q = uniform(rng, -0.1, 0.1) + q0;
        }
        let goal = loop {
            let g = [uniform(rng, -0.2, 0.2), uniform(rng, -0.2, 0.2)];
            if libm::sqrt(g[0] * g[0] + g[1] * g[1]) < 0.2 {
                break g;
            }
        };
        qpos[2] = goal[0];
        qpos[3] = goal[1];
        let mut qvel = [0.0; 4];
        for v in qvel.iter_mut() {
            *v = uniform(rng, -0.005, 0.005);
        }
        qvel[2] = 0.0;
        qvel[3] = 0.0;
        self.qpos = qpos;
        self.qvel = qvel;
        self.kinematics_qpos = qpos;
        self.steps = 0;
        self.reset = true;
        self.observation()
    }
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        let a = continuous(action, 2)?;
        if !self.reset {
            return Err(EnvError::NotReset);
        }
        let d = Self::fingertip_to_target(&self.kinematics_qpos);
        let reward_dist = -libm::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        // numpy squares and sums a float32 action in float32.
        let reward_ctrl = -(a[0] * a[0] + a[1] * a[1]);
        let ctrl = [
            (a[0] as f64).clamp(-1.0, 1.0),
            (a[1] as f64).clamp(-1.0, 1.0),
        ];
        for _ in 0..FRAME_SKIP {
            self.mj_step(ctrl);
        }
        self.steps = self.steps.saturating_add(1);
        Ok(Step {
            observation: crate::inline(&self.observation()),
            reward: reward_dist + reward_ctrl as f64,
            terminated: false,
            truncated: self.steps >= MAX_STEPS,
        })
    }
    fn state(&self) -> Vec<f64> {
        if !self.reset {
            return Vec::new();
        }
        self.qpos.iter().chain(&self.qvel).copied().collect()
    }
    fn set_state(&mut self, state: &[f64], steps: usize) -> Result<(), EnvError> {
        check_state(state, 8)?;
        self.qpos.copy_from_slice(&state[..4]);
        self.qvel.copy_from_slice(&state[4..]);
        self.kinematics_qpos = self.qpos;
        self.steps = steps;
        self.reset = true;
        Ok(())
    }
    fn observation(&self) -> Vec<f32> {
        if !self.reset {
            return Vec::new();
        }
        let [q0, q1, tx, ty] = self.qpos;
        let d = Self::fingertip_to_target(&self.kinematics_qpos);
        [
            libm::cos(q0),
            libm::cos(q1),
            libm::sin(q0),
            libm::sin(q1),
            tx,
            ty,
            self.qvel[0],
            self.qvel[1],
            d[0],
            d[1],
            d[2],
        ]
        .iter()
        .map(|v| *v as f32)
        .collect()
    }
    fn terminates(&self, _: &[f32]) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The masses and inertias MuJoCo 4.0.1 compiles from `reacher.xml`
    /// (`model.body_mass`, `model.body_inertia`, `model.dof_invweight0`).
    #[test]
    fn derived_inertia_is_mujocos() {
        let (m, i) = capsule(LINK_RADIUS, LINK);
        assert!((m - 0.03560471674068432).abs() < 1e-16);
        assert!((i - 3.9175660390264734e-05).abs() < 1e-19);
        let (m, i) = sphere(FINGERTIP_RADIUS);
        assert!((m - 0.00418879020478639).abs() < 1e-17);
        assert!((i - 1.6755160819145565e-07).abs() < 1e-21);
        let inertia = Inertia::derive();
        assert!((inertia.target_mass - 0.00305362805928928).abs() < 1e-17);
        assert!((inertia.elbow_invweight0 - 0.9998211549602818).abs() < 1e-14);
        let m = inertia.mass_matrix(0.0);
        let shoulder = m[2] / (m[0] * m[2] - m[1] * m[1]);
        assert!((shoulder - 0.998848128391818).abs() < 1e-14);
    }

    #[test]
    fn controls_clamp_to_the_range_but_cost_their_square() {
        let start = [0.3, -0.2, 0.05, 0.1, 0.5, -1.0, 0.0, 0.0];
        let mut a = Reacher::default();
        let mut b = Reacher::default();
        a.set_state(&start, 0).unwrap();
        b.set_state(&start, 0).unwrap();
        let sa = a.step(&[1.5, -2.0]).unwrap();
        let sb = b.step(&[1.0, -1.0]).unwrap();
        assert_eq!(a.state(), b.state());
        assert_eq!(sa.observation, sb.observation);
        assert!((sb.reward - sa.reward - 4.25).abs() < 1e-12);
    }

    /// Without control and away from the limit, damping only takes energy out: the arm's
    /// kinetic energy `½ vᵀ M v` falls every step.
    #[test]
    fn damping_dissipates_kinetic_energy() {
        let mut env = Reacher::default();
        env.set_state(&[0.0, 0.5, 0.1, -0.1, 3.0, -4.0, 0.0, 0.0], 0)
            .unwrap();
        let energy = |env: &Reacher| {
            let [m00, m01, m11] = env.inertia.mass_matrix(env.qpos[1]);
            let [v0, v1, _, _] = env.qvel;
            0.5 * (m00 * v0 * v0 + 2.0 * m01 * v0 * v1 + m11 * v1 * v1)
        };
        let mut last = energy(&env);
        for _ in 0..50 {
            env.step(&[0.0, 0.0]).unwrap();
            assert!(env.qpos[1].abs() < 2.9);
            let e = energy(&env);
            assert!(e < last, "{e} >= {last}");
            last = e;
        }
        assert!(last < 0.2 * 0.5 * 25.0);
    }

    /// Full torque on the elbow drives it into its soft limit, which holds it a little
    /// past 3 rad (the penetration of MuJoCo's soft constraint) and no further.
    #[test]
    fn the_elbow_limit_holds_against_full_torque() {
        for sign in [1.0f32, -1.0] {
            let mut env = Reacher::default();
            env.set_state(&[0.0, 0.0, 0.1, -0.1, 0.0, 0.0, 0.0, 0.0], 0)
                .unwrap();
            let mut deepest = 0.0f64;
            for _ in 0..MAX_STEPS {
                env.step(&[0.0, sign]).unwrap();
                deepest = deepest.max(env.qpos[1].abs());
            }
            assert!(deepest > 3.0 && deepest < 3.3, "{deepest}");
            assert!((env.qpos[1].abs() - 3.0).abs() < 0.1);
        }
    }
}
