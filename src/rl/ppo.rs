//! Proximal policy optimisation (Schulman et al. 2017) with the details rsl_rl users rely on:
//! GAE with proper time-out bootstrapping, clipped surrogate and value losses, advantage
//! normalisation, entropy bonus, global-norm gradient clipping, AdamW, a fixed or KL-adaptive
//! learning rate, epochs × minibatches, running observation normalisers, and NaN guards.

use super::device::ComputeDevice;
use super::env::{EnvSpec, Observations, Step};
use super::loss;
use super::normalizer::{RunningNormalizer, replace_bad_rows, rows_except};
use super::optim::Adam;
use super::policy::{ActorCritic, PolicyConfig};
use super::roa::{HistoryBuffer, RoaConfig, RoaNets};
use super::storage::{
    FinalObservation, PendingStep, Rollout, RolloutBuffer, bootstrap_values, gather_rows,
    stream_gae,
};
use crate::error::{Error, Result};
use crate::math::NnReal;
use candle_core::{DType, Device, Tensor};
use candle_nn::{Module, VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Salt of the action-sampling RNG's seed (`seed ^ salt`), apart from the env's streams.
const SAMPLING_SEED_SALT: u64 = 0x5eed;

/// How the learning rate evolves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LrSchedule {
    /// Constant learning rate.
    Fixed,
    /// rsl_rl's rule after every minibatch: `lr /= factor` if `KL > 2·target`, `lr *= factor` if
    /// `KL < target/2`, clamped to `[min, max]`.
    Adaptive {
        /// KL target. rsl_rl: 0.01.
        kl_target: f64,
        /// Multiplicative factor. rsl_rl: 1.5.
        factor: f64,
        /// Lower bound. rsl_rl: 1e-5.
        min: f64,
        /// Upper bound. rsl_rl: 1e-2.
        max: f64,
    },
}

impl LrSchedule {
    /// The learning rate after a minibatch step that measured `kl` = KL(old ‖ new):
    /// `Fixed` keeps `lr`; `Adaptive` gives `max(lr / factor, min)` if `kl > 2·target`,
    /// `min(lr · factor, max)` if `0 < kl < target / 2`, else `lr` (rsl_rl's rule; a KL of
    /// exactly 0, e.g. a step that changed nothing, does not raise the rate).
    pub fn next(&self, lr: f64, kl: f64) -> f64 {
        match *self {
            LrSchedule::Fixed => lr,
            LrSchedule::Adaptive {
                kl_target,
                factor,
                min,
                max,
            } => {
                if kl > 2.0 * kl_target {
                    (lr / factor).max(min)
                } else if kl < 0.5 * kl_target && kl > 0.0 {
                    (lr * factor).min(max)
                } else {
                    lr
                }
            }
        }
    }
}

/// Advantage mixing across two reward streams (Fu et al., *Deep Whole-Body Control*, CoRL 2022):
/// the actions split into a leg group (the first `leg_actions` dims) and an arm group, each with
/// its own log-probability, and `A_leg' = A_leg + β A_arm`, `A_arm' = A_arm + β A_leg` with
/// `β = min(1, iteration / ramp_iterations)`; the surrogate is the sum of the two groups'.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdvantageMixing {
    /// Number of leading action dims that belong to the legs. Default 12.
    pub leg_actions: usize,
    /// Reward stream of the legs. Default 0.
    pub leg_stream: usize,
    /// Reward stream of the arm. Default 1.
    pub arm_stream: usize,
    /// Iterations over which β ramps from 0 to 1. Default 3000 (DWBC).
    pub ramp_iterations: usize,
}

impl Default for AdvantageMixing {
    fn default() -> Self {
        AdvantageMixing {
            leg_actions: 12,
            leg_stream: 0,
            arm_stream: 1,
            ramp_iterations: 3000,
        }
    }
}

impl AdvantageMixing {
    /// `β` at `iteration`.
    pub fn beta(&self, iteration: u64) -> f64 {
        if self.ramp_iterations == 0 {
            1.0
        } else {
            (iteration as f64 / self.ramp_iterations as f64).min(1.0)
        }
    }
}

/// PPO hyperparameters; defaults as rsl_rl / legged_gym.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Discount γ. Default 0.99.
    pub gamma: f64,
    /// GAE λ. Default 0.95.
    pub lambda: f64,
    /// Surrogate clip ε. Default 0.2.
    pub clip: f64,
    /// Value clip (same as ε in rsl_rl). Default 0.2.
    pub value_clip: f64,
    /// Value-loss coefficient. Default 1.0.
    pub value_coef: f64,
    /// Entropy coefficient. Default 0.01.
    pub entropy_coef: f64,
    /// Entropy coefficient of each action dim, overriding `entropy_coef` when not empty (its
    /// length must be the action count): the bonus is `Σ_j c_j (½ + ½ log 2π + log σ_j)`, so
    /// one group of actions can keep exploring while another's noise is left to fall (on the
    /// loco-manipulation task the last six dims are the arm's; the reaching experiments give
    /// the legs 0.01 and the arm 0). `log.csv`'s `entropy` stays the plain entropy. Default
    /// empty.
    pub entropy_coef_per_action: Vec<f64>,
    /// Initial learning rate. Default 1e-3.
    pub learning_rate: f64,
    /// Learning-rate schedule. Default adaptive (0.01, ×/÷1.5, [1e-5, 1e-2]).
    pub schedule: LrSchedule,
    /// Passes over each rollout. Default 5.
    pub epochs: usize,
    /// Minibatches per pass. Default 4.
    pub minibatches: usize,
    /// Steps per env per rollout. Default 24.
    pub steps_per_env: usize,
    /// Global gradient-norm clip. Default 1.0.
    pub max_grad_norm: f64,
    /// AdamW weight decay. Default 0 (plain Adam).
    pub weight_decay: f64,
    /// Normalise observations with running statistics. Default true.
    pub normalize_observations: bool,
    /// Scale each reward stream by the running standard deviation of its discounted return,
    /// as SB3's `VecNormalize(norm_reward=True)`: per env `R ← γR + r` (reset where an episode
    /// ends), the statistics updated with every step's `R`, and the stored reward
    /// `clip(r / √(Var[R] + 1e-8), ±10)` (no mean subtracted, so the sign of a reward is kept).
    /// The advantages and value targets see the scaled rewards; `log.csv`'s episode returns
    /// and `terms.csv` stay raw. Default false.
    pub reward_scaling: bool,
    /// An observation row with a NaN, an infinity or an entry beyond this magnitude is
    /// replaced by the normaliser's mean before it is used or counted in the statistics, and
    /// reported (`bad_observations` in `log.csv`). Default 1e6.
    pub observation_limit: f64,
    /// Advantage mixing between a leg and an arm reward stream. Default off (advantages of all
    /// streams are summed).
    pub advantage_mixing: Option<AdvantageMixing>,
    /// Regularized online adaptation (privileged and history encoders). Default off.
    pub roa: Option<RoaConfig>,
    /// Where the networks and the update run. Default the CPU.
    pub device: ComputeDevice,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            gamma: 0.99,
            lambda: 0.95,
            clip: 0.2,
            value_clip: 0.2,
            value_coef: 1.0,
            entropy_coef: 0.01,
            entropy_coef_per_action: Vec::new(),
            learning_rate: 1e-3,
            schedule: LrSchedule::Adaptive {
                kl_target: 0.01,
                factor: 1.5,
                min: 1e-5,
                max: 1e-2,
            },
            epochs: 5,
            minibatches: 4,
            steps_per_env: 24,
            max_grad_norm: 1.0,
            weight_decay: 0.0,
            normalize_observations: true,
            reward_scaling: false,
            observation_limit: 1e6,
            advantage_mixing: None,
            roa: None,
            device: ComputeDevice::Cpu,
        }
    }
}

/// Statistics of one update.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct UpdateStats {
    /// Mean surrogate loss.
    pub surrogate: f64,
    /// Mean value loss.
    pub value: f64,
    /// Mean entropy.
    pub entropy: f64,
    /// Mean KL between old and new policy.
    pub kl: f64,
    /// Mean clip fraction.
    pub clip_fraction: f64,
    /// Mean learning rate of the update's gradient steps (the adaptive schedule changes it
    /// after every minibatch; the last value is [`Ppo::learning_rate`]).
    pub learning_rate: f64,
    /// Mean action std after the update.
    pub std: f64,
    /// Minibatch steps skipped because the loss or a gradient was not finite.
    pub skipped_non_finite: usize,
    /// Mean ROA regularisation term `λ_t ‖z - sg(ẑ)‖²` (0 without ROA).
    pub roa_regularization: f64,
    /// Mean history-encoder loss `‖sg(z) - ẑ‖²` of this iteration's adaptation pass (0 when none ran).
    pub adaptation_loss: f64,
    /// Mean global gradient norm before clipping, over the steps taken.
    pub grad_norm: f64,
}

/// The learner's state besides its tensors (parameters and Adam moments, in the safetensors
/// file): what `checkpoint.json` stores under `learner`. Field names are the JSON keys, in
/// the order the earlier hand-written JSON had (alphabetical).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LearnerState {
    /// The actor observations' running normaliser.
    pub actor_normalizer: RunningNormalizer,
    /// Adam's step count.
    pub adam_step: u64,
    /// The critic observations' running normaliser.
    pub critic_normalizer: RunningNormalizer,
    /// The discounted return of every env and stream `(N, heads)` (`reward_scaling`; absent in
    /// checkpoints written before it existed).
    #[serde(default)]
    pub discounted_return: Option<Vec<f64>>,
    /// Running episode return of every env and stream `(N, heads)`.
    pub episode_acc: Vec<f64>,
    /// Updates done.
    pub iterations: u64,
    /// The current learning rate.
    pub learning_rate: f64,
    /// Statistics of the discounted returns per stream (absent in older checkpoints).
    #[serde(default)]
    pub return_normalizer: Option<RunningNormalizer>,
    /// The action-sampling RNG.
    pub rng: ChaCha8Rng,
    /// The history encoder's Adam step count (ROA; `null` otherwise).
    pub roa_adam_step: Option<u64>,
    /// The observation histories (ROA; `null` otherwise).
    pub roa_history: Option<HistoryBuffer>,
}

/// The PPO learner: policy, optimiser, normalisers and the sampling RNG.
pub struct Ppo {
    cfg: PpoConfig,
    /// The candle device of `cfg.device`.
    dev: Device,
    policy: ActorCritic,
    varmap: VarMap,
    opt: Adam,
    lr: f64,
    actor_norm: RunningNormalizer,
    critic_norm: RunningNormalizer,
    rng: ChaCha8Rng,
    actions: usize,
    heads: usize,
    /// The parameters the PPO loss trains, in name order (fixed summation order for the norm).
    vars: Vec<candle_core::Var>,
    /// Their names.
    names: Vec<String>,
    /// ROA encoders, the history encoder's own optimiser and variables, and the histories.
    roa: Option<RoaState>,
    /// Updates done (drives the advantage-mixing ramp).
    iterations: u64,
    /// Running episode return of every env and stream `(N, heads)`, carried across rollouts.
    episode_acc: Vec<f64>,
    /// Statistics of the discounted returns per stream (`PpoConfig::reward_scaling`).
    return_norm: RunningNormalizer,
    /// The discounted return `R` of every env and stream `(N, heads)` (`reward_scaling`).
    discounted_return: Vec<f64>,
}

struct RoaState {
    cfg: RoaConfig,
    nets: RoaNets,
    opt: Adam,
    vars: Vec<candle_core::Var>,
    names: Vec<String>,
    history: HistoryBuffer,
}

/// Re-draws every linear layer's weight and bias from `U(-1/√fan_in, 1/√fan_in)` (candle's
/// default distribution) with a ChaCha generator seeded by `seed`, visiting parameters in name
/// order: candle's CPU generator cannot be seeded, and this makes initial weights reproducible.
/// Returns the variables in that order.
pub fn deterministic_init(varmap: &VarMap, seed: u64) -> Result<Vec<(String, candle_core::Var)>> {
    let data = varmap.data().lock().map_err(|_| Error::InvalidArgument {
        what: "policy parameters".into(),
        message: "parameter store is poisoned".into(),
    })?;
    let mut named: Vec<(String, candle_core::Var)> =
        data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    named.sort_by(|a, b| a.0.cmp(&b.0));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let fan_in_of = |name: &str| -> Option<usize> {
        let w = format!("{}.weight", name.rsplit_once('.')?.0);
        named
            .iter()
            .find(|(k, _)| *k == w)
            .map(|(_, v)| v.as_tensor().dims()[1])
    };
    for (name, var) in &named {
        if !(name.ends_with(".weight") || name.ends_with(".bias")) {
            continue;
        }
        let Some(fan_in) = fan_in_of(name) else {
            continue;
        };
        let bound = 1.0 / (fan_in as f64).sqrt();
        let n = var.as_tensor().elem_count();
        let values: Vec<NnReal> = (0..n)
            .map(|_| rng.random_range(-bound..bound) as NnReal)
            .collect();
        var.set(
            &Tensor::from_vec(values, var.as_tensor().shape(), var.as_tensor().device())?
                .to_dtype(var.as_tensor().dtype())?,
        )?;
    }
    Ok(named)
}

/// `v` as a `(len / cols, cols)` tensor on `dev`.
fn tensor2(v: &[NnReal], cols: usize, dev: &Device) -> Result<Tensor> {
    Ok(Tensor::from_slice(v, (v.len() / cols.max(1), cols), dev)?)
}

/// A standard normal draw (Box–Muller) from a seeded generator, so sampling is reproducible.
fn normal(rng: &mut ChaCha8Rng) -> NnReal {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random();
    ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as NnReal
}

impl Ppo {
    /// A learner for an environment with the given sizes; `seed` fixes the initial weights'
    /// draws through candle's CPU generator and every action sample.
    pub fn new(
        cfg: PpoConfig,
        policy: &PolicyConfig,
        spec: &super::env::EnvSpec,
        seed: u64,
    ) -> Result<Self> {
        if cfg.epochs == 0 || cfg.minibatches == 0 || cfg.steps_per_env == 0 {
            return Err(Error::InvalidArgument {
                what: "PpoConfig".into(),
                message: "epochs, minibatches and steps_per_env must be > 0".into(),
            });
        }
        if let Some(m) = &cfg.advantage_mixing {
            let k = spec.reward_streams.len();
            if m.leg_actions == 0
                || m.leg_actions >= spec.actions
                || m.leg_stream >= k
                || m.arm_stream >= k
                || m.leg_stream == m.arm_stream
            {
                return Err(Error::InvalidArgument {
                    what: "PpoConfig.advantage_mixing".into(),
                    message: format!(
                        "needs 0 < leg_actions < {} actions and two distinct streams of {k} ({:?})",
                        spec.actions, spec.reward_streams
                    ),
                });
            }
        }
        let per_action = &cfg.entropy_coef_per_action;
        if !per_action.is_empty() && per_action.len() != spec.actions {
            return Err(Error::InvalidArgument {
                what: "ppo.entropy_coef_per_action".into(),
                message: format!(
                    "has {} entries, the env has {} actions",
                    per_action.len(),
                    spec.actions
                ),
            });
        }
        let dev = cfg.device.device()?;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
        let heads = spec.reward_streams.len().max(1);
        let latent = cfg.roa.as_ref().map(|r| r.latent_dim).unwrap_or(0);
        let net = ActorCritic::with_actor_extra(
            policy,
            spec.actor_obs,
            latent,
            spec.critic_obs,
            spec.actions,
            heads,
            vb.clone(),
        )?;
        let roa_nets = match &cfg.roa {
            Some(r) => {
                r.validate()?;
                Some(RoaNets::new(
                    r,
                    spec.critic_obs,
                    spec.actor_obs,
                    vb.pp("roa"),
                )?)
            }
            None => None,
        };
        let (hist, main): (Vec<_>, Vec<_>) = deterministic_init(&varmap, seed)?
            .into_iter()
            .partition(|(name, _)| name.starts_with("roa.history."));
        let (names, vars): (Vec<String>, Vec<candle_core::Var>) = main.into_iter().unzip();
        let opt = Adam::new(vars.clone(), cfg.learning_rate, cfg.weight_decay)?;
        let roa = match (cfg.roa.clone(), roa_nets) {
            (Some(rc), Some(nets)) => {
                let (hnames, hvars): (Vec<String>, Vec<candle_core::Var>) =
                    hist.into_iter().unzip();
                Some(RoaState {
                    opt: Adam::new(hvars.clone(), cfg.learning_rate, 0.0)?,
                    history: HistoryBuffer::new(spec.num_envs, rc.history_len, spec.actor_obs),
                    cfg: rc,
                    nets,
                    vars: hvars,
                    names: hnames,
                })
            }
            _ => None,
        };
        Ok(Ppo {
            lr: cfg.learning_rate,
            cfg,
            dev,
            policy: net,
            varmap,
            opt,
            actor_norm: RunningNormalizer::new(spec.actor_obs),
            critic_norm: RunningNormalizer::new(spec.critic_obs),
            rng: ChaCha8Rng::seed_from_u64(seed ^ SAMPLING_SEED_SALT),
            actions: spec.actions,
            heads,
            vars,
            names,
            roa,
            iterations: 0,
            episode_acc: vec![0.0; spec.num_envs * heads],
            return_norm: RunningNormalizer::new(heads),
            discounted_return: vec![0.0; spec.num_envs * heads],
        })
    }

    /// The actor-critic.
    pub fn policy(&self) -> &ActorCritic {
        &self.policy
    }

    /// The parameters (for checkpoints).
    pub fn varmap(&self) -> &VarMap {
        &self.varmap
    }

    /// Current learning rate.
    pub fn learning_rate(&self) -> f64 {
        self.lr
    }

    /// The configuration.
    pub fn config(&self) -> &PpoConfig {
        &self.cfg
    }

    /// The observation normalisers `(actor, critic)`, exported with the policy.
    pub fn normalizers(&self) -> (&RunningNormalizer, &RunningNormalizer) {
        (&self.actor_norm, &self.critic_norm)
    }

    /// Writes parameters and Adam moments to `tensors` (safetensors, atomically) and returns the
    /// rest of the learner state (learning rate, Adam step, RNG, normalisers) as JSON.
    pub fn save_state(&self, tensors: &std::path::Path) -> Result<serde_json::Value> {
        let mut map = std::collections::HashMap::new();
        let mut groups = vec![(&self.names, &self.vars, &self.opt)];
        if let Some(r) = &self.roa {
            groups.push((&r.names, &r.vars, &r.opt));
        }
        for (names, vars, opt) in groups {
            let (m, v) = opt.moments();
            for (i, (name, var)) in names.iter().zip(vars).enumerate() {
                map.insert(format!("param.{name}"), var.as_tensor().clone());
                map.insert(format!("adam_m.{name}"), m[i].clone());
                map.insert(format!("adam_v.{name}"), v[i].clone());
            }
        }
        let tmp = tensors.with_extension("safetensors.tmp");
        candle_core::safetensors::save(&map, &tmp)?;
        std::fs::rename(&tmp, tensors).map_err(|source| Error::Io {
            path: tensors.into(),
            source,
        })?;
        serde_json::to_value(self.learner_state()).map_err(|e| Error::InvalidArgument {
            what: "learner state".into(),
            message: e.to_string(),
        })
    }

    /// The learner's state besides its tensors, as a checkpoint stores it.
    pub fn learner_state(&self) -> LearnerState {
        LearnerState {
            actor_normalizer: self.actor_norm.clone(),
            adam_step: self.opt.step,
            critic_normalizer: self.critic_norm.clone(),
            discounted_return: Some(self.discounted_return.clone()),
            episode_acc: self.episode_acc.clone(),
            iterations: self.iterations,
            learning_rate: self.lr,
            return_normalizer: Some(self.return_norm.clone()),
            rng: self.rng.clone(),
            roa_adam_step: self.roa.as_ref().map(|r| r.opt.step),
            roa_history: self.roa.as_ref().map(|r| r.history.clone()),
        }
    }

    /// Restores what [`Ppo::save_state`] wrote. The learner must have been built with the same
    /// configuration (the tensors are checked by name and shape).
    ///
    /// For a resume: the per-env state (running episode returns, ROA histories) must match
    /// this learner's number of envs, else the error names the field.
    pub fn load_state(
        &mut self,
        tensors: &std::path::Path,
        state: &serde_json::Value,
    ) -> Result<()> {
        self.load(tensors, state, true)
    }

    /// As [`Ppo::load_state`] for a learner built for another number of envs (evaluation,
    /// deployment): parameters, Adam moments, normalisers, learning rate and RNG are restored;
    /// the per-env state (running episode returns, ROA histories) starts empty.
    pub fn load_learner(
        &mut self,
        tensors: &std::path::Path,
        state: &serde_json::Value,
    ) -> Result<()> {
        self.load(tensors, state, false)
    }

    fn load(
        &mut self,
        tensors: &std::path::Path,
        state: &serde_json::Value,
        per_env: bool,
    ) -> Result<()> {
        if !tensors.is_file() {
            return Err(Error::Io {
                path: tensors.into(),
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    "checkpoint tensors not found",
                ),
            });
        }
        let map = candle_core::safetensors::load(tensors, &self.dev)?;
        let get = |key: String| {
            map.get(&key)
                .cloned()
                .ok_or_else(|| Error::InvalidArgument {
                    what: format!("checkpoint {}", tensors.display()),
                    message: format!("missing tensor '{key}'"),
                })
        };
        let restore = |names: &[String], vars: &[candle_core::Var], opt: &mut Adam| -> Result<()> {
            let mut m = Vec::new();
            let mut v = Vec::new();
            for (name, var) in names.iter().zip(vars) {
                let p = get(format!("param.{name}"))?;
                if p.dims() != var.as_tensor().dims() {
                    return Err(Error::Shape {
                        what: format!("checkpoint parameter '{name}'"),
                        expected: format!("{:?}", var.as_tensor().dims()),
                        got: format!("{:?}", p.dims()),
                    });
                }
                var.set(&p)?;
                m.push(get(format!("adam_m.{name}"))?);
                v.push(get(format!("adam_v.{name}"))?);
            }
            opt.set_moments(m, v)
        };
        // Decoded and size-checked before anything below is replaced.
        let LearnerState {
            actor_normalizer: actor_norm,
            adam_step,
            critic_normalizer: critic_norm,
            discounted_return,
            episode_acc,
            iterations,
            learning_rate: lr,
            return_normalizer: return_norm,
            rng,
            roa_adam_step,
            roa_history,
        } = self.decode_state(state)?;
        let size = |k: &str, got: usize, want: usize, means: &str| -> Result<()> {
            if got == want {
                Ok(())
            } else {
                Err(Error::InvalidArgument {
                    what: format!("checkpoint state field '{k}'"),
                    message: format!(
                        "has {got} values where this learner has {want} ({means}): the \
                         checkpoint was written for another configuration"
                    ),
                })
            }
        };
        if per_env {
            size(
                "episode_acc",
                episode_acc.len(),
                self.episode_acc.len(),
                "num_envs × reward streams",
            )?;
        }
        actor_norm.check("checkpoint state field 'actor_normalizer'")?;
        critic_norm.check("checkpoint state field 'critic_normalizer'")?;
        size(
            "actor_normalizer",
            actor_norm.dim(),
            self.actor_norm.dim(),
            "actor observation size",
        )?;
        size(
            "critic_normalizer",
            critic_norm.dim(),
            self.critic_norm.dim(),
            "critic observation size",
        )?;
        if let Some(n) = &return_norm {
            n.check("checkpoint state field 'return_normalizer'")?;
            size(
                "return_normalizer",
                n.dim(),
                self.return_norm.dim(),
                "reward streams",
            )?;
        }
        if let (true, Some(d)) = (per_env, &discounted_return) {
            size(
                "discounted_return",
                d.len(),
                self.discounted_return.len(),
                "num_envs × reward streams",
            )?;
        }
        let mut roa_state = None;
        if let Some(r) = self.roa.as_ref() {
            let missing = |k: &str| Error::InvalidArgument {
                what: "checkpoint state".into(),
                message: format!("missing field '{k}' (the learner has ROA encoders)"),
            };
            let step = roa_adam_step.ok_or_else(|| missing("roa_adam_step"))?;
            let history = roa_history.ok_or_else(|| missing("roa_history"))?;
            let (got, want) = (history.shape(), r.history.shape());
            if per_env && got != want {
                return Err(Error::InvalidArgument {
                    what: "checkpoint state field 'roa_history'".into(),
                    message: format!(
                        "(history length, observation size, values) = {got:?} where this learner \
                         has {want:?}: the checkpoint was written for another configuration"
                    ),
                });
            }
            roa_state = Some((step, history));
        }
        // The tensors (checked by name and shape), then the state.
        restore(&self.names, &self.vars, &mut self.opt)?;
        if let Some(r) = self.roa.as_mut() {
            restore(&r.names, &r.vars, &mut r.opt)?;
            if let Some((step, history)) = roa_state {
                r.opt.step = step;
                if per_env {
                    r.history = history;
                }
            }
        }
        self.lr = lr;
        self.opt.lr = lr;
        self.opt.step = adam_step;
        self.rng = rng;
        self.iterations = iterations;
        if per_env {
            self.episode_acc = episode_acc;
        }
        self.actor_norm = actor_norm;
        self.critic_norm = critic_norm;
        if let Some(n) = return_norm {
            self.return_norm = n;
        }
        if let (true, Some(d)) = (per_env, discounted_return) {
            self.discounted_return = d;
        }
        Ok(())
    }

    /// Decodes a checkpoint's learner state; a field that does not decode is named (found by
    /// swapping the checkpoint's fields one at a time into this learner's own, valid state).
    fn decode_state(&self, state: &serde_json::Value) -> Result<LearnerState> {
        let err = match serde_json::from_value::<LearnerState>(state.clone()) {
            Ok(s) => return Ok(s),
            Err(e) => e,
        };
        let own = serde_json::to_value(self.learner_state()).ok();
        if let (Some(obj), Some(serde_json::Value::Object(good))) = (state.as_object(), own) {
            for (k, v) in obj {
                let mut probe = good.clone();
                probe.insert(k.clone(), v.clone());
                if let Err(e) = serde_json::from_value::<LearnerState>(probe.into()) {
                    return Err(Error::InvalidArgument {
                        what: format!("checkpoint state field '{k}'"),
                        message: e.to_string(),
                    });
                }
            }
        }
        Err(Error::InvalidArgument {
            what: "checkpoint state".into(),
            message: err.to_string(),
        })
    }

    /// `PpoConfig::reward_scaling` for one step's rewards `(N, heads)`: `R ← γR + r`, the
    /// statistics updated with `R`, `clip(r / √(Var[R] + 1e-8), ±10)` returned, and `R` reset
    /// for the envs whose episode ended.
    fn scale_rewards(
        &mut self,
        rewards: &[NnReal],
        terminated: &[bool],
        truncated: &[bool],
    ) -> Result<Vec<NnReal>> {
        let k = self.heads;
        let gamma = self.cfg.gamma;
        for (acc, r) in self.discounted_return.iter_mut().zip(rewards) {
            *acc = gamma * *acc + *r as f64;
        }
        let batch: Vec<NnReal> = self
            .discounted_return
            .iter()
            .map(|x| *x as NnReal)
            .collect();
        self.return_norm.update(&batch)?;
        let std: Vec<f64> = self
            .return_norm
            .variance()
            .iter()
            .map(|v| (v + 1e-8).sqrt())
            .collect();
        let scaled = rewards
            .iter()
            .enumerate()
            .map(|(j, r)| ((*r as f64 / std[j % k]).clamp(-10.0, 10.0)) as NnReal)
            .collect();
        for (i, (te, tr)) in terminated.iter().zip(truncated).enumerate() {
            if *te || *tr {
                self.discounted_return[i * k..(i + 1) * k].fill(0.0);
            }
        }
        Ok(scaled)
    }

    fn normalized(&self, norm: &RunningNormalizer, x: &[NnReal]) -> Result<Vec<NnReal>> {
        let mut v = x.to_vec();
        if self.cfg.normalize_observations {
            norm.normalize(&mut v)?;
        }
        Ok(v)
    }

    /// The actor's input: the observations, with the privileged latent `z = μ(critic obs)`
    /// appended under ROA.
    fn actor_input(&self, a_obs: &Tensor, c_obs: &Tensor) -> Result<Tensor> {
        match &self.roa {
            Some(roa) => Ok(Tensor::cat(
                &[a_obs, &roa.nets.privileged.forward(c_obs)?],
                1,
            )?),
            None => Ok(a_obs.clone()),
        }
    }

    /// One pass of the history encoder over the rollout on `‖sg(z) - ẑ‖²`; returns its mean.
    fn adapt(
        roa: &mut RoaState,
        r: &Rollout,
        da: usize,
        dc: usize,
        mb: usize,
        dev: &Device,
    ) -> Result<f64> {
        let h = roa.cfg.history_len * da;
        let total = r.log_probs.len();
        let (mut sum, mut count) = (0.0, 0usize);
        for start in (0..total).step_by(mb.max(1)) {
            let end = (start + mb).min(total);
            let c = tensor2(&r.critic_obs[start * dc..end * dc], dc, dev)?;
            let hist = tensor2(&r.history[start * h..end * h], h, dev)?;
            let z = roa.nets.privileged.forward(&c)?.detach();
            let loss = (z - roa.nets.history.forward(&hist)?)?
                .sqr()?
                .sum(1)?
                .mean_all()?;
            let value = loss.to_scalar::<NnReal>()? as f64;
            if !value.is_finite() {
                continue;
            }
            roa.opt.step(&loss.backward()?)?;
            sum += value;
            count += 1;
        }
        Ok(sum / count.max(1) as f64)
    }

    /// Deployed actions under ROA: the actor on `[o_t, φ(history)]`, with `history` the
    /// normalised last `H` actor observations `(N, H·actor_obs)` (as [`HistoryBuffer::flat`]).
    pub fn act_with_history(
        &self,
        actor_obs: &[NnReal],
        history: &[NnReal],
    ) -> Result<Vec<NnReal>> {
        let Some(roa) = &self.roa else {
            return Err(Error::InvalidArgument {
                what: "act_with_history".into(),
                message: "the learner has no ROA encoders; use act_deterministic".into(),
            });
        };
        let da = self.actor_norm.dim();
        let x = self.normalized(&self.actor_norm, actor_obs)?;
        let z_hat =
            roa.nets
                .history
                .forward(&tensor2(history, roa.cfg.history_len * da, &self.dev)?)?;
        let a_in = Tensor::cat(&[&tensor2(&x, da, &self.dev)?, &z_hat], 1)?;
        Ok(self.policy.action_mean(&a_in)?.flatten_all()?.to_vec1()?)
    }

    /// Actor observations `(N, actor_obs)` through the running normaliser (as the policy sees
    /// them).
    pub fn normalize_actor(&self, actor_obs: &[NnReal]) -> Result<Vec<NnReal>> {
        self.normalized(&self.actor_norm, actor_obs)
    }

    /// The current observation histories under ROA.
    pub fn history(&self) -> Option<&HistoryBuffer> {
        self.roa.as_ref().map(|r| &r.history)
    }

    /// Deterministic actions (the means) for actor observations `(N, actor_obs)`; errors under
    /// ROA (use [`Ppo::act_with_history`]).
    pub fn act_deterministic(&self, actor_obs: &[NnReal]) -> Result<Vec<NnReal>> {
        if self.roa.is_some() {
            return Err(Error::InvalidArgument {
                what: "act_deterministic".into(),
                message: "an ROA policy acts on its history latent; use act_with_history".into(),
            });
        }
        let x = self.normalized(&self.actor_norm, actor_obs)?;
        Ok(self
            .policy
            .action_mean(&tensor2(&x, self.actor_norm.dim(), &self.dev)?)?
            .flatten_all()?
            .to_vec1()?)
    }

    fn values_of(&self, critic_norm_obs: &[NnReal]) -> Result<Vec<NnReal>> {
        Ok(self
            .policy
            .values(&tensor2(
                critic_norm_obs,
                self.critic_norm.dim(),
                &self.dev,
            )?)?
            .flatten_all()?
            .to_vec1()?)
    }

    /// Starts a rollout from the observations `obs` the env returned last: replaces (and
    /// counts) their non-finite or out-of-limit rows (see [`PpoConfig::observation_limit`]).
    /// The rollout loop ([`crate::rl::collect_rollout`]) then alternates [`Ppo::act`],
    /// `env.step` and [`Ppo::process_step`], and ends with [`Ppo::finish_rollout`].
    pub fn begin_rollout(&self, spec: &EnvSpec, obs: &mut Observations) -> RolloutBuffer {
        // Observation rows with a non-finite or out-of-limit entry are replaced by the
        // normaliser's mean as they arrive (here for the caller's, after each step for the
        // env's), counted, and left out of that step's statistics update (a row replaced on a
        // rollout's last step reaches the next rollout's first update as the mean it became).
        let limit = self.cfg.observation_limit;
        let bad_actor = replace_bad_rows(&mut obs.actor, limit, self.actor_norm.mean());
        let bad_critic = replace_bad_rows(&mut obs.critic, limit, self.critic_norm.mean());
        RolloutBuffer::new(
            spec,
            self.cfg.steps_per_env,
            self.heads,
            bad_actor,
            bad_critic,
        )
    }

    /// The acting half of a rollout step: updates the observation normalisers with `obs` (its
    /// rejected rows left out), normalises it, pushes the ROA history, and samples actions
    /// `(N, actions)` from the stochastic policy with their log-probabilities and the values;
    /// keeps all of it in `buf` for [`Ppo::process_step`].
    pub fn act(&mut self, obs: &Observations, buf: &mut RolloutBuffer) -> Result<Vec<NnReal>> {
        let (n, da, dc) = (buf.num_envs, buf.actor_obs, buf.critic_obs);
        if self.cfg.normalize_observations {
            self.actor_norm
                .update(&rows_except(&obs.actor, da, &buf.bad_actor))?;
            self.critic_norm
                .update(&rows_except(&obs.critic, dc, &buf.bad_critic))?;
        }
        let a_obs = self.normalized(&self.actor_norm, &obs.actor)?;
        let c_obs = self.normalized(&self.critic_norm, &obs.critic)?;
        if let Some(roa) = self.roa.as_mut() {
            roa.history.push(&a_obs)?;
            buf.rollout.history.extend_from_slice(roa.history.flat());
        }
        buf.lap(|t| &mut t.normalization);
        let a_in = self.actor_input(
            &tensor2(&a_obs, da, &self.dev)?,
            &tensor2(&c_obs, dc, &self.dev)?,
        )?;
        let mean: Vec<NnReal> = self.policy.action_mean(&a_in)?.flatten_all()?.to_vec1()?;
        let std: Vec<NnReal> = self.policy.std()?.to_vec1()?;
        buf.lap(|t| &mut t.policy);
        let r = &mut buf.rollout;
        let mut actions = Vec::with_capacity(n * self.actions);
        for i in 0..n {
            let legs = self.cfg.advantage_mixing.as_ref().map(|m| m.leg_actions);
            let mut lp = [0.0f64; 2];
            for j in 0..self.actions {
                let eps = normal(&mut self.rng);
                let a = mean[i * self.actions + j] + std[j] * eps;
                actions.push(a);
                let term =
                    -0.5 * (eps as f64).powi(2) - (std[j] as f64).ln() - 0.918_938_533_204_672_8;
                lp[usize::from(legs.is_some_and(|l| j >= l))] += term;
            }
            r.log_probs.push((lp[0] + lp[1]) as NnReal);
            if legs.is_some() {
                r.group_log_probs.extend([lp[0] as NnReal, lp[1] as NnReal]);
            }
        }
        buf.lap(|t| &mut t.sampling);
        let values = self.values_of(&c_obs)?;
        buf.lap(|t| &mut t.policy);
        buf.pending = Some(PendingStep {
            actor_obs: a_obs,
            critic_obs: c_obs,
            actions: actions.clone(),
            means: mean,
            std,
            values,
        });
        Ok(actions)
    }

    /// The bookkeeping half of a rollout step, after `env.step` on [`Ppo::act`]'s actions:
    /// checks the rewards, replaces bad observation rows, keeps the pre-reset critic
    /// observations, sums episode returns and reward terms, clears the ROA histories of the
    /// envs that ended, scales the rewards (`reward_scaling`) and stores the step. Returns the
    /// observations to act on next.
    pub fn process_step(&mut self, step: Step, buf: &mut RolloutBuffer) -> Result<Observations> {
        let Some(pending) = buf.pending.take() else {
            return Err(Error::InvalidArgument {
                what: "Ppo::process_step".into(),
                message: "no actions pending: call Ppo::act before each env step".into(),
            });
        };
        let mut step = step;
        let (t, k) = (buf.step, self.heads);
        let limit = self.cfg.observation_limit;
        let r = &mut buf.rollout;
        buf.bad_actor = replace_bad_rows(&mut step.obs.actor, limit, self.actor_norm.mean());
        buf.bad_critic = replace_bad_rows(&mut step.obs.critic, limit, self.critic_norm.mean());
        r.bad_observations += buf.bad_actor.len() + buf.bad_critic.len();
        if step.rewards.iter().any(|x| !x.is_finite()) {
            return Err(Error::NonFinite {
                what: format!("reward at rollout step {t}"),
                value: "NaN/inf".into(),
            });
        }
        for (i, mut v) in step.final_critic_obs {
            r.bad_observations += replace_bad_rows(&mut v, limit, self.critic_norm.mean()).len();
            buf.finals.push(FinalObservation {
                step: t,
                env: i,
                critic_obs: v,
            });
        }
        let ended: Vec<usize> = step
            .terminated
            .iter()
            .zip(&step.truncated)
            .enumerate()
            .filter(|(_, (a, b))| **a || **b)
            .map(|(i, _)| i)
            .collect();
        for (acc, rew) in self.episode_acc.iter_mut().zip(&step.rewards) {
            *acc += *rew as f64;
        }
        for &i in &ended {
            for (sum, acc) in buf
                .episode_sum
                .iter_mut()
                .zip(&mut self.episode_acc[i * k..(i + 1) * k])
            {
                *sum += *acc;
                *acc = 0.0;
            }
        }
        for (name, mean) in &step.episode_terms {
            let e = buf.term_sums.entry(name.clone()).or_insert((0.0, 0usize));
            e.0 += *mean as f64 * ended.len() as f64;
            e.1 += ended.len();
        }
        r.episodes += ended.len();
        r.diverged += step.diverged.len();
        r.invalid_actions += step.invalid_actions.len();
        if let Some(roa) = self.roa.as_mut() {
            for (i, (te, tr)) in step.terminated.iter().zip(&step.truncated).enumerate() {
                if *te || *tr {
                    roa.history.clear_env(i);
                }
            }
        }
        r.actor_obs.extend(pending.actor_obs);
        r.critic_obs.extend(pending.critic_obs);
        r.actions.extend(pending.actions);
        r.means.extend(pending.means);
        if r.std.is_empty() {
            r.std = pending.std;
        }
        r.values.extend(pending.values);
        if self.cfg.reward_scaling {
            let scaled = self.scale_rewards(&step.rewards, &step.terminated, &step.truncated)?;
            buf.rewards.extend(scaled);
        } else {
            buf.rewards.extend(step.rewards);
        }
        buf.terminated.extend(step.terminated);
        buf.truncated.extend(step.truncated);
        buf.step += 1;
        buf.lap(|t| &mut t.bookkeeping);
        Ok(step.obs)
    }

    /// Ends a rollout at observations `obs` (the last step's): bootstrap values, advantages
    /// and returns per stream, the episode averages and the stage times.
    pub fn finish_rollout(&mut self, buf: RolloutBuffer, obs: &Observations) -> Result<Rollout> {
        let mut buf = buf;
        let (n, k) = (buf.num_envs, self.heads);
        // V(s_{t+1}): the next step's value, the last observation's value at the end, and the
        // pre-reset observation's value wherever an episode ended.
        let last = self.normalized(&self.critic_norm, &obs.critic)?;
        let last_values = self.values_of(&last)?;
        let finals = std::mem::take(&mut buf.finals);
        let final_values = if finals.is_empty() {
            Vec::new()
        } else {
            let fin: Vec<NnReal> = finals
                .iter()
                .flat_map(|f| f.critic_obs.iter().copied())
                .collect();
            self.values_of(&self.normalized(&self.critic_norm, &fin)?)?
        };
        let r = &mut buf.rollout;
        let next_values = bootstrap_values(&r.values, &last_values, &finals, &final_values, n, k);
        (r.advantages, r.returns) = stream_gae(
            &buf.rewards,
            &r.values,
            &next_values,
            &buf.terminated,
            &buf.truncated,
            n,
            k,
            self.cfg.gamma as NnReal,
            self.cfg.lambda as NnReal,
        )?;
        buf.lap(|t| &mut t.gae);
        Ok(buf.into_rollout())
    }

    /// `epochs × minibatches` gradient steps on a rollout.
    pub fn update(&mut self, r: &Rollout) -> Result<UpdateStats> {
        let total = r.log_probs.len();
        let mb = (total / self.cfg.minibatches).max(1);
        let (da, dc, na, k) = (
            self.actor_norm.dim(),
            self.critic_norm.dim(),
            self.actions,
            self.heads,
        );
        let mut stats = UpdateStats::default();
        let mut count = 0usize;
        let vars = self.vars.clone();
        for _ in 0..self.cfg.epochs {
            let mut idx: Vec<usize> = (0..total).collect();
            for i in (1..total).rev() {
                idx.swap(i, self.rng.random_range(0..=i));
            }
            for chunk in idx.chunks(mb) {
                let gather = |src: &[NnReal], w: usize| gather_rows(src, w, chunk);
                let a_obs = tensor2(&gather(&r.actor_obs, da), da, &self.dev)?;
                let c_obs = tensor2(&gather(&r.critic_obs, dc), dc, &self.dev)?;
                let act = tensor2(&gather(&r.actions, na), na, &self.dev)?;
                let old_mean = tensor2(&gather(&r.means, na), na, &self.dev)?;
                let old_lp = Tensor::new(gather(&r.log_probs, 1), &self.dev)?;
                let adv_streams = tensor2(&gather(&r.advantages, k), k, &self.dev)?;
                let old_v = tensor2(&gather(&r.values, k), k, &self.dev)?;
                let ret = tensor2(&gather(&r.returns, k), k, &self.dev)?;

                // The rollout's std: the KL is measured against the policy that acted.
                let old_std = if r.std.len() == na {
                    Tensor::new(r.std.as_slice(), &self.dev)?
                } else {
                    self.policy.std()?.detach()
                };
                let mean = self
                    .policy
                    .action_mean(&self.actor_input(&a_obs, &c_obs)?)?;
                let std = self.policy.std()?;
                let lp = loss::gaussian_log_prob(&act, &mean, &std)?;
                let (surr, clip_frac) = match &self.cfg.advantage_mixing {
                    None => {
                        let adv = loss::normalize_advantages(&adv_streams.sum(1)?)?;
                        loss::surrogate_loss(&lp, &old_lp, &adv, self.cfg.clip)?
                    }
                    Some(m) => {
                        let beta = m.beta(self.iterations);
                        let stream = |s: usize| -> Result<Tensor> {
                            Ok(loss::normalize_advantages(
                                &adv_streams.narrow(1, s, 1)?.flatten_all()?,
                            )?)
                        };
                        let (a_leg, a_arm) = loss::mix_advantages(
                            &stream(m.leg_stream)?,
                            &stream(m.arm_stream)?,
                            beta,
                        )?;
                        let old_groups = tensor2(&gather(&r.group_log_probs, 2), 2, &self.dev)?;
                        let (l, na_arm) = (m.leg_actions, na - m.leg_actions);
                        let lp_leg = loss::gaussian_log_prob(
                            &act.narrow(1, 0, l)?,
                            &mean.narrow(1, 0, l)?,
                            &std.narrow(0, 0, l)?,
                        )?;
                        let lp_arm = loss::gaussian_log_prob(
                            &act.narrow(1, l, na_arm)?,
                            &mean.narrow(1, l, na_arm)?,
                            &std.narrow(0, l, na_arm)?,
                        )?;
                        let (s_leg, f_leg) = loss::surrogate_loss(
                            &lp_leg,
                            &old_groups.narrow(1, 0, 1)?.flatten_all()?,
                            &a_leg,
                            self.cfg.clip,
                        )?;
                        let (s_arm, f_arm) = loss::surrogate_loss(
                            &lp_arm,
                            &old_groups.narrow(1, 1, 1)?.flatten_all()?,
                            &a_arm,
                            self.cfg.clip,
                        )?;
                        ((s_leg + s_arm)?, ((f_leg + f_arm)? * 0.5)?)
                    }
                };
                let v = self.policy.values(&c_obs)?;
                let vloss = loss::clipped_value_loss(&v, &old_v, &ret, self.cfg.value_clip)?;
                let ent = loss::gaussian_entropy(&std)?;
                let bonus = if self.cfg.entropy_coef_per_action.is_empty() {
                    (&ent * self.cfg.entropy_coef)?
                } else {
                    loss::weighted_gaussian_entropy(&std, &self.cfg.entropy_coef_per_action)?
                };
                let mut total_loss = ((&surr + (&vloss * self.cfg.value_coef)?)? - bonus)?;
                let mut roa_reg = 0.0;
                if let Some(roa) = &self.roa {
                    let coef = roa.cfg.reg_coef(self.iterations);
                    if coef > 0.0 {
                        let h = roa.cfg.history_len * da;
                        let z = roa.nets.privileged.forward(&c_obs)?;
                        let z_hat = roa
                            .nets
                            .history
                            .forward(&tensor2(&gather(&r.history, h), h, &self.dev)?)?
                            .detach();
                        let reg = ((z - z_hat)?.sqr()?.sum(1)?.mean_all()? * coef)?;
                        roa_reg = reg.to_scalar::<NnReal>()? as f64;
                        total_loss = (total_loss + reg)?;
                    }
                }
                let kl = loss::gaussian_kl(&old_mean, &old_std, &mean.detach(), &std.detach())?
                    .mean_all()?
                    .to_scalar::<NnReal>()? as f64;

                let loss_value = total_loss.to_scalar::<NnReal>()?;
                let mut grads = total_loss.backward()?;
                let mut sq = 0.0f64;
                for var in &vars {
                    if let Some(g) = grads.get(var) {
                        sq += g.sqr()?.sum_all()?.to_scalar::<NnReal>()? as f64;
                    }
                }
                let norm = sq.sqrt();
                if !loss_value.is_finite() || !norm.is_finite() {
                    stats.skipped_non_finite += 1;
                    continue;
                }
                // Counted only for the minibatch steps taken (the averages divide by those).
                stats.roa_regularization += roa_reg;
                stats.grad_norm += norm;
                let scale = (self.cfg.max_grad_norm / (norm + 1e-6)).min(1.0);
                if scale < 1.0 {
                    for var in &vars {
                        if let Some(g) = grads.remove(var) {
                            grads.insert(var, (g * scale)?);
                        }
                    }
                }
                stats.learning_rate += self.opt.lr;
                self.opt.step(&grads)?;
                if matches!(self.cfg.schedule, LrSchedule::Adaptive { .. }) {
                    self.lr = self.cfg.schedule.next(self.lr, kl);
                    self.opt.lr = self.lr;
                }
                stats.surrogate += surr.to_scalar::<NnReal>()? as f64;
                stats.value += vloss.to_scalar::<NnReal>()? as f64;
                stats.entropy += ent.to_scalar::<NnReal>()? as f64;
                stats.kl += kl;
                stats.clip_fraction += clip_frac.to_scalar::<NnReal>()? as f64;
                count += 1;
            }
        }
        if let Some(roa) = self.roa.as_mut() {
            if self.iterations % roa.cfg.adaptation_every == 0 {
                stats.adaptation_loss = Self::adapt(roa, r, da, dc, mb, &self.dev)?;
            }
        }
        self.iterations += 1;
        let c = count.max(1) as f64;
        stats.surrogate /= c;
        stats.value /= c;
        stats.entropy /= c;
        stats.kl /= c;
        stats.clip_fraction /= c;
        stats.learning_rate /= c;
        stats.grad_norm /= c;
        stats.roa_regularization /= c;
        let std: Vec<NnReal> = self.policy.std()?.to_vec1()?;
        stats.std = std.iter().map(|s| *s as f64).sum::<f64>() / std.len().max(1) as f64;
        if std.iter().any(|s| !s.is_finite()) {
            return Err(Error::NonFinite {
                what: "policy action std after the update".into(),
                value: format!("{std:?}"),
            });
        }
        Ok(stats)
    }
}
