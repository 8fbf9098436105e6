//! Proximal policy optimisation (Schulman et al. 2017) with the details rsl_rl users rely on:
//! GAE with proper time-out bootstrapping, clipped surrogate and value losses, advantage
//! normalisation, entropy bonus, global-norm gradient clipping, AdamW, a fixed or KL-adaptive
//! learning rate, epochs × minibatches, running observation normalisers, and NaN guards.
//!
//! This module is the learner: building it (here), acting and storing steps (`act.rs`, the
//! halves of the rollout loop [`crate::rl::collect_rollout`] runs), the minibatch loss terms
//! (`terms.rs`) and the update (`update.rs`). Its configuration is
//! `ppo_config.rs`, its checkpoint `learner_state.rs`, the rollout buffer and GAE assembly
//! `storage.rs`, the initial weights `init.rs`.

use crate::error::{Error, Result};
use crate::math::NnReal;
use crate::rl::distributed::{Collective, average_gradients, check_agreement};
use crate::rl::env::{EnvSpec, Observations, Step};
use crate::rl::init::deterministic_init;
use crate::rl::loss;
use crate::rl::normalizer::{RunningNormalizer, replace_bad_rows, rows_except};
use crate::rl::optim::Adam;
use crate::rl::policy::{ActorCritic, PolicyConfig};
use crate::rl::ppo_config::{LrSchedule, PpoConfig};
use crate::rl::roa::{HistoryBuffer, RoaConfig, RoaNets};
use crate::rl::storage::{
    FinalObservation, PendingStep, Rollout, RolloutBuffer, bootstrap_values, gather_rows,
    stream_gae,
};
use crate::rl::symmetry::{
    MirrorMaps, NormalizedMirror, SignedPermutation, mirror_loss, repeated_rows, with_mirrored_rows,
};
use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Tensor};
use candle_nn::{Module, VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::sync::Arc;

/// Salt of the action-sampling RNG's seed (`seed ^ salt`), apart from the env's streams.
const SAMPLING_SEED_SALT: u64 = 0x5eed;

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
    /// Mean mirror loss `mean (μ(mirror o) − sg(mirror μ(o)))²` over the steps taken (0
    /// without `ppo.symmetry`).
    pub mirror_loss: f64,
}

/// The PPO learner: policy, optimiser, normalisers and the sampling RNG.
pub struct Ppo {
    pub(in crate::rl) cfg: PpoConfig,
    /// The candle device of `cfg.device`.
    pub(in crate::rl) dev: Device,
    pub(in crate::rl) policy: ActorCritic,
    pub(in crate::rl) varmap: VarMap,
    pub(in crate::rl) opt: Adam,
    pub(in crate::rl) lr: f64,
    pub(in crate::rl) actor_norm: RunningNormalizer,
    pub(in crate::rl) critic_norm: RunningNormalizer,
    pub(in crate::rl) rng: ChaCha8Rng,
    pub(in crate::rl) actions: usize,
    pub(in crate::rl) heads: usize,
    /// The parameters the PPO loss trains, in name order (fixed summation order for the norm).
    pub(in crate::rl) vars: Vec<candle_core::Var>,
    /// Their names.
    pub(in crate::rl) names: Vec<String>,
    /// ROA encoders, the history encoder's own optimiser and variables, and the histories.
    pub(in crate::rl) roa: Option<RoaState>,
    /// Updates done (drives the advantage-mixing ramp).
    pub(in crate::rl) iterations: u64,
    /// Running episode return of every env and stream `(N, heads)`, carried across rollouts.
    pub(in crate::rl) episode_acc: Vec<f64>,
    /// Statistics of the discounted returns per stream (`PpoConfig::reward_scaling`).
    pub(in crate::rl) return_norm: RunningNormalizer,
    /// The discounted return `R` of every env and stream `(N, heads)` (`reward_scaling`).
    pub(in crate::rl) discounted_return: Vec<f64>,
    /// [`Ppo::set_separate_backward`].
    pub(in crate::rl) separate_backward: bool,
    /// [`Ppo::set_fused_losses`].
    pub(in crate::rl) fused_losses_allowed: bool,
    /// The env's mirror maps, for `cfg.symmetry` ([`Ppo::set_mirror_maps`]).
    pub(in crate::rl) mirror: Option<MirrorMaps>,
    /// The other ranks of data-parallel training ([`Ppo::set_collective`]); `None` for one
    /// process.
    pub(in crate::rl) collective: Option<Arc<dyn Collective>>,
}

pub(in crate::rl) struct RoaState {
    pub(in crate::rl) cfg: RoaConfig,
    pub(in crate::rl) nets: RoaNets,
    pub(in crate::rl) opt: Adam,
    pub(in crate::rl) vars: Vec<candle_core::Var>,
    pub(in crate::rl) names: Vec<String>,
    pub(in crate::rl) history: HistoryBuffer,
}

mod act;
mod terms;
mod update;

/// `v` as a `(len / cols, cols)` tensor on `dev`.
pub(in crate::rl) fn tensor2(v: &[NnReal], cols: usize, dev: &Device) -> Result<Tensor> {
    Ok(Tensor::from_slice(v, (v.len() / cols.max(1), cols), dev)?)
}

/// FNV-1a, 64 bits: a hash the ranks compare (stable across processes and builds).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// A standard normal draw (Box–Muller) from a seeded generator, so sampling is reproducible.
pub(in crate::rl) fn normal(rng: &mut ChaCha8Rng) -> NnReal {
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
        spec: &crate::rl::env::EnvSpec,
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
            separate_backward: true,
            fused_losses_allowed: true,
            mirror: None,
            collective: None,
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

    /// Whether the update differentiates the actor's and the critic's losses separately and at
    /// once, on two rayon tasks (default), or their sum `(L_clip + c_v L_value) − bonus` in one
    /// pass (the update before the split). ROA, whose regulariser ties the two, always takes the
    /// sum. Both give the same gradients bit for bit
    /// (`separate_actor_and_critic_backward_gives_the_summed_loss_gradients`); this switch is
    /// that test's reference and the `*_summed_backward` benchmarks'.
    #[doc(hidden)]
    pub fn set_separate_backward(&mut self, on: bool) {
        self.separate_backward = on;
    }

    /// Whether the faer kernels' update computes the minibatch losses with the fused ops of
    /// [`crate::rl::fused_loss`] (default) or with [`loss`]'s tensor ops (the update before
    /// 2026-12-21; the two agree within float rounding). The switch is the `*_tensor_losses`
    /// benchmarks' reference.
    #[doc(hidden)]
    pub fn set_fused_losses(&mut self, on: bool) {
        self.fused_losses_allowed = on;
    }

    /// Gives the learner the env's mirror maps, which `ppo.symmetry` needs (the runner takes
    /// them from [`crate::rl::VecEnv::mirror_maps`]); errors where their sizes are not this
    /// learner's or a map is not an involution.
    pub fn set_mirror_maps(&mut self, maps: MirrorMaps) -> Result<()> {
        maps.validate(self.actor_norm.dim(), self.critic_norm.dim(), self.actions)?;
        self.mirror = Some(maps);
        Ok(())
    }

    /// Makes this learner one rank of data-parallel training ([`crate::rl::distributed`]): from
    /// now on the observation and return normalisers merge the statistics of every rank's
    /// batch, and the update averages the minibatch gradients, pools the advantage statistics
    /// and the KL over the ranks. Errors, on every rank, unless all ranks have the same sizes,
    /// PPO settings and parameters (the weights are drawn from the run's seed on every rank).
    pub fn set_collective(&mut self, comm: Arc<dyn Collective>) -> Result<()> {
        let c = &self.cfg;
        let sizes = [
            self.episode_acc.len() / self.heads.max(1),
            self.actor_norm.dim(),
            self.critic_norm.dim(),
            self.actions,
            self.heads,
            c.steps_per_env,
            c.minibatches,
            c.epochs,
        ];
        check_agreement(
            &*comm,
            "(num_envs, actor obs, critic obs, actions, reward streams, steps_per_env, \
             minibatches, epochs)",
            &sizes.map(|v| v as f64),
        )?;
        // The settings that decide which collectives the learner calls (a rank that read
        // another configuration would wait in a different call).
        let settings = serde_json::to_string(&self.cfg).map_err(|e| Error::InvalidArgument {
            what: "PpoConfig".into(),
            message: e.to_string(),
        })?;
        let h = fnv1a(settings.as_bytes());
        check_agreement(
            &*comm,
            "the PPO settings (a hash of [ppo]: did every rank read the same configuration?)",
            &[(h >> 32) as f64, (h & 0xffff_ffff) as f64],
        )?;
        check_agreement(&*comm, "the parameters (Σp, Σp²)", &self.parameter_sums()?)?;
        self.collective = Some(comm);
        Ok(())
    }

    /// The ranks this learner trains with, if any.
    pub fn collective(&self) -> Option<&Arc<dyn Collective>> {
        self.collective.as_ref()
    }

    /// Restarts the action-sampling RNG from `seed` (what a rank other than 0 does with its
    /// [`crate::rl::distributed::rank_seed`]; the weights stay those drawn from the run's seed).
    pub fn reseed_sampling(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed ^ SAMPLING_SEED_SALT);
    }

    /// `[Σ p, Σ p²]` over every trained parameter (ROA's history encoder included), in f64: a
    /// checksum data-parallel ranks compare.
    pub fn parameter_sums(&self) -> Result<Vec<f64>> {
        let mut sums = [0.0f64; 2];
        let roa = self.roa.iter().flat_map(|r| r.vars.iter());
        for var in self.vars.iter().chain(roa) {
            for v in var.as_tensor().flatten_all()?.to_vec1::<NnReal>()? {
                sums[0] += v as f64;
                sums[1] += (v as f64) * (v as f64);
            }
        }
        Ok(sums.to_vec())
    }
}
