//! A trained policy as deployed: deterministic actions (the Gaussian means) from raw actor
//! observations, through the saved observation normaliser, and for ROA policies through the
//! history encoder on the last `H` observations (the paper's and DWBC's deployment).

use super::ppo::Ppo;
use super::roa::HistoryBuffer;
use crate::error::Result;
use crate::math::NnReal;

/// A policy acting on `num_envs` streams of observations.
pub struct DeployedPolicy<'a> {
    ppo: &'a Ppo,
    history: Option<HistoryBuffer>,
    actor_dim: usize,
}

impl<'a> DeployedPolicy<'a> {
    /// Wraps a learner for `num_envs` streams of `actor_dim` observations.
    pub fn new(ppo: &'a Ppo, num_envs: usize, actor_dim: usize) -> Self {
        let history = ppo
            .config()
            .roa
            .as_ref()
            .map(|r| HistoryBuffer::new(num_envs, r.history_len, actor_dim));
        DeployedPolicy {
            ppo,
            history,
            actor_dim,
        }
    }

    /// Actions `(N, actions)` for raw actor observations `(N, actor_dim)`.
    pub fn act(&mut self, actor_obs: &[NnReal]) -> Result<Vec<NnReal>> {
        match self.history.as_mut() {
            None => self.ppo.act_deterministic(actor_obs),
            Some(h) => {
                h.push(&self.ppo.normalize_actor(actor_obs)?)?;
                self.ppo.act_with_history(actor_obs, h.flat())
            }
        }
    }

    /// Forgets the history of the listed envs (after their episodes ended).
    pub fn reset_envs(&mut self, ids: &[usize]) {
        if let Some(h) = self.history.as_mut() {
            for &i in ids {
                h.clear_env(i);
            }
        }
    }

    /// The actor observation size.
    pub fn actor_dim(&self) -> usize {
        self.actor_dim
    }
}
