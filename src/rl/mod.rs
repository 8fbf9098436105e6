//! Reinforcement learning: the pieces of PPO as pure functions and small stateful types.
//!
//! - [`gae`]: advantages and returns with terminations and time-outs kept apart;
//! - [`loss`]: PPO's clipped surrogate and value losses, Gaussian log-probability, entropy, KL;
//! - [`RunningNormalizer`]: the observation normaliser that travels with the policy.

mod gae;
pub mod loss;
mod normalizer;

pub use self::gae::{GaeInputs, gae};
pub use self::normalizer::RunningNormalizer;
