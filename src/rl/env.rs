//! The batched environment interface PPO trains against.
//!
//! Observations come in named groups: the actor's (what the deployed policy sees) and the
//! critic's (privileged; the asymmetric actor-critic of the paper). Rewards come in one or more
//! named streams, one value head each (advantage mixing needs two). Terminations and truncations
//! (time-outs) are reported apart, and every env that ended is reset inside `step`; its last
//! critic observation before the reset is returned so time-outs can be bootstrapped with
//! `V(s_{t+1})`.

use crate::error::Result;
use crate::math::NnReal;

/// Sizes and names of an environment.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvSpec {
    /// Number of parallel envs `N`.
    pub num_envs: usize,
    /// Actor observation size.
    pub actor_obs: usize,
    /// Critic (privileged) observation size.
    pub critic_obs: usize,
    /// Action size.
    pub actions: usize,
    /// Names of the reward streams (at least one).
    pub reward_streams: Vec<String>,
    /// Episode time limit in steps (0: none).
    pub max_episode_steps: usize,
}

/// Observations of all envs, row-major: actor `(N, actor_obs)`, critic `(N, critic_obs)`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Observations {
    /// The actor group.
    pub actor: Vec<NnReal>,
    /// The critic group.
    pub critic: Vec<NnReal>,
}

/// The result of one batched step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Step {
    /// Observations after the step (after auto-reset for envs that ended).
    pub obs: Observations,
    /// Rewards `(N, streams)`.
    pub rewards: Vec<NnReal>,
    /// Per env: the episode ended in a terminal state.
    pub terminated: Vec<bool>,
    /// Per env: the episode ended by the time limit.
    pub truncated: Vec<bool>,
    /// For every env that ended: `(env, critic observation before the reset)`.
    pub final_critic_obs: Vec<(usize, Vec<NnReal>)>,
    /// Per-term reward sums of the episodes that ended this step: `(name, mean over them)`.
    pub episode_terms: Vec<(String, NnReal)>,
    /// Envs whose simulation diverged this step (non-finite or exploding state) and were reset,
    /// with the reason: `(env, reason)`. They are also `terminated`. The runner counts them in
    /// `log.csv` (`diverged`); library code reports them here instead of printing.
    pub diverged: Vec<(usize, String)>,
    /// Envs whose action row held a NaN or infinite entry and was not applied (the env's
    /// fallback, e.g. the nominal pose, was), with the entry: `(env, "action k = NaN")`. Not
    /// terminations; the runner counts them in `log.csv` (`invalid_actions`).
    pub invalid_actions: Vec<(usize, String)>,
}

/// A batch of environments stepped together.
pub trait VecEnv {
    /// Sizes and names.
    fn spec(&self) -> &EnvSpec;
    /// Resets every env from `seed` and returns the first observations.
    fn reset(&mut self, seed: u64) -> Result<Observations>;
    /// Applies actions `(N, actions)` and advances one control step.
    fn step(&mut self, actions: &[NnReal]) -> Result<Step>;
    /// The complete simulator state (for checkpoints that resume exactly). Default: unsupported.
    fn save_state(&self) -> Result<serde_json::Value> {
        Err(crate::Error::InvalidArgument {
            what: "environment checkpoint".into(),
            message: "this environment cannot save its state".into(),
        })
    }
    /// Told by the runner before each iteration's rollout how many iterations are done, so an
    /// env can run a curriculum that a resumed run restores exactly. Default: ignored.
    fn set_training_progress(&mut self, _iteration: usize) {}
    /// Adds `force` \[N, world frame\] on env `env`'s base during its next step (scripted pushes,
    /// fault injection). Default: unsupported, an error.
    fn push_trunk(&mut self, env: usize, force: [f64; 3]) -> Result<()> {
        let _ = (env, force);
        Err(crate::Error::InvalidArgument {
            what: "external force".into(),
            message: "this environment takes no external forces".into(),
        })
    }
    /// The left–right mirror of the actor observation, the critic observation and the action
    /// (for `[ppo.symmetry]`). Default: none, an error.
    fn mirror_maps(&self) -> Result<crate::rl::MirrorMaps> {
        Err(crate::Error::InvalidArgument {
            what: "ppo.symmetry".into(),
            message: "this environment has no mirror maps".into(),
        })
    }
    /// Restores [`VecEnv::save_state`]'s output.
    fn load_state(&mut self, _state: &serde_json::Value) -> Result<()> {
        Err(crate::Error::InvalidArgument {
            what: "environment checkpoint".into(),
            message: "this environment cannot restore a state".into(),
        })
    }
}
