//! A trained policy as deployed: deterministic actions (the Gaussian means) from raw actor
//! observations, through the saved observation normaliser, and for ROA policies through the
//! history encoder on the last `H` observations (the paper's and DWBC's deployment).
//!
//! An observation row with a NaN, an infinity or an entry beyond `ppo.observation_limit` is
//! handled as in training: replaced by the normaliser's mean (which normalises to zero) before
//! the policy sees it, and counted ([`DeployedPolicy::replaced_rows`]), so one bad sensor
//! reading gives the actions of an average observation instead of NaN joint targets.

use crate::error::Result;
use crate::math::NnReal;
use crate::rl::normalizer::replace_bad_rows;
use crate::rl::ppo::Ppo;
use crate::rl::roa::HistoryBuffer;

/// A policy acting on `num_envs` streams of observations.
pub struct DeployedPolicy<'a> {
    ppo: &'a Ppo,
    history: Option<HistoryBuffer>,
    actor_dim: usize,
    replaced_rows: usize,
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
            replaced_rows: 0,
        }
    }

    /// Actions `(N, actions)` for raw actor observations `(N, actor_dim)`; bad rows are
    /// replaced first (see the module docs).
    pub fn act(&mut self, actor_obs: &[NnReal]) -> Result<Vec<NnReal>> {
        let mut obs = actor_obs.to_vec();
        let (norm, _) = self.ppo.normalizers();
        if norm.dim() == self.actor_dim && obs.len() % self.actor_dim.max(1) == 0 {
            let limit = self.ppo.config().observation_limit;
            self.replaced_rows += replace_bad_rows(&mut obs, limit, norm.mean()).len();
        }
        match self.history.as_mut() {
            None => self.ppo.act_deterministic(&obs),
            Some(h) => {
                h.push(&self.ppo.normalize_actor(&obs)?)?;
                self.ppo.act_with_history(&obs, h.flat())
            }
        }
    }

    /// Observation rows replaced so far because they held a NaN, an infinity or an entry
    /// beyond the observation limit.
    pub fn replaced_rows(&self) -> usize {
        self.replaced_rows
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

/// Anything that gives a deployed policy's actions for raw actor observations: the native
/// [`DeployedPolicy`], or an exported file run by an ONNX runtime
/// ([`crate::rl::onnx_runtime::OnnxPolicy`], feature `onnx`).
pub trait ActionSource {
    /// Actions `(N, actions)` for raw actor observations `(N, actor_dim)`.
    fn actions(&mut self, actor_obs: &[NnReal]) -> Result<Vec<NnReal>>;
    /// Forgets what the policy keeps of the listed envs (their ROA history) after their
    /// episodes ended.
    fn reset_envs(&mut self, ids: &[usize]);
}

impl ActionSource for DeployedPolicy<'_> {
    fn actions(&mut self, actor_obs: &[NnReal]) -> Result<Vec<NnReal>> {
        self.act(actor_obs)
    }
    fn reset_envs(&mut self, ids: &[usize]) {
        DeployedPolicy::reset_envs(self, ids)
    }
}
