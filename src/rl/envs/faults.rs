//! A wrapper that injects faults into any [`VecEnv`], for soak tests of the training stack.
//!
//! At every step and for every env, independently, with the configured probabilities:
//! - **NaN action**: one action entry (drawn uniformly) is replaced by NaN before the inner env
//!   sees it; the env must reject the row and report it ([`Step::invalid_actions`]);
//! - **push**: a horizontal force of `push_force` newtons in a uniformly drawn direction acts
//!   on the env's base during the step ([`VecEnv::push_trunk`]); at 1e9 N the simulation
//!   explodes, and the env must reset and report it ([`Step::diverged`]);
//! - **corrupted observation**: one entry of the env's actor or critic row (each half the
//!   time) returned to the learner becomes NaN, +inf or `±corrupt_magnitude` (drawn); the
//!   learner must replace the row and report it ([`crate::rl::Rollout::bad_observations`]).
//!
//! What was injected is tallied in [`FaultCounts`], so a run's reported counts can be checked
//! against it. Draws come from one seeded stream, in env order, so a run is reproducible (the
//! stream and the counts are not part of [`VecEnv::save_state`]: a resumed run draws anew).
//!
//! The inner env must take the faults it is given: pushes need [`VecEnv::push_trunk`] (set
//! `push = 0` otherwise; `Pendulum` has none), NaN actions an env that rejects rows rather than
//! erroring (`LocoManip` does; `Pendulum` errors), and a finite corruption counts as a fault only
//! when `corrupt_magnitude` exceeds the learner's `ppo.observation_limit`. A push strong enough
//! to show in the critic's disturbance item without diverging (over the limit, under the
//! explosion bounds) is reported as a bad observation.

use crate::error::Result;
use crate::math::NnReal;
use crate::rl::{EnvSpec, Observations, Step, VecEnv};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Fault probabilities per env and step, and their sizes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultOptions {
    /// Probability that an env's action row gets a NaN entry (default 1e-3).
    pub nan_action: f64,
    /// Probability of a push on an env's base (default 5e-4).
    pub push: f64,
    /// Push magnitude \[N\] (default 1e9).
    pub push_force: f64,
    /// Probability that an env's returned observation is corrupted (default 1e-3).
    pub corrupt_observation: f64,
    /// Magnitude of a finite corruption (default 1e12).
    pub corrupt_magnitude: f64,
    /// Seed of the fault stream (default 7).
    pub seed: u64,
}

impl Default for FaultOptions {
    fn default() -> Self {
        FaultOptions {
            nan_action: 1e-3,
            push: 5e-4,
            push_force: 1e9,
            corrupt_observation: 1e-3,
            corrupt_magnitude: 1e12,
            seed: 7,
        }
    }
}

/// What a [`FaultInjector`] injected so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FaultCounts {
    /// Steps run.
    pub steps: usize,
    /// Action rows given a NaN entry.
    pub nan_actions: usize,
    /// Pushes applied.
    pub pushes: usize,
    /// Observation rows corrupted (actor or critic).
    pub corrupted_observations: usize,
}

/// `inner` with faults injected; see the module docs.
pub struct FaultInjector<E: VecEnv> {
    inner: E,
    options: FaultOptions,
    rng: ChaCha8Rng,
    counts: FaultCounts,
}

impl<E: VecEnv> FaultInjector<E> {
    /// Wraps `inner`; probabilities must lie in `[0, 1]` and sizes be finite.
    pub fn new(inner: E, options: FaultOptions) -> Result<Self> {
        let mut c = crate::ranges::Checker::new();
        let unit = crate::ranges::Interval::UNIT;
        c.real("nan_action", options.nan_action, unit);
        c.real("push", options.push, unit);
        c.real("corrupt_observation", options.corrupt_observation, unit);
        c.real(
            "push_force",
            options.push_force,
            crate::ranges::Interval::NON_NEGATIVE,
        );
        c.real(
            "corrupt_magnitude",
            options.corrupt_magnitude,
            crate::ranges::Interval::NON_NEGATIVE,
        );
        c.finish("fault options")?;
        Ok(FaultInjector {
            rng: ChaCha8Rng::seed_from_u64(options.seed),
            inner,
            options,
            counts: FaultCounts::default(),
        })
    }

    /// What was injected so far.
    pub fn counts(&self) -> FaultCounts {
        self.counts
    }

    /// The wrapped env.
    pub fn inner(&self) -> &E {
        &self.inner
    }

    fn corrupt(&mut self, obs: &mut Observations) {
        let spec = self.inner.spec();
        let (n, da, dc) = (spec.num_envs, spec.actor_obs, spec.critic_obs);
        for e in 0..n {
            if !self.rng.random_bool(self.options.corrupt_observation) {
                continue;
            }
            let value = match self.rng.random_range(0..4) {
                0 => NnReal::NAN,
                1 => NnReal::INFINITY,
                2 => self.options.corrupt_magnitude as NnReal,
                _ => -self.options.corrupt_magnitude as NnReal,
            };
            let (row, d) = if self.rng.random_bool(0.5) && da > 0 {
                (&mut obs.actor, da)
            } else {
                (&mut obs.critic, dc)
            };
            if d == 0 {
                continue;
            }
            let k = self.rng.random_range(0..d);
            if let Some(x) = row.get_mut(e * d + k) {
                *x = value;
                self.counts.corrupted_observations += 1;
            }
        }
    }
}

impl<E: VecEnv> VecEnv for FaultInjector<E> {
    fn spec(&self) -> &EnvSpec {
        self.inner.spec()
    }

    fn reset(&mut self, seed: u64) -> Result<Observations> {
        self.inner.reset(seed)
    }

    fn mirror_maps(&self) -> Result<crate::rl::MirrorMaps> {
        self.inner.mirror_maps()
    }

    fn step(&mut self, actions: &[NnReal]) -> Result<Step> {
        let (n, na) = (self.inner.spec().num_envs, self.inner.spec().actions);
        let mut actions = actions.to_vec();
        for e in 0..n {
            if na > 0 && self.rng.random_bool(self.options.nan_action) {
                let k = self.rng.random_range(0..na);
                if let Some(a) = actions.get_mut(e * na + k) {
                    *a = NnReal::NAN;
                    self.counts.nan_actions += 1;
                }
            }
            if self.rng.random_bool(self.options.push) {
                let angle = self.rng.random_range(0.0..std::f64::consts::TAU);
                let f = self.options.push_force;
                self.inner
                    .push_trunk(e, [f * angle.cos(), f * angle.sin(), 0.0])?;
                self.counts.pushes += 1;
            }
        }
        let mut step = self.inner.step(&actions)?;
        self.corrupt(&mut step.obs);
        self.counts.steps += 1;
        Ok(step)
    }

    fn save_state(&self) -> Result<serde_json::Value> {
        self.inner.save_state()
    }

    fn load_state(&mut self, state: &serde_json::Value) -> Result<()> {
        self.inner.load_state(state)
    }

    fn set_training_progress(&mut self, iteration: usize) {
        self.inner.set_training_progress(iteration)
    }

    fn push_trunk(&mut self, env: usize, force: [f64; 3]) -> Result<()> {
        self.inner.push_trunk(env, force)
    }
}
