//! Reinforcement learning for the paper's loop: PPO with stable-baselines3 2.x semantics
//! and defaults ([`ppo`]) over small hand-written MLPs ([`mlp`]), training on anything
//! that implements `oswm_env::Env` (a real environment or a world model).

pub mod mlp;
pub mod ppo;
