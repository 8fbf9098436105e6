//! The networks and their kernels: the MLP actor-critic with its learnable std
//! ([`ActorCritic`](crate::rl::ActorCritic)), the faer kernels behind its layers ([`fused`]), the deterministic initial
//! weights, AdamW ([`optim`]), the running observation normaliser, and the compute device.

pub(super) mod device;
pub mod fused;
pub(super) mod init;
pub(super) mod normalizer;
pub mod optim;
pub(super) mod policy;
