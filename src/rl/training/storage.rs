//! Rollout storage: the buffer one rollout fills ([`Rollout`], row-major `(T, N, ·)`), the
//! minibatch gather, and the assembly of advantages and returns per reward stream from the
//! stored values, the bootstrap values and the episode ends.

use crate::error::Result;
use crate::math::NnReal;
use crate::rl::env::EnvSpec;
use crate::rl::gae::{GaeInputs, gae};
use serde::Serialize;
use std::collections::BTreeMap;

/// One rollout, row-major `(T, N, ·)`.
#[derive(Clone, Debug, Default)]
pub struct Rollout {
    /// Normalised actor observations `(T·N, actor_obs)`.
    pub actor_obs: Vec<NnReal>,
    /// Normalised critic observations `(T·N, critic_obs)`.
    pub critic_obs: Vec<NnReal>,
    /// Actions `(T·N, actions)`.
    pub actions: Vec<NnReal>,
    /// `log π_old(a|s)` `(T·N)`.
    pub log_probs: Vec<NnReal>,
    /// Action means of the old policy `(T·N, actions)`.
    pub means: Vec<NnReal>,
    /// Action standard deviations of the old policy `(actions)` (state-independent, fixed
    /// during a rollout).
    pub std: Vec<NnReal>,
    /// Old values `(T·N, heads)`.
    pub values: Vec<NnReal>,
    /// Advantages per reward stream `(T·N, heads)`.
    pub advantages: Vec<NnReal>,
    /// `log π_old` of the leg and arm action groups `(T·N, 2)` (advantage mixing only).
    pub group_log_probs: Vec<NnReal>,
    /// Flattened actor-observation histories `(T·N, H·actor_obs)` (ROA only).
    pub history: Vec<NnReal>,
    /// Returns `(T·N, heads)`.
    pub returns: Vec<NnReal>,
    /// Mean episode return per stream of the episodes finished during the rollout.
    pub episode_returns: Vec<NnReal>,
    /// Number of finished episodes.
    pub episodes: usize,
    /// Env steps whose simulation diverged (the env was reset; [`crate::rl::Step::diverged`]).
    pub diverged: usize,
    /// Env steps whose action row the env rejected as non-finite ([`crate::rl::Step::invalid_actions`]).
    pub invalid_actions: usize,
    /// Observation rows (actor, critic or pre-reset critic) replaced for holding a non-finite
    /// or out-of-limit entry ([`crate::rl::PpoConfig::observation_limit`]).
    pub bad_observations: usize,
    /// Mean per-term reward sums of the finished episodes, as the environment reports them.
    pub episode_terms: Vec<(String, f64)>,
    /// The finished episodes each of `episode_terms`' means is over (what data-parallel
    /// training weighs the ranks' means by).
    pub episode_term_counts: Vec<usize>,
    /// Where the rollout's wall time went.
    pub times: CollectTimes,
}

/// Wall-clock seconds of the stages of a rollout ([`crate::rl::collect_rollout`]), summed over its steps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct CollectTimes {
    /// Observation checks, normaliser updates and normalisation (and the ROA history).
    pub normalization: f64,
    /// Policy inference: action means, std and values.
    pub policy: f64,
    /// Action noise and log-probabilities.
    pub sampling: f64,
    /// `env.step` (for the task: simulation, planner, FS, rewards, resets, observations).
    pub env: f64,
    /// Reward checks, episode sums, storage.
    pub bookkeeping: f64,
    /// Bootstrap values and GAE at the end.
    pub gae: f64,
}

impl CollectTimes {
    /// The sum of the stages \[s\].
    pub fn total(&self) -> f64 {
        self.normalization + self.policy + self.sampling + self.env + self.bookkeeping + self.gae
    }
}

/// The critic observation of an env whose episode ended at rollout step `step`, taken before
/// its reset: the state a time-out bootstraps from.
#[derive(Clone, Debug, PartialEq)]
pub struct FinalObservation {
    /// Rollout step `t`.
    pub step: usize,
    /// Env index.
    pub env: usize,
    /// The raw critic observation `(critic_obs,)`.
    pub critic_obs: Vec<NnReal>,
}

/// Rows `idx` of a row-major matrix `src` with `w` columns, in that order: `(idx.len(), w)`.
pub fn gather_rows(src: &[NnReal], w: usize, idx: &[usize]) -> Vec<NnReal> {
    let mut out = Vec::with_capacity(idx.len() * w);
    for &i in idx {
        out.extend_from_slice(&src[i * w..(i + 1) * w]);
    }
    out
}

/// `V(s_{t+1})` for every stored step, `(T·N, k)`: the next step's stored value, the last
/// observation's value (`last_values`, `(N, k)`) after the final step, and where an episode
/// ended the value of its pre-reset observation (`final_values`, `(finals.len(), k)`, in the
/// order of `finals`).
pub fn bootstrap_values(
    values: &[NnReal],
    last_values: &[NnReal],
    finals: &[FinalObservation],
    final_values: &[NnReal],
    n: usize,
    k: usize,
) -> Vec<NnReal> {
    let mut next_values = Vec::with_capacity(values.len());
    next_values.extend_from_slice(&values[n * k..]);
    next_values.extend_from_slice(last_values);
    for (j, f) in finals.iter().enumerate() {
        for s in 0..k {
            next_values[(f.step * n + f.env) * k + s] = final_values[j * k + s];
        }
    }
    next_values
}

/// Advantages and returns `(T·N, k)` by [`gae`] on each of the `k` reward streams apart,
/// from rewards, values and next values `(T·N, k)` and the episode ends `(T·N)`.
#[allow(clippy::too_many_arguments)]
pub fn stream_gae(
    rewards: &[NnReal],
    values: &[NnReal],
    next_values: &[NnReal],
    terminated: &[bool],
    truncated: &[bool],
    n: usize,
    k: usize,
    gamma: NnReal,
    lambda: NnReal,
) -> Result<(Vec<NnReal>, Vec<NnReal>)> {
    let mut advantages = vec![0.0; values.len()];
    let mut returns = vec![0.0; values.len()];
    for s in 0..k {
        let pick = |v: &[NnReal]| v.iter().skip(s).step_by(k).copied().collect::<Vec<_>>();
        let (rw, vl, nv) = (pick(rewards), pick(values), pick(next_values));
        let (adv, ret) = gae(
            GaeInputs {
                rewards: &rw,
                values: &vl,
                next_values: &nv,
                terminated,
                truncated,
            },
            n,
            gamma,
            lambda,
        )?;
        for (i, (a, rt)) in adv.iter().zip(&ret).enumerate() {
            advantages[i * k + s] = *a;
            returns[i * k + s] = *rt;
        }
    }
    Ok((advantages, returns))
}

/// One step's rows between [`crate::rl::Ppo::act`] and [`crate::rl::Ppo::process_step`].
#[derive(Clone, Debug)]
pub struct PendingStep {
    pub(in crate::rl) actor_obs: Vec<NnReal>,
    pub(in crate::rl) critic_obs: Vec<NnReal>,
    pub(in crate::rl) actions: Vec<NnReal>,
    pub(in crate::rl) means: Vec<NnReal>,
    pub(in crate::rl) std: Vec<NnReal>,
    pub(in crate::rl) values: Vec<NnReal>,
}

/// A rollout being collected: the [`Rollout`] rows stored so far and what its end needs (raw
/// or scaled rewards and episode ends per step, the pre-reset critic observations, episode and
/// term sums, the rows rejected in the last observations, the stage timer).
#[derive(Clone, Debug)]
pub struct RolloutBuffer {
    pub(in crate::rl) rollout: Rollout,
    pub(in crate::rl) num_envs: usize,
    pub(in crate::rl) actor_obs: usize,
    pub(in crate::rl) critic_obs: usize,
    pub(in crate::rl) step: usize,
    pub(in crate::rl) rewards: Vec<NnReal>,
    pub(in crate::rl) terminated: Vec<bool>,
    pub(in crate::rl) truncated: Vec<bool>,
    pub(in crate::rl) finals: Vec<FinalObservation>,
    pub(in crate::rl) episode_sum: Vec<f64>,
    pub(in crate::rl) term_sums: BTreeMap<String, (f64, usize)>,
    pub(in crate::rl) bad_actor: Vec<usize>,
    pub(in crate::rl) bad_critic: Vec<usize>,
    pub(in crate::rl) pending: Option<PendingStep>,
    laps: crate::laps::Laps,
    times: CollectTimes,
}

impl RolloutBuffer {
    /// An empty buffer for `steps` steps of the env `spec` with `heads` reward streams, whose
    /// first observations had the rows `bad_actor` / `bad_critic` replaced.
    pub(in crate::rl) fn new(
        spec: &EnvSpec,
        steps: usize,
        heads: usize,
        bad_actor: Vec<usize>,
        bad_critic: Vec<usize>,
    ) -> Self {
        let n = spec.num_envs;
        let rollout = Rollout {
            bad_observations: bad_actor.len() + bad_critic.len(),
            ..Default::default()
        };
        RolloutBuffer {
            rollout,
            num_envs: n,
            actor_obs: spec.actor_obs,
            critic_obs: spec.critic_obs,
            step: 0,
            rewards: Vec::with_capacity(steps * n * heads),
            terminated: Vec::with_capacity(steps * n),
            truncated: Vec::with_capacity(steps * n),
            finals: Vec::new(),
            episode_sum: vec![0.0; heads],
            term_sums: BTreeMap::new(),
            bad_actor,
            bad_critic,
            pending: None,
            laps: crate::laps::Laps::start(),
            times: CollectTimes::default(),
        }
    }

    /// Adds the time since the last lap to the stage `stage` picks.
    pub fn lap(&mut self, stage: impl FnOnce(&mut CollectTimes) -> &mut f64) {
        self.laps.add_to(stage(&mut self.times));
    }

    /// Steps stored so far.
    pub fn steps(&self) -> usize {
        self.step
    }

    /// The finished rollout: stage times, the per-term episode means and the mean episode
    /// return per stream (NaN where no episode ended) filled in.
    pub(in crate::rl) fn into_rollout(self) -> Rollout {
        let mut r = self.rollout;
        r.times = self.times;
        r.episode_term_counts = self.term_sums.values().map(|(_, c)| *c).collect();
        r.episode_terms = self
            .term_sums
            .into_iter()
            .map(|(name, (sum, c))| (name, sum / c.max(1) as f64))
            .collect();
        r.episode_returns = self
            .episode_sum
            .iter()
            .map(|s| {
                if r.episodes > 0 {
                    (*s / r.episodes as f64) as NnReal
                } else {
                    NnReal::NAN
                }
            })
            .collect();
        r
    }
}
