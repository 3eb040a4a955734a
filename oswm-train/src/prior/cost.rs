//! Control costs as rewards (not in the paper's prior; `p_cost_reward` turns them on).
//!
//! The paper's reward is the constant 1 or a small random network of `(s, s', a)`. The
//! rewards of control tasks are mostly a cost instead: a weighted squared error or a
//! distance of some observed state dims from a goal, plus a squared action (Pendulum-v1:
//! `-(theta^2 + 0.1 thetadot^2 + 0.001 u^2)`; Reacher-v4: `-|fingertip - target| -
//! |a|^2`). Measured with the default model on 1,000 random context transitions, the
//! reward is 89 % of OSWM's one-step error on Pendulum-v1 and 86 % on Reacher-v4
//! (`oswm experiment finetune`'s per-term table), so the prior draws such costs too.

use oswm_rng::Rng;
use std::f64::consts::{PI, TAU};

/// Squared-error weights of the chosen state dims are log-uniform in this range (per
/// squared observation unit): the terms of one cost differ by up to 100x, as Pendulum's
/// angle and velocity terms differ by 10x.
const STATE_WEIGHT: (f64, f64) = (0.1, 10.0);
/// Squared-action weights are log-uniform from this to `action_weight_max` (per squared
/// force unit): Pendulum-v1 charges 0.001 a squared newton-metre, Reacher-v4 1.
pub const ACTION_WEIGHT_MIN: f64 = 1e-3;
/// The default top of the squared-action weights. With it the action terms are mostly far
/// smaller than the state terms (weights up to 10), where Reacher-v4's squared action
/// dominates its reward under random actions (`prior.cost_action_weight_max` raises it).
pub const ACTION_WEIGHT_MAX: f64 = 1.0;

/// `r = -(D + sum_j u_j a_j^2)` with `D = sum_i w_i (x_i - g_i)^2`, or its square root
/// (a distance), over a random non-empty subset of the state dims and a random subset of
/// the action dims; `x` is the state before the step or after it.
#[derive(Debug, Clone, PartialEq)]
pub struct CostReward {
    /// `(state dim, weight w_i, goal g_i)`; at least one.
    state_terms: Vec<(usize, f32, f32)>,
    /// `(action dim, weight u_j)` on the force the dynamics see; possibly none.
    action_terms: Vec<(usize, f32)>,
    /// `(momentum pair, weight, goal angle)`: `w * wrap(angle - goal)^2` with the angle
    /// wrapped to `[-pi, pi)`, added to `D`. Pendulum-v1's `theta^2` is of this form, and
    /// no quadratic of the observed cosine and sine is (`p_cost_angle`; possibly none).
    angle_terms: Vec<(usize, f32, f32)>,
    /// Whether `D` is the square root of the weighted sum (a distance, as Reacher-v4's).
    distance: bool,
    /// Whether `x` is `s'` (else `s`, as Pendulum-v1 and Reacher-v4 charge the state the
    /// action was taken in).
    on_next_state: bool,
}

fn log_uniform(rng: &mut Rng, (lo, hi): (f64, f64)) -> f32 {
    (lo.ln() + rng.uniform() * (hi / lo).ln()).exp() as f32
}

impl CostReward {
    /// Draws a cost over `goal.len()` state dims and `action_dims` action dims; `goal` is
    /// a state the environment reaches (the caller's choice: one step after a reset), so
    /// that the costs of the visited states are not all on one side of it.
    pub fn random(rng: &mut Rng, goal: &[f32], action_dims: usize, action_weight_max: f64) -> Self {
        let ds = goal.len();
        let mut chosen: Vec<usize> = (0..ds).filter(|_| rng.chance(0.5)).collect();
        if chosen.is_empty() {
            chosen.push(rng.below(ds));
        }
        let state_terms = chosen
            .into_iter()
            .map(|i| (i, log_uniform(rng, STATE_WEIGHT), goal[i]))
            .collect();
        let mut action_terms = Vec::new();
        for j in 0..action_dims {
            if rng.chance(0.5) {
                let range = (ACTION_WEIGHT_MIN, action_weight_max);
                action_terms.push((j, log_uniform(rng, range)));
            }
        }
        CostReward {
            state_terms,
            action_terms,
            angle_terms: Vec::new(),
            distance: rng.chance(0.5),
            on_next_state: rng.chance(0.5),
        }
    }

    /// Adds, with probability `p` each, a wrapped-angle term for the angular momentum
    /// pairs `pairs` (indices into the environment's pairs), with a goal angle uniform on
    /// the circle.
    pub fn with_angle_terms(mut self, rng: &mut Rng, pairs: &[usize], p: f64) -> Self {
        for &pair in pairs {
            if rng.chance(p) {
                let w = log_uniform(rng, STATE_WEIGHT);
                self.angle_terms.push((pair, w, rng.range(0.0, TAU) as f32));
            }
        }
        self
    }

    /// The reward of one transition.
    pub fn reward(&self, t: Transition) -> f32 {
        let (x, angles) = if self.on_next_state {
            (t.next, t.positions.1)
        } else {
            (t.s, t.positions.0)
        };
        let angle_squared: f32 = self
            .angle_terms
            .iter()
            .map(|&(pair, w, g)| {
                let d = ((angles[pair] - g as f64 + PI).rem_euclid(TAU) - PI) as f32;
                w * d * d
            })
            .sum();
        let squared: f32 = self
            .state_terms
            .iter()
            .map(|&(i, w, g)| w * (x[i] - g) * (x[i] - g))
            .sum::<f32>()
            + angle_squared;
        let state_cost = if self.distance {
            squared.sqrt()
        } else {
            squared
        };
        let action_cost: f32 = self
            .action_terms
            .iter()
            .map(|&(j, u)| u * t.a[j] * t.a[j])
            .sum();
        -(state_cost + action_cost)
    }
}

/// One transition as a cost sees it.
#[derive(Debug, Clone, Copy)]
pub struct Transition<'a> {
    /// The observed state before the step.
    pub s: &'a [f32],
    /// The observed state after it.
    pub next: &'a [f32],
    /// The force the dynamics saw.
    pub a: &'a [f32],
    /// The momentum pairs' positions (angles, in radians, for the angular kinds), before
    /// and after the step.
    pub positions: (&'a [f64], &'a [f64]),
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cost of Pendulum-v1's form, written by hand: squared terms of the state before
    /// the step and of the action.
    #[test]
    fn a_squared_cost_charges_the_state_before_the_step_and_the_action() {
        let c = CostReward {
            state_terms: vec![(0, 1.0, 1.0), (2, 0.1, 0.0)],
            action_terms: vec![(0, 0.001)],
            angle_terms: Vec::new(),
            distance: false,
            on_next_state: false,
        };
        let (s, next, a) = ([0.5, 9.0, 2.0], [7.0, 7.0, 7.0], [3.0]);
        let want = -(0.25 + 0.1 * 4.0 + 0.001 * 9.0);
        assert!((c.reward(step(&s, &next, &a)) - want).abs() < 1e-6);
    }

    /// Reacher-v4's form: the distance of two dims from the goal and the squared action.
    #[test]
    fn a_distance_cost_is_the_root_of_the_weighted_squares_of_the_next_state() {
        let c = CostReward {
            state_terms: vec![(1, 1.0, 0.0), (2, 1.0, 1.0)],
            action_terms: vec![(0, 1.0), (1, 1.0)],
            angle_terms: Vec::new(),
            distance: true,
            on_next_state: true,
        };
        let (s, next, a) = ([9.0, 9.0, 9.0], [0.0, 3.0, 5.0], [0.5, -0.5]);
        assert!((c.reward(step(&s, &next, &a)) - -(5.0 + 0.5)).abs() < 1e-6);
    }

    fn step<'a>(s: &'a [f32], next: &'a [f32], a: &'a [f32]) -> Transition<'a> {
        Transition {
            s,
            next,
            a,
            positions: (&[], &[]),
        }
    }

    /// Pendulum-v1's squared angle: the difference is wrapped, so an angle of 3 rad is
    /// 0.28 rad from a goal of -3 rad, not 6, and the angle before the step is charged.
    #[test]
    fn an_angle_term_charges_the_wrapped_angle_from_its_goal() {
        let c = CostReward {
            state_terms: vec![(0, 0.0, 0.0)],
            action_terms: Vec::new(),
            angle_terms: vec![(1, 1.0, -3.0)],
            distance: false,
            on_next_state: false,
        };
        let t = Transition {
            s: &[0.0],
            next: &[0.0],
            a: &[0.0],
            positions: (&[0.0, 3.0], &[0.0, -3.0]),
        };
        let d = 6.0 - TAU;
        assert!(
            (c.reward(t) - -(d * d) as f32).abs() < 1e-6,
            "{}",
            c.reward(t)
        );
        let after = CostReward {
            on_next_state: true,
            ..c
        };
        assert_eq!(after.reward(t), 0.0);
    }

    #[test]
    fn every_drawn_cost_charges_a_state_dim_with_weights_in_range_and_goals_from_the_state() {
        let goal = [0.3, -1.0, 2.5, 4.0];
        for i in 0..500 {
            let mut rng = Rng::new(i, &[0xC057]);
            let c = CostReward::random(&mut rng, &goal, 3, ACTION_WEIGHT_MAX);
            assert!(!c.state_terms.is_empty());
            for &(d, w, g) in &c.state_terms {
                assert_eq!(g, goal[d]);
                assert!(
                    (0.1 * (1.0 - 1e-6)..=10.0 * (1.0 + 1e-6)).contains(&w),
                    "{w}"
                );
            }
            for &(j, u) in &c.action_terms {
                assert!(
                    j < 3 && (1e-3 * (1.0 - 1e-6)..=1.0 + 1e-6).contains(&u),
                    "{u}"
                );
            }
            assert!(c.reward(step(&goal, &goal, &[0.0; 3])) == 0.0);
        }
    }

    #[test]
    fn a_larger_action_weight_top_draws_weights_up_to_it() {
        let (mut above_one, mut top) = (0, 0.0f32);
        for i in 0..500 {
            let mut rng = Rng::new(i, &[0xC057]);
            for &(_, u) in &CostReward::random(&mut rng, &[0.0; 3], 3, 30.0).action_terms {
                above_one += (u > 1.0) as usize;
                top = top.max(u);
            }
        }
        assert!(
            above_one > 50 && top <= 30.0 * (1.0 + 1e-6),
            "{above_one} above 1, top {top}"
        );
    }
}
