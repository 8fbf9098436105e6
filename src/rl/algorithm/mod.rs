//! The algorithm: the PPO learner ([`Ppo`](crate::rl::Ppo): acting, the loss terms, the update), its
//! configuration, the losses as pure functions ([`loss`]) and as fused ops ([`fused_loss`]), the
//! DWBC baselines' regularized online adaptation ([`roa`]), the left–right mirror ([`symmetry`])
//! and the learner's checkpointed state.

pub mod fused_loss;
pub(super) mod learner_state;
pub mod loss;
pub(super) mod ppo;
pub(super) mod ppo_config;
pub mod roa;
pub mod symmetry;
