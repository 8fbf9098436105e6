//! Regularized online adaptation (Fu et al., *Deep Whole-Body Control*, CoRL 2022).
//!
//! A privileged encoder `μ` maps privileged observations (the critic group) to a latent `z`, and a
//! history encoder `φ` maps the last `H` actor observations to `ẑ`; the actor acts on
//! `[o_t, z]` during training and on `[o_t, ẑ]` when deployed. The PPO loss gains
//! `λ_t ‖z - sg(ẑ)‖²`, pulling the privileged latent toward what the history can recover, with
//! `λ_t` ramped linearly from 0 at `reg_start` to `reg_max` at `reg_end`; every
//! `adaptation_every` iterations `φ` alone is trained on `‖sg(z) - ẑ‖²` with its own optimiser.

use crate::error::{Error, Result};
use crate::math::NnReal;
use crate::rl::policy::Mlp;
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

/// ROA settings; defaults from DWBC's configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoaConfig {
    /// Latent size. Default 8.
    pub latent_dim: usize,
    /// Actor observations in the history. Default 10.
    pub history_len: usize,
    /// Privileged encoder hidden widths. Default `[64]`.
    pub privileged_hidden: Vec<usize>,
    /// History encoder hidden widths. Default `[128, 64]`.
    pub history_hidden: Vec<usize>,
    /// Iteration at which the regularisation starts. Default 3000.
    pub reg_start: u64,
    /// Iteration at which it reaches `reg_max`. Default 10000.
    pub reg_end: u64,
    /// Final regularisation coefficient. Default 0.1.
    pub reg_max: f64,
    /// Iterations between history-encoder updates. Default 20.
    pub adaptation_every: u64,
}

impl Default for RoaConfig {
    fn default() -> Self {
        RoaConfig {
            latent_dim: 8,
            history_len: 10,
            privileged_hidden: vec![64],
            history_hidden: vec![128, 64],
            reg_start: 3000,
            reg_end: 10000,
            reg_max: 0.1,
            adaptation_every: 20,
        }
    }
}

impl RoaConfig {
    /// `λ_t`: 0 before `reg_start`, linear up to `reg_max` at `reg_end`, constant after.
    pub fn reg_coef(&self, iteration: u64) -> f64 {
        if iteration <= self.reg_start {
            0.0
        } else if iteration >= self.reg_end {
            self.reg_max
        } else {
            self.reg_max * (iteration - self.reg_start) as f64
                / (self.reg_end - self.reg_start) as f64
        }
    }

    /// Checks sizes and the ramp.
    pub fn validate(&self) -> Result<()> {
        if self.latent_dim == 0
            || self.history_len == 0
            || self.adaptation_every == 0
            || self.reg_end < self.reg_start
            || self.reg_max.is_nan()
            || self.reg_max < 0.0
        {
            return Err(Error::InvalidArgument {
                what: "RoaConfig".into(),
                message: format!(
                    "need latent_dim, history_len, adaptation_every > 0, reg_start <= reg_end, reg_max >= 0: {self:?}"
                ),
            });
        }
        Ok(())
    }
}

/// The two encoders.
#[derive(Clone, Debug)]
pub struct RoaNets {
    /// `μ`: critic observation → latent.
    pub privileged: Mlp,
    /// `φ`: flattened actor-observation history → latent.
    pub history: Mlp,
}

impl RoaNets {
    /// Builds `μ` under `vb/privileged` and `φ` under `vb/history`.
    pub fn new(
        cfg: &RoaConfig,
        critic_obs: usize,
        actor_obs: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        Ok(RoaNets {
            privileged: Mlp::new(
                critic_obs,
                &cfg.privileged_hidden,
                cfg.latent_dim,
                vb.pp("privileged"),
            )?,
            history: Mlp::new(
                cfg.history_len * actor_obs,
                &cfg.history_hidden,
                cfg.latent_dim,
                vb.pp("history"),
            )?,
        })
    }
}

/// The last `len` actor observations of every env, oldest first, zero-filled after a reset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HistoryBuffer {
    len: usize,
    dim: usize,
    data: Vec<NnReal>,
}

impl HistoryBuffer {
    /// Zeros for `n` envs.
    pub fn new(n: usize, len: usize, dim: usize) -> Self {
        HistoryBuffer {
            len,
            dim,
            data: vec![0.0; n * len * dim],
        }
    }

    /// Appends one observation per env `(N, dim)`, dropping the oldest.
    pub fn push(&mut self, obs: &[NnReal]) -> Result<()> {
        let (l, d) = (self.len, self.dim);
        let n = self.data.len() / (l * d).max(1);
        if obs.len() != n * d {
            return Err(Error::len_mismatch(
                "history observation (N x dim)",
                n * d,
                obs.len(),
            ));
        }
        for i in 0..n {
            let row = &mut self.data[i * l * d..(i + 1) * l * d];
            row.copy_within(d.., 0);
            row[(l - 1) * d..].copy_from_slice(&obs[i * d..(i + 1) * d]);
        }
        Ok(())
    }

    /// Forgets env `i`'s history (after its episode ended).
    pub fn clear_env(&mut self, i: usize) {
        let w = self.len * self.dim;
        self.data[i * w..(i + 1) * w].fill(0.0);
    }

    /// The flattened histories `(N, len · dim)`.
    pub fn flat(&self) -> &[NnReal] {
        &self.data
    }

    /// `(len, dim, stored values)`: what a restored buffer must match.
    pub fn shape(&self) -> (usize, usize, usize) {
        (self.len, self.dim, self.data.len())
    }
}
