//! The prior's configuration (docs/design.md §5), read from TOML. [`PriorConfig::default`] is the
//! reference's BO-tuned configuration; [`PriorConfig::nn_only`] the paper's Table 2 prior.

use crate::error::TrainError;
use serde::{Deserialize, Serialize};

/// Everything that shapes the synthetic environments.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PriorConfig {
    /// Transitions per dataset.
    pub seq_len: usize,
    /// Steps between episode resets.
    pub episode_length: usize,
    /// State slots of `x` and `y` (11 in the paper).
    pub max_state_dims: usize,
    /// Action slots of `x` (3 in the paper).
    pub max_action_dims: usize,
    /// Smallest state dimension drawn.
    pub state_dims_min: usize,
    /// Largest state dimension drawn.
    pub state_dims_max: usize,
    /// Probability that the reward is the constant 1.
    pub p_constant_reward: f64,
    /// Probability that a reward that is not constant is a control cost (a weighted
    /// squared error or distance of some state dims from a goal, plus squared actions:
    /// `prior::cost`) instead of a random network (not in the paper's prior: 0 keeps it,
    /// and its random streams, exact).
    #[serde(skip_serializing_if = "is_zero")]
    pub p_cost_reward: f64,
    /// The top of a cost's squared-action weights (log-uniform from 0.001; absent: 1,
    /// `prior::cost::ACTION_WEIGHT_MAX`). Larger values let the action terms dominate more
    /// costs, as Reacher-v4's squared action dominates its reward.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cost_action_weight_max: Option<f64>,
    /// Probability that a cost also charges each angular momentum pair's wrapped angle
    /// from a goal angle (`w * wrap(angle - goal)^2`, as Pendulum-v1 charges `theta^2`;
    /// 0: none, and no random numbers drawn).
    #[serde(skip_serializing_if = "is_zero")]
    pub p_cost_angle: f64,
    /// Probability of a discrete action space.
    pub p_discrete: f64,
    /// Numbers of discrete actions to draw from.
    pub discrete_actions: Vec<usize>,
    /// Each discrete index drives the dynamics with a value drawn `U(-v, v)`.
    pub discrete_value_bound: f64,
    /// Continuous action dimensions to draw from.
    pub continuous_action_dims: Vec<usize>,
    /// Continuous box `[-m, m]` with `m ~ U(min, max)`.
    pub action_bound_min: f64,
    /// See `action_bound_min`.
    pub action_bound_max: f64,
    /// Hidden width of the NN-prior and reward networks.
    pub nn_width: usize,
    /// Offset of the initial NN state: `offset = init_offset * (U(0,1) - 0.5)` per environment.
    pub init_offset: f64,
    /// Scale of the initial NN state: `scale_i = init_scale * U(0,1)` per dimension.
    pub init_scale: f64,
    /// Whether momentum pairs exist; false gives the NN-only prior.
    pub use_momentum: bool,
    /// The momentum prior's constants.
    pub momentum: MomentumConfig,
}

/// The momentum (simple physics) part of the prior.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MomentumConfig {
    /// Integration step.
    pub dt: f64,
    /// Probability that a pair feels gravity.
    pub p_gravity: f64,
    /// Gravity `g ~ U(min, max)`.
    pub gravity_min: f64,
    /// See `gravity_min`.
    pub gravity_max: f64,
    /// Angular damping `~ U(min, max)`, applied every step.
    pub damping_min: f64,
    /// See `damping_min`.
    pub damping_max: f64,
    /// Velocities are clamped to `[-v, v]`.
    pub max_velocity: f64,
    /// Probability that an x pair stops dead at its bounds (restitution 0).
    pub p_inelastic_x: f64,
    /// Restitution `~ U(min, max)` otherwise.
    pub restitution_min: f64,
    /// See `restitution_min`.
    pub restitution_max: f64,
    /// Reset velocities `~ U(-v, v)`.
    pub reset_velocity: f64,
    /// Probability that an angle observed as its sine or its cosine is observed as both,
    /// `(cos, sin, velocity)` in three state dims, as Pendulum-v1 and Reacher-v4 observe
    /// their joints (not in the paper's prior: 0 keeps it, and its random streams, exact).
    #[serde(skip_serializing_if = "is_zero")]
    pub p_angle_both: f64,
    /// If set, each pair's integration step is drawn log-uniform in `[dt, dt_max]`
    /// instead of `dt` (not in the paper's prior: an angle then moves up to
    /// `max_velocity * dt_max` a step; Pendulum-v1's moves up to 0.4 rad, the paper
    /// prior's up to 0.07).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dt_max: Option<f64>,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl Default for MomentumConfig {
    fn default() -> Self {
        MomentumConfig {
            dt: 0.01,
            p_gravity: 0.5,
            gravity_min: 5.0,
            gravity_max: 10.0,
            damping_min: 0.9,
            damping_max: 1.0,
            max_velocity: 7.0,
            p_inelastic_x: 0.5,
            restitution_min: 0.3,
            restitution_max: 1.0,
            reset_velocity: 3.0,
            p_angle_both: 0.0,
            dt_max: None,
        }
    }
}

impl Default for PriorConfig {
    fn default() -> Self {
        PriorConfig {
            seq_len: 1001,
            episode_length: 51,
            max_state_dims: 11,
            max_action_dims: 3,
            state_dims_min: 3,
            state_dims_max: 11,
            p_constant_reward: 0.5,
            p_cost_reward: 0.0,
            cost_action_weight_max: None,
            p_cost_angle: 0.0,
            p_discrete: 0.5,
            discrete_actions: vec![2, 3, 4],
            discrete_value_bound: 3.0,
            continuous_action_dims: vec![1, 2, 3],
            action_bound_min: 0.5,
            action_bound_max: 3.0,
            nn_width: 16,
            init_offset: 3.28,
            init_scale: 18.15,
            use_momentum: true,
            momentum: MomentumConfig::default(),
        }
    }
}

impl PriorConfig {
    /// The paper's "NN prior only" ablation (Table 2).
    pub fn nn_only() -> Self {
        PriorConfig {
            use_momentum: false,
            ..Self::default()
        }
    }

    /// Parses TOML; absent keys take the default configuration's values.
    pub fn from_toml(text: &str) -> Result<Self, TrainError> {
        let c: PriorConfig = toml::from_str(text).map_err(|e| TrainError::toml(text, &e))?;
        c.validate()?;
        Ok(c)
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<(), TrainError> {
        let bad = |m: &str| Err(TrainError::Config(m.to_string()));
        if self.seq_len < 2 || self.episode_length == 0 {
            return bad("seq_len must be at least 2 and episode_length positive");
        }
        if self.state_dims_min == 0
            || self.state_dims_min > self.state_dims_max
            || self.state_dims_max > self.max_state_dims
        {
            return bad("need 1 <= state_dims_min <= state_dims_max <= max_state_dims");
        }
        if self.discrete_actions.iter().any(|&n| n < 2)
            || (self.p_discrete > 0.0 && self.discrete_actions.is_empty())
        {
            return bad("discrete_actions must list counts of at least 2");
        }
        if self
            .continuous_action_dims
            .iter()
            .any(|&d| d == 0 || d > self.max_action_dims)
            || (self.p_discrete < 1.0 && self.continuous_action_dims.is_empty())
        {
            return bad("continuous_action_dims must lie in 1..=max_action_dims");
        }
        for p in [
            self.p_constant_reward,
            self.p_cost_reward,
            self.p_cost_angle,
            self.p_discrete,
        ] {
            if !(0.0..=1.0).contains(&p) {
                return bad("probabilities must lie in [0, 1]");
            }
        }
        if self.nn_width == 0 || self.action_bound_min > self.action_bound_max {
            return bad("nn_width must be positive and action_bound_min <= action_bound_max");
        }
        // Sizes bound what one dataset allocates (`seq_len x features` floats, networks of
        // `nn_width`): checked here, before any allocation, with the size named.
        for (key, v, max) in [
            ("seq_len", self.seq_len, 100_000),
            ("episode_length", self.episode_length, 100_000),
            ("max_state_dims", self.max_state_dims, 64),
            ("max_action_dims", self.max_action_dims, 16),
            ("nn_width", self.nn_width, 1024),
        ] {
            if v > max {
                return Err(TrainError::Config(format!(
                    "prior.{key} = {v} exceeds its limit {max}"
                )));
            }
        }
        if let Some(&n) = self.discrete_actions.iter().find(|&&n| n > 1024) {
            return Err(TrainError::Config(format!(
                "prior.discrete_actions holds {n}, more than 1024 actions"
            )));
        }
        if self
            .cost_action_weight_max
            .is_some_and(|w| !(super::cost::ACTION_WEIGHT_MIN..=1e3).contains(&w))
        {
            return bad("prior.cost_action_weight_max must lie in [0.001, 1000]");
        }
        let m = &self.momentum;
        if !(0.0..=1.0).contains(&m.p_angle_both) {
            return bad("prior.momentum.p_angle_both must lie in [0, 1]");
        }
        if !(m.dt > 0.0 && m.dt <= 1.0) {
            return bad("prior.momentum.dt must lie in (0, 1]");
        }
        if m.dt_max.is_some_and(|d| !(d >= m.dt && d <= 1.0)) {
            return bad("prior.momentum.dt_max must lie in [dt, 1]");
        }
        for (key, v) in [
            ("discrete_value_bound", self.discrete_value_bound),
            ("action_bound_min", self.action_bound_min),
            ("action_bound_max", self.action_bound_max),
            ("init_offset", self.init_offset),
            ("init_scale", self.init_scale),
        ] {
            if !v.is_finite() {
                return Err(TrainError::Config(format!(
                    "prior.{key} must be finite, not {v}"
                )));
            }
        }
        Ok(())
    }
}
