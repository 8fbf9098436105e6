//! The loop around the learner: the rollout buffer and its minibatches ([`storage`]), GAE
//! ([`gae`](crate::rl::gae())), the [`Runner`](crate::rl::Runner) (rollouts, updates, logs, checkpoints, exact
//! resume) and its TensorBoard writer ([`tensorboard`]).

pub(super) mod gae;
pub(super) mod runner;
pub mod storage;
pub mod tensorboard;
