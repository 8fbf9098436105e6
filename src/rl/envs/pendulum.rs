//! A vectorised pendulum with exactly gymnasium's `Pendulum-v1` dynamics and reward.
//!
//! State `(θ, θ̇)`, `θ = 0` upright; action `u ∈ [-2, 2]` N·m (clipped); `g = 10`, `m = l = 1`,
//! `dt = 0.05`; `θ̇ ← clip(θ̇ + (3g/(2l) sin θ + 3u/(m l²)) dt, -8, 8)`, `θ ← θ + θ̇ dt`;
//! reward `-(norm(θ)² + 0.1 θ̇² + 0.001 u²)` on the pre-step state, `norm` wrapping to `[-π, π)`;
//! observation `(cos θ, sin θ, θ̇)`; resets draw `θ ~ U(-π, π)`, `θ̇ ~ U(-1, 1)`; episodes are
//! truncated after 200 steps and never terminate. The critic sees the same observation.

use super::super::env::{EnvSpec, Observations, Step, VecEnv};
use crate::error::{Error, Result};
use crate::math::NnReal;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

const G: f64 = 10.0;
const M: f64 = 1.0;
const L: f64 = 1.0;
const DT: f64 = 0.05;
const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f64 = 2.0;
/// Episode length of Pendulum-v1.
pub const PENDULUM_EPISODE_STEPS: usize = 200;

/// `N` independent pendulums.
#[derive(Clone, Debug)]
pub struct Pendulum {
    spec: EnvSpec,
    state: PendulumState,
}

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
struct PendulumState {
    theta: Vec<f64>,
    theta_dot: Vec<f64>,
    steps: Vec<usize>,
    episode_return: Vec<f64>,
    rng: ChaCha8Rng,
}

/// `θ` wrapped to `[-π, π)`.
pub fn angle_normalize(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Pendulum {
    /// `num_envs` pendulums (call [`VecEnv::reset`] before stepping).
    pub fn new(num_envs: usize) -> Self {
        Pendulum {
            spec: EnvSpec {
                num_envs,
                actor_obs: 3,
                critic_obs: 3,
                actions: 1,
                reward_streams: vec!["reward".into()],
                max_episode_steps: PENDULUM_EPISODE_STEPS,
            },
            state: PendulumState {
                theta: vec![0.0; num_envs],
                theta_dot: vec![0.0; num_envs],
                steps: vec![0; num_envs],
                episode_return: vec![0.0; num_envs],
                rng: ChaCha8Rng::seed_from_u64(0),
            },
        }
    }

    fn reset_env(&mut self, i: usize) {
        self.state.theta[i] = self.state.rng.random_range(-PI..PI);
        self.state.theta_dot[i] = self.state.rng.random_range(-1.0..1.0);
        self.state.steps[i] = 0;
        self.state.episode_return[i] = 0.0;
    }

    fn obs_of(&self, i: usize) -> [NnReal; 3] {
        [
            self.state.theta[i].cos() as NnReal,
            self.state.theta[i].sin() as NnReal,
            self.state.theta_dot[i] as NnReal,
        ]
    }

    fn observations(&self) -> Observations {
        let actor: Vec<NnReal> = (0..self.spec.num_envs)
            .flat_map(|i| self.obs_of(i))
            .collect();
        Observations {
            critic: actor.clone(),
            actor,
        }
    }

    /// The current `(θ, θ̇)` of env `i`.
    pub fn state(&self, i: usize) -> (f64, f64) {
        (self.state.theta[i], self.state.theta_dot[i])
    }

    /// Sets the state of env `i` (tests and evaluation).
    pub fn set_state(&mut self, i: usize, theta: f64, theta_dot: f64) {
        self.state.theta[i] = theta;
        self.state.theta_dot[i] = theta_dot;
    }
}

impl VecEnv for Pendulum {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Result<Observations> {
        self.state.rng = ChaCha8Rng::seed_from_u64(seed);
        for i in 0..self.spec.num_envs {
            self.reset_env(i);
        }
        Ok(self.observations())
    }

    fn step(&mut self, actions: &[NnReal]) -> Result<Step> {
        let n = self.spec.num_envs;
        if actions.len() != n {
            return Err(Error::len_mismatch(
                "pendulum actions (N x 1)",
                n,
                actions.len(),
            ));
        }
        if let Some(i) = actions.iter().position(|a| !a.is_finite()) {
            return Err(Error::NonFinite {
                what: format!("pendulum action of env {i}"),
                value: actions[i].to_string(),
            });
        }
        let mut out = Step {
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            ..Default::default()
        };
        let mut ended_returns = Vec::new();
        for (i, &action) in actions.iter().enumerate() {
            let u = (action as f64).clamp(-MAX_TORQUE, MAX_TORQUE);
            let (th, thdot) = (self.state.theta[i], self.state.theta_dot[i]);
            let cost = angle_normalize(th).powi(2) + 0.1 * thdot * thdot + 0.001 * u * u;
            let new_thdot = (thdot + (3.0 * G / (2.0 * L) * th.sin() + 3.0 / (M * L * L) * u) * DT)
                .clamp(-MAX_SPEED, MAX_SPEED);
            self.state.theta[i] = th + new_thdot * DT;
            self.state.theta_dot[i] = new_thdot;
            out.rewards[i] = -cost as NnReal;
            self.state.episode_return[i] -= cost;
            self.state.steps[i] += 1;
            if self.state.steps[i] >= PENDULUM_EPISODE_STEPS {
                out.truncated[i] = true;
                out.final_critic_obs.push((i, self.obs_of(i).to_vec()));
                ended_returns.push(self.state.episode_return[i]);
                self.reset_env(i);
            }
        }
        if !ended_returns.is_empty() {
            out.episode_terms.push((
                "reward".into(),
                (ended_returns.iter().sum::<f64>() / ended_returns.len() as f64) as NnReal,
            ));
        }
        out.obs = self.observations();
        Ok(out)
    }

    fn save_state(&self) -> Result<serde_json::Value> {
        serde_json::to_value(&self.state).map_err(|e| Error::InvalidArgument {
            what: "pendulum state".into(),
            message: e.to_string(),
        })
    }

    fn load_state(&mut self, state: &serde_json::Value) -> Result<()> {
        let s: PendulumState =
            serde_json::from_value(state.clone()).map_err(|e| Error::InvalidArgument {
                what: "pendulum state".into(),
                message: e.to_string(),
            })?;
        if s.theta.len() != self.spec.num_envs {
            return Err(Error::len_mismatch(
                "pendulum state (num_envs)",
                self.spec.num_envs,
                s.theta.len(),
            ));
        }
        self.state = s;
        Ok(())
    }
}
