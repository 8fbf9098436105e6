//! The actor-critic: an MLP actor with a state-independent Gaussian head and an MLP critic on the
//! privileged observations with one value output per reward stream (ELU, candle-nn layers).

use crate::error::{Error, Result};
use crate::math::NnReal;
use crate::rl::fused::Activation;
use candle_core::{DType, Tensor};
use candle_nn::{Init, Linear, Module, VarBuilder};
use serde::{Deserialize, Serialize};

/// Network sizes and the action-noise bounds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicyConfig {
    /// Actor hidden layer widths. Default `[512, 256, 128]` (legged_gym).
    pub actor_hidden: Vec<usize>,
    /// Critic hidden layer widths. Default `[512, 256, 128]`.
    pub critic_hidden: Vec<usize>,
    /// Initial action standard deviation. Default 1.0 (rsl_rl).
    pub init_std: NnReal,
    /// Initial standard deviation of each action dim, overriding `init_std` when not empty (its
    /// length must be the action count, each value within `[min_std, max_std]`). Default empty.
    /// On the loco-manipulation task the last six dims are the arm's (results/arm_noise
    /// tries a smaller arm std).
    pub init_std_per_action: Vec<NnReal>,
    /// Lower bound of the standard deviation (keeps exploration and the log-probabilities
    /// finite). Default 0.05.
    pub min_std: NnReal,
    /// Upper bound of the standard deviation. Default 5.0.
    pub max_std: NnReal,
    /// The CPU kernels of the dense layers: `"faer"` (default: one fused op per layer on
    /// faer's matmul, a vectorised ELU, the backward's two products side by side) or
    /// `"candle"` (candle's matmul with the bias and ELU fused: the kernels of the runs trained
    /// before 2026-12-16 that record no `kernels`, kept bit for bit). The two differ by float
    /// rounding only. One whole update of `configs/aac_pfg.toml` takes 112 ms on faer against
    /// 274 ms on candle, the reference train step 133 against 192 ms (`cargo bench --bench
    /// ppo`, one run, AMD EPYC with AVX2, 2026-12-21; docs/performance.md). On faer the
    /// minibatch losses are fused ops too ([`crate::rl::fused_loss`]). GPU tensors always use
    /// candle's ops.
    pub kernels: MlpKernels,
    /// An exploration-noise curriculum: a ceiling on the std of some action dims that falls
    /// over training (`[policy.std_ceiling]`). Default off (no dims).
    pub std_ceiling: StdCeiling,
}

/// A ceiling on the action std of some dims that falls linearly with the update count: an
/// exploration-noise curriculum (e.g. the arm noisy while the legs learn to walk, quiet once
/// they have). The std of a listed dim is `min(clamp(exp(log_std), min_std, max_std), c(t))`
/// with
///
/// `c(t) = from` for `t ≤ start_iteration`, `to` for `t ≥ end_iteration`, linear between
/// (`from_per_action[k]` and `to_per_action[k]` in place of `from` and `to` for the `k`-th
/// listed dim when given, over the same window),
///
/// `t` the number of updates done (so the rollout of iteration `t` and its update act and
/// learn under the same `c(t)`; a resumed run continues the schedule exactly). Below the
/// ceiling the std stays learnable; on it, the loss's gradient does not reach that dim's
/// `log_std`. Unlisted dims are untouched.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StdCeiling {
    /// The action dims under the ceiling (indices into the action vector; on the
    /// loco-manipulation task's built-in robot `12..18` are the arm's; a URDF robot's follow its
    /// joint order, `robot.json`). Default empty: off.
    pub actions: Vec<usize>,
    /// The ceiling up to `start_iteration`. Default 1.0.
    pub from: NnReal,
    /// The ceiling up to `start_iteration` of each listed dim, in `actions` order, in place of
    /// `from`. Default empty: `from` for every dim.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub from_per_action: Vec<NnReal>,
    /// The ceiling from `end_iteration` on. Default 0.3.
    pub to: NnReal,
    /// The ceiling from `end_iteration` on of each listed dim, in `actions` order, in place of
    /// `to` (e.g. the legs at 0.5 and the arm at 0.3). Default empty: `to` for every dim.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub to_per_action: Vec<NnReal>,
    /// Where the ceiling starts to fall (updates). Default 0.
    pub start_iteration: u64,
    /// Where it reaches `to`. Default 0 (a step at `start_iteration`).
    pub end_iteration: u64,
}

impl Default for StdCeiling {
    fn default() -> Self {
        StdCeiling {
            actions: Vec::new(),
            from: 1.0,
            from_per_action: Vec::new(),
            to: 0.3,
            to_per_action: Vec::new(),
            start_iteration: 0,
            end_iteration: 0,
        }
    }
}

impl StdCeiling {
    /// The ceiling `c(t)` after `iteration` updates (see [`StdCeiling`]), of the dims that end
    /// at `to`.
    pub fn at(&self, iteration: u64) -> NnReal {
        self.between(self.from, self.to, iteration)
    }

    /// The ceiling after `iteration` updates of the `k`-th listed dim (`actions[k]`).
    pub fn at_listed(&self, k: usize, iteration: u64) -> NnReal {
        let from = self.from_per_action.get(k).copied().unwrap_or(self.from);
        let to = self.to_per_action.get(k).copied().unwrap_or(self.to);
        self.between(from, to, iteration)
    }

    /// Checks that every listed dim is one of an env's `actions` dims.
    pub fn check_actions(&self, actions: usize) -> Result<()> {
        match self.actions.iter().find(|&&j| j >= actions) {
            Some(j) => Err(Error::InvalidArgument {
                what: "policy.std_ceiling.actions".into(),
                message: format!(
                    "action {j} does not exist: the environment has {actions} actions"
                ),
            }),
            None => Ok(()),
        }
    }

    fn between(&self, from: NnReal, to: NnReal, iteration: u64) -> NnReal {
        if iteration <= self.start_iteration {
            return from;
        }
        if iteration >= self.end_iteration {
            return to;
        }
        let p = (iteration - self.start_iteration) as f64
            / (self.end_iteration - self.start_iteration) as f64;
        (from as f64 + (to as f64 - from as f64) * p) as NnReal
    }
}

/// Which CPU kernels an [`Mlp`] runs on (see [`PolicyConfig::kernels`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MlpKernels {
    /// One fused dense op per layer: faer matmul, bias and ELU in one pass (forward and
    /// backward). The default.
    #[default]
    Faer,
    /// candle's matmul, then the fused bias + ELU pass (the kernels of earlier runs).
    Candle,
}

impl Default for PolicyConfig {
    fn default() -> Self {
        PolicyConfig {
            actor_hidden: vec![512, 256, 128],
            critic_hidden: vec![512, 256, 128],
            init_std: 1.0,
            init_std_per_action: Vec::new(),
            min_std: 0.05,
            max_std: 5.0,
            kernels: MlpKernels::default(),
            std_ceiling: StdCeiling::default(),
        }
    }
}

impl PolicyConfig {
    /// Checks the sizes and the bounds `0 < min_std ≤ init_std ≤ max_std`.
    pub fn validate(&self) -> Result<()> {
        if !(self.min_std > 0.0
            && self.min_std <= self.init_std
            && self.init_std <= self.max_std
            && self.max_std.is_finite())
        {
            return Err(Error::InvalidArgument {
                what: "policy std bounds".into(),
                message: format!(
                    "need 0 < min_std <= init_std <= max_std, got {} {} {}",
                    self.min_std, self.init_std, self.max_std
                ),
            });
        }
        if let Some(s) = self
            .init_std_per_action
            .iter()
            .find(|s| !(**s >= self.min_std && **s <= self.max_std))
        {
            return Err(Error::InvalidArgument {
                what: "policy.init_std_per_action".into(),
                message: format!(
                    "{s} is outside [min_std, max_std] = [{}, {}]",
                    self.min_std, self.max_std
                ),
            });
        }
        let c = &self.std_ceiling;
        for (name, v) in [
            ("from_per_action", &c.from_per_action),
            ("to_per_action", &c.to_per_action),
        ] {
            if !v.is_empty() && v.len() != c.actions.len() {
                return Err(Error::InvalidArgument {
                    what: format!("policy.std_ceiling.{name}"),
                    message: format!(
                        "{} values for {} listed actions: give one per entry of actions, in \
                         its order",
                        v.len(),
                        c.actions.len()
                    ),
                });
            }
        }
        if !c.actions.is_empty() {
            if let Some(s) = [c.from, c.to]
                .into_iter()
                .chain(c.from_per_action.iter().copied())
                .chain(c.to_per_action.iter().copied())
                .find(|s| !(*s >= self.min_std && *s <= self.max_std))
            {
                return Err(Error::InvalidArgument {
                    what: "policy.std_ceiling".into(),
                    message: format!(
                        "from/to {s} is outside [min_std, max_std] = [{}, {}]",
                        self.min_std, self.max_std
                    ),
                });
            }
            if c.start_iteration > c.end_iteration {
                return Err(Error::InvalidArgument {
                    what: "policy.std_ceiling".into(),
                    message: format!(
                        "start_iteration = {} is after end_iteration = {}",
                        c.start_iteration, c.end_iteration
                    ),
                });
            }
        }
        if self.actor_hidden.contains(&0) || self.critic_hidden.contains(&0) {
            return Err(Error::InvalidArgument {
                what: "policy hidden sizes".into(),
                message: "layer widths must be > 0".into(),
            });
        }
        Ok(())
    }
}

/// A multilayer perceptron with ELU activations and a linear output.
#[derive(Clone, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
    kernels: MlpKernels,
}

impl Mlp {
    /// `input → hidden… → output`; layers are named `l0`, `l1`, … under `vb`.
    pub fn new(input: usize, hidden: &[usize], output: usize, vb: VarBuilder) -> Result<Self> {
        let mut sizes = vec![input];
        sizes.extend_from_slice(hidden);
        sizes.push(output);
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(i, w)| candle_nn::linear(w[0], w[1], vb.pp(format!("l{i}"))))
            .collect::<candle_core::Result<_>>()?;
        Ok(Mlp {
            layers,
            kernels: MlpKernels::default(),
        })
    }

    /// The same layers on the given CPU kernels.
    pub fn with_kernels(mut self, kernels: MlpKernels) -> Self {
        self.kernels = kernels;
        self
    }
}

impl Module for Mlp {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let mut h = x.clone();
        for (i, l) in self.layers.iter().enumerate() {
            let hidden = i + 1 < self.layers.len();
            let cpu_f32 = h.dtype() == candle_core::DType::F32 && h.device().is_cpu();
            h = match (l.bias(), self.kernels) {
                // One fused op per layer (faer products, bias and ELU in one pass).
                (Some(b), MlpKernels::Faer) if cpu_f32 => {
                    let act = if hidden {
                        Activation::Elu
                    } else {
                        Activation::Identity
                    };
                    crate::rl::fused::linear(&h, l.weight(), b, act)?
                }
                // candle's matmul, then bias and ELU fused (the kernels of earlier releases).
                (Some(b), MlpKernels::Candle) if cpu_f32 && hidden => {
                    crate::rl::fused::bias_elu(&h.matmul(&l.weight().t()?)?, b)?
                }
                _ => {
                    let z = l.forward(&h)?;
                    if hidden { z.elu(1.0)? } else { z }
                }
            };
        }
        Ok(h)
    }
}

/// Actor, critic and the learnable log-std.
#[derive(Clone, Debug)]
pub struct ActorCritic {
    actor: Mlp,
    critic: Mlp,
    log_std: Tensor,
    min_std: f64,
    max_std: f64,
    /// `policy.std_ceiling` (its dims checked against the action count).
    ceiling: StdCeiling,
}

impl ActorCritic {
    /// Builds the networks under `vb` (`actor/…`, `critic/…`, `log_std`).
    pub fn new(
        cfg: &PolicyConfig,
        actor_obs: usize,
        critic_obs: usize,
        actions: usize,
        value_heads: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        Self::with_actor_extra(cfg, actor_obs, 0, critic_obs, actions, value_heads, vb)
    }

    /// As [`ActorCritic::new`], with `extra` more actor inputs (a latent, for ROA).
    pub fn with_actor_extra(
        cfg: &PolicyConfig,
        actor_obs: usize,
        extra: usize,
        critic_obs: usize,
        actions: usize,
        value_heads: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        cfg.validate()?;
        let actor = Mlp::new(
            actor_obs + extra,
            &cfg.actor_hidden,
            actions,
            vb.pp("actor"),
        )?
        .with_kernels(cfg.kernels);
        let critic = Mlp::new(critic_obs, &cfg.critic_hidden, value_heads, vb.pp("critic"))?
            .with_kernels(cfg.kernels);
        let per_action = &cfg.init_std_per_action;
        if !per_action.is_empty() && per_action.len() != actions {
            return Err(Error::InvalidArgument {
                what: "policy.init_std_per_action".into(),
                message: format!(
                    "has {} values, the environment has {actions} actions",
                    per_action.len()
                ),
            });
        }
        cfg.std_ceiling.check_actions(actions)?;
        let log_std =
            vb.get_with_hints(actions, "log_std", Init::Const((cfg.init_std as f64).ln()))?;
        if !per_action.is_empty() {
            // Written into the variable's storage, so the optimiser starts from these values.
            let values: Vec<NnReal> = per_action.iter().map(|s| s.ln()).collect();
            let values = Tensor::from_vec(values, actions, log_std.device())?;
            log_std.slice_set(&values.to_dtype(log_std.dtype())?, 0, 0)?;
        }
        Ok(ActorCritic {
            actor,
            critic,
            log_std,
            min_std: cfg.min_std as f64,
            max_std: cfg.max_std as f64,
            ceiling: cfg.std_ceiling.clone(),
        })
    }

    /// Action means `(B, actions)` for actor observations `(B, actor_obs)`.
    pub fn action_mean(&self, obs: &Tensor) -> Result<Tensor> {
        Ok(self.actor.forward(obs)?)
    }

    /// The standard deviation `(actions,)`, `clamp(exp(log_std), min_std, max_std)`: positive and
    /// finite whatever the optimiser does to `log_std` (unless it is NaN, which the trainer checks).
    pub fn std(&self) -> Result<Tensor> {
        Ok(self.log_std.exp()?.clamp(self.min_std, self.max_std)?)
    }

    /// The standard deviation `(actions,)` the learner uses after `iteration` updates:
    /// [`ActorCritic::std`] with `policy.std_ceiling` applied (the same tensor when it is off).
    pub fn std_at(&self, iteration: u64) -> Result<Tensor> {
        let std = self.std()?;
        if self.ceiling.actions.is_empty() {
            return Ok(std);
        }
        let mut caps = vec![self.max_std; self.log_std.dim(0)?];
        for (k, &j) in self.ceiling.actions.iter().enumerate() {
            caps[j] = self.ceiling.at_listed(k, iteration) as f64;
        }
        let caps = Tensor::new(caps.as_slice(), self.log_std.device())?.to_dtype(std.dtype())?;
        Ok(std.minimum(&caps)?)
    }

    /// Values `(B, heads)` for critic observations `(B, critic_obs)`.
    pub fn values(&self, obs: &Tensor) -> Result<Tensor> {
        Ok(self.critic.forward(obs)?)
    }

    /// The CPU kernels of the networks.
    pub fn kernels(&self) -> MlpKernels {
        self.actor.kernels
    }

    /// The dtype of the parameters.
    pub fn dtype(&self) -> DType {
        self.log_std.dtype()
    }
}
