//! Proximal policy optimisation (Schulman et al. 2017) with the details rsl_rl users rely on:
//! GAE with proper time-out bootstrapping, clipped surrogate and value losses, advantage
//! normalisation, entropy bonus, global-norm gradient clipping, AdamW, a fixed or KL-adaptive
//! learning rate, epochs × minibatches, running observation normalisers, and NaN guards.
//!
//! This file is the learner: building it, acting and storing steps (the halves of the rollout
//! loop [`crate::rl::collect_rollout`] runs), the update and deployment. Its configuration is
//! `ppo_config.rs`, its checkpoint `learner_state.rs`, the rollout buffer and GAE assembly
//! `storage.rs`, the initial weights `init.rs`.

use super::env::{EnvSpec, Observations, Step};
use super::init::deterministic_init;
use super::loss;
use super::normalizer::{RunningNormalizer, replace_bad_rows, rows_except};
use super::optim::Adam;
use super::policy::{ActorCritic, PolicyConfig};
use super::ppo_config::{LrSchedule, PpoConfig};
use super::roa::{HistoryBuffer, RoaConfig, RoaNets};
use super::storage::{
    FinalObservation, PendingStep, Rollout, RolloutBuffer, bootstrap_values, gather_rows,
    stream_gae,
};
use super::symmetry::{
    MirrorMaps, NormalizedMirror, SignedPermutation, mirror_loss, repeated_rows, with_mirrored_rows,
};
use crate::error::{Error, Result};
use crate::math::NnReal;
use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Tensor};
use candle_nn::{Module, VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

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
    pub(super) cfg: PpoConfig,
    /// The candle device of `cfg.device`.
    pub(super) dev: Device,
    pub(super) policy: ActorCritic,
    pub(super) varmap: VarMap,
    pub(super) opt: Adam,
    pub(super) lr: f64,
    pub(super) actor_norm: RunningNormalizer,
    pub(super) critic_norm: RunningNormalizer,
    pub(super) rng: ChaCha8Rng,
    pub(super) actions: usize,
    pub(super) heads: usize,
    /// The parameters the PPO loss trains, in name order (fixed summation order for the norm).
    pub(super) vars: Vec<candle_core::Var>,
    /// Their names.
    pub(super) names: Vec<String>,
    /// ROA encoders, the history encoder's own optimiser and variables, and the histories.
    pub(super) roa: Option<RoaState>,
    /// Updates done (drives the advantage-mixing ramp).
    pub(super) iterations: u64,
    /// Running episode return of every env and stream `(N, heads)`, carried across rollouts.
    pub(super) episode_acc: Vec<f64>,
    /// Statistics of the discounted returns per stream (`PpoConfig::reward_scaling`).
    pub(super) return_norm: RunningNormalizer,
    /// The discounted return `R` of every env and stream `(N, heads)` (`reward_scaling`).
    pub(super) discounted_return: Vec<f64>,
    /// [`Ppo::set_separate_backward`].
    pub(super) separate_backward: bool,
    /// [`Ppo::set_fused_losses`].
    pub(super) fused_losses_allowed: bool,
    /// The env's mirror maps, for `cfg.symmetry` ([`Ppo::set_mirror_maps`]).
    pub(super) mirror: Option<MirrorMaps>,
}

pub(super) struct RoaState {
    pub(super) cfg: RoaConfig,
    pub(super) nets: RoaNets,
    pub(super) opt: Adam,
    pub(super) vars: Vec<candle_core::Var>,
    pub(super) names: Vec<String>,
    pub(super) history: HistoryBuffer,
}

/// One minibatch of the rollout as tensors: observations `(B, ·)`, actions, the acting policy's
/// means and log-probabilities `(B,)`, advantages, values and returns `(B, heads)`, the
/// per-group log-probabilities `(B, 2)` (advantage mixing) and the histories (ROA).
struct Minibatch {
    a_obs: Tensor,
    c_obs: Tensor,
    act: Tensor,
    old_mean: Tensor,
    old_lp: Tensor,
    adv_streams: Tensor,
    old_v: Tensor,
    ret: Tensor,
    old_groups: Option<Tensor>,
    history: Option<Tensor>,
    /// The same minibatch as plain rows, for the fused losses ([`Ppo::fused_losses`]).
    raw: Option<RawMinibatch>,
    /// Under `ppo.symmetry`: how the rows mirror ([`MinibatchMirror`]).
    mirror: Option<MinibatchMirror>,
}

/// The mirror of a minibatch of `original_rows` rows: with augmentation the minibatch holds
/// them and then their mirrors (`2 · original_rows` rows); without, `observations` holds the
/// mirrored actor and critic observations for the mirror loss.
struct MinibatchMirror {
    original_rows: usize,
    observations: Option<(Tensor, Tensor)>,
}

/// The mirrors of one update, the normalised observations' taken through the normalisers'
/// statistics at the update's start.
struct UpdateMirror {
    augmentation: bool,
    actor: NormalizedMirror,
    critic: NormalizedMirror,
    actions: SignedPermutation,
}

/// A minibatch's rows as the fused losses read them (row-major, as in the rollout).
struct RawMinibatch {
    act: Vec<NnReal>,
    old_mean: Vec<NnReal>,
    old_lp: Vec<NnReal>,
    adv_streams: Vec<NnReal>,
    old_v: Vec<NnReal>,
    ret: Vec<NnReal>,
    old_groups: Vec<NnReal>,
    old_std: Vec<NnReal>,
}

/// The actor's loss terms on a minibatch (scalars but `mean (B, actions)`, `std (actions,)`).
struct ActorTerms {
    mean: Tensor,
    std: Tensor,
    surrogate: Tensor,
    clip_fraction: Tensor,
    entropy: Tensor,
    /// The entropy bonus (`entropy_coef · H`, or the per-action weighted sum).
    bonus: Tensor,
    /// `surrogate − entropy bonus (+ mirror_loss_coef · mirror loss)`.
    loss: Tensor,
    /// The unweighted mirror loss, under `ppo.symmetry`.
    mirror_loss: Option<Tensor>,
    /// The mean KL to the acting policy, where the fused loss computed it.
    kl: Option<f64>,
}

/// The critic's loss terms on a minibatch.
struct CriticTerms {
    value_loss: Tensor,
    /// `value_coef · value_loss`.
    loss: Tensor,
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
            separate_backward: true,
            fused_losses_allowed: true,
            mirror: None,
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
        let std: Vec<NnReal> = self.policy.std_at(self.iterations)?.to_vec1()?;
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

    /// Whether the minibatch losses run as the two fused ops of [`super::fused_loss`]: on the
    /// faer kernels (`F32`, CPU); the candle kernels and other devices keep [`loss`]'s tensor
    /// ops (the candle kernels' runs stay bit for bit).
    fn fused_losses(&self) -> bool {
        self.fused_losses_allowed
            && self.policy.kernels() == super::policy::MlpKernels::Faer
            && self.dev.is_cpu()
            && self.policy.dtype() == candle_core::DType::F32
    }

    /// [`Ppo::actor_terms`] through the fused actor loss.
    fn actor_terms_fused(
        &self,
        raw: &RawMinibatch,
        mean: Tensor,
        std: Tensor,
    ) -> Result<ActorTerms> {
        use super::fused_loss::{ActorLoss, ActorOut, SurrogateGroup, normalize};
        let (na, k) = (self.actions, self.heads);
        let rows = raw.old_lp.len();
        let stream = |s: usize| -> Vec<NnReal> {
            normalize(
                &(0..rows)
                    .map(|i| raw.adv_streams[i * k + s])
                    .collect::<Vec<_>>(),
            )
        };
        let groups = match &self.cfg.advantage_mixing {
            Some(m) if raw.old_groups.len() == 2 * rows => {
                let beta = m.beta(self.iterations) as NnReal;
                let (n_leg, n_arm) = (stream(m.leg_stream), stream(m.arm_stream));
                let mix = |a: &[NnReal], b: &[NnReal]| -> Vec<NnReal> {
                    a.iter().zip(b).map(|(x, y)| x + y * beta).collect()
                };
                let old = |c: usize| -> Vec<NnReal> {
                    (0..rows).map(|i| raw.old_groups[2 * i + c]).collect()
                };
                vec![
                    SurrogateGroup {
                        start: 0,
                        len: m.leg_actions,
                        old_log_prob: old(0),
                        advantages: mix(&n_leg, &n_arm),
                    },
                    SurrogateGroup {
                        start: m.leg_actions,
                        len: na - m.leg_actions,
                        old_log_prob: old(1),
                        advantages: mix(&n_arm, &n_leg),
                    },
                ]
            }
            _ => {
                let summed: Vec<NnReal> = (0..rows)
                    .map(|i| raw.adv_streams[i * k..(i + 1) * k].iter().sum())
                    .collect();
                vec![SurrogateGroup {
                    start: 0,
                    len: na,
                    old_log_prob: raw.old_lp.clone(),
                    advantages: normalize(&summed),
                }]
            }
        };
        let entropy_coefs = if self.cfg.entropy_coef_per_action.is_empty() {
            vec![self.cfg.entropy_coef as NnReal; na]
        } else {
            self.cfg
                .entropy_coef_per_action
                .iter()
                .map(|c| *c as NnReal)
                .collect()
        };
        let out = ActorLoss {
            actions: raw.act.clone(),
            groups,
            clip: self.cfg.clip as NnReal,
            entropy_coefs,
            old_mean: raw.old_mean.clone(),
            old_std: raw.old_std.clone(),
        }
        .apply(&mean, &std)?;
        let kl = out.get(ActorOut::KL)?.to_scalar::<NnReal>()? as f64;
        Ok(ActorTerms {
            surrogate: out.get(ActorOut::SURROGATE)?,
            clip_fraction: out.get(ActorOut::CLIP_FRACTION)?,
            entropy: out.get(ActorOut::ENTROPY)?,
            bonus: out.get(ActorOut::BONUS)?,
            loss: out.get(ActorOut::LOSS)?,
            mean,
            std,
            kl: Some(kl),
            mirror_loss: None,
        })
    }

    /// The actor's part of the PPO loss on one minibatch: `L_clip − entropy bonus`.
    fn actor_terms(&self, b: &Minibatch) -> Result<ActorTerms> {
        let mean = self
            .policy
            .action_mean(&self.actor_input(&b.a_obs, &b.c_obs)?)?;
        let std = self.policy.std_at(self.iterations)?;
        let terms = match &b.raw {
            Some(raw) => self.actor_terms_fused(raw, mean, std)?,
            None => self.actor_terms_tensor(b, mean, std)?,
        };
        self.with_mirror_loss(b, terms)
    }

    /// Adds the mirror loss to the actor's terms under `ppo.symmetry`: from the minibatch's
    /// mirrored half (augmentation) or its mirrored observations.
    fn with_mirror_loss(&self, b: &Minibatch, mut t: ActorTerms) -> Result<ActorTerms> {
        let (Some(m), Some(maps), Some(cfg)) = (&b.mirror, &self.mirror, &self.cfg.symmetry) else {
            return Ok(t);
        };
        let rows = m.original_rows;
        let (original, of_mirrored) = match &m.observations {
            Some((a_obs, c_obs)) => (
                t.mean.clone(),
                self.policy.action_mean(&self.actor_input(a_obs, c_obs)?)?,
            ),
            None => (t.mean.narrow(0, 0, rows)?, t.mean.narrow(0, rows, rows)?),
        };
        let ml = mirror_loss(&original, &of_mirrored, &maps.actions)?;
        if cfg.mirror_loss_coef > 0.0 {
            t.loss = (&t.loss + (&ml * cfg.mirror_loss_coef)?)?;
        }
        t.mirror_loss = Some(ml);
        Ok(t)
    }

    /// [`Ppo::actor_terms`] through [`loss`]'s tensor ops.
    fn actor_terms_tensor(&self, b: &Minibatch, mean: Tensor, std: Tensor) -> Result<ActorTerms> {
        let na = self.actions;
        let (surrogate, clip_fraction) = match (&self.cfg.advantage_mixing, &b.old_groups) {
            (Some(m), Some(old_groups)) => {
                let beta = m.beta(self.iterations);
                let stream = |s: usize| -> Result<Tensor> {
                    Ok(loss::normalize_advantages(
                        &b.adv_streams.narrow(1, s, 1)?.flatten_all()?,
                    )?)
                };
                let (a_leg, a_arm) =
                    loss::mix_advantages(&stream(m.leg_stream)?, &stream(m.arm_stream)?, beta)?;
                let (l, na_arm) = (m.leg_actions, na - m.leg_actions);
                let lp_leg = loss::gaussian_log_prob(
                    &b.act.narrow(1, 0, l)?,
                    &mean.narrow(1, 0, l)?,
                    &std.narrow(0, 0, l)?,
                )?;
                let lp_arm = loss::gaussian_log_prob(
                    &b.act.narrow(1, l, na_arm)?,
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
            _ => {
                // The whole action's log-probability (under mixing, each group has its own).
                let lp = loss::gaussian_log_prob(&b.act, &mean, &std)?;
                let adv = loss::normalize_advantages(&b.adv_streams.sum(1)?)?;
                loss::surrogate_loss(&lp, &b.old_lp, &adv, self.cfg.clip)?
            }
        };
        let entropy = loss::gaussian_entropy(&std)?;
        let bonus = if self.cfg.entropy_coef_per_action.is_empty() {
            (&entropy * self.cfg.entropy_coef)?
        } else {
            loss::weighted_gaussian_entropy(&std, &self.cfg.entropy_coef_per_action)?
        };
        let loss = (&surrogate - &bonus)?;
        Ok(ActorTerms {
            mean,
            std,
            surrogate,
            clip_fraction,
            entropy,
            bonus,
            loss,
            kl: None,
            mirror_loss: None,
        })
    }

    /// The critic's part of the PPO loss on one minibatch: `c_v · L_value`.
    fn critic_terms(&self, b: &Minibatch) -> Result<CriticTerms> {
        let v = self.policy.values(&b.c_obs)?;
        let value_loss = match &b.raw {
            Some(raw) => super::fused_loss::ValueLoss {
                old_values: raw.old_v.clone(),
                returns: raw.ret.clone(),
                clip: self.cfg.value_clip as NnReal,
            }
            .apply(&v)?,
            None => loss::clipped_value_loss(&v, &b.old_v, &b.ret, self.cfg.value_clip)?,
        };
        let loss = (&value_loss * self.cfg.value_coef)?;
        Ok(CriticTerms { value_loss, loss })
    }

    /// ROA's regulariser `coef · ‖μ(critic obs) − sg(φ(history))‖²` and its value, when on.
    fn roa_regularization(&self, b: &Minibatch) -> Result<Option<(Tensor, f64)>> {
        let (Some(roa), Some(history)) = (&self.roa, &b.history) else {
            return Ok(None);
        };
        let coef = roa.cfg.reg_coef(self.iterations);
        if coef <= 0.0 {
            return Ok(None);
        }
        let z = roa.nets.privileged.forward(&b.c_obs)?;
        let z_hat = roa.nets.history.forward(history)?.detach();
        let reg = ((z - z_hat)?.sqr()?.sum(1)?.mean_all()? * coef)?;
        let value = reg.to_scalar::<NnReal>()? as f64;
        Ok(Some((reg, value)))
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
    /// [`super::fused_loss`] (default) or with [`loss`]'s tensor ops (the update before
    /// 2026-12-21; the two agree within float rounding). The switch is the `*_tensor_losses`
    /// benchmarks' reference.
    #[doc(hidden)]
    pub fn set_fused_losses(&mut self, on: bool) {
        self.fused_losses_allowed = on;
    }

    /// Gives the learner the env's mirror maps, which `ppo.symmetry` needs (the runner takes
    /// them from [`super::VecEnv::mirror_maps`]); errors where their sizes are not this
    /// learner's or a map is not an involution.
    pub fn set_mirror_maps(&mut self, maps: MirrorMaps) -> Result<()> {
        maps.validate(self.actor_norm.dim(), self.critic_norm.dim(), self.actions)?;
        self.mirror = Some(maps);
        Ok(())
    }

    /// The mirrors of this update, where `ppo.symmetry` is on.
    fn update_mirror(&self) -> Result<Option<UpdateMirror>> {
        let Some(cfg) = &self.cfg.symmetry else {
            return Ok(None);
        };
        let Some(maps) = &self.mirror else {
            return Err(Error::InvalidArgument {
                what: "ppo.symmetry".into(),
                message: "the learner has no mirror maps (Ppo::set_mirror_maps; the runner \
                          takes them from the env)"
                    .into(),
            });
        };
        let norm = |n| self.cfg.normalize_observations.then_some(n);
        Ok(Some(UpdateMirror {
            augmentation: cfg.augmentation,
            actor: NormalizedMirror::new(&maps.actor, norm(&self.actor_norm)),
            critic: NormalizedMirror::new(&maps.critic, norm(&self.critic_norm)),
            actions: maps.actions.clone(),
        }))
    }

    /// `epochs × minibatches` gradient steps on a rollout.
    ///
    /// The steps run on a thread of rayon's pool (`rayon::scope`; inline when the caller is one
    /// already), so the split products of the fused layers fork and join between the pool's
    /// own threads rather than each being sent to the pool from outside and waited for: on 2
    /// threads this takes 15 % off the update of `configs/aac_pfg.toml` (README, Performance).
    /// Where the steps run changes no value.
    pub fn update(&mut self, r: &Rollout) -> Result<UpdateStats> {
        rayon::scope(|_| self.update_steps(r))
    }

    fn update_steps(&mut self, r: &Rollout) -> Result<UpdateStats> {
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
        let mirror = self.update_mirror()?;
        let augment = mirror.as_ref().filter(|m| m.augmentation);
        for _ in 0..self.cfg.epochs {
            let mut idx: Vec<usize> = (0..total).collect();
            for i in (1..total).rev() {
                idx.swap(i, self.rng.random_range(0..=i));
            }
            for chunk in idx.chunks(mb) {
                let gather = |src: &[NnReal], w: usize| gather_rows(src, w, chunk);
                // Under augmentation every row is followed by its mirror: observations and
                // actions mirrored, the acting policy's quantities repeated.
                let mirrored = |v: Vec<NnReal>, f: &dyn Fn(&[NnReal], &mut Vec<NnReal>)| {
                    if augment.is_some() {
                        with_mirrored_rows(v, f)
                    } else {
                        v
                    }
                };
                let repeated = |v: Vec<NnReal>| {
                    if augment.is_some() {
                        repeated_rows(v)
                    } else {
                        v
                    }
                };
                let (a_obs_v, c_obs_v) = (gather(&r.actor_obs, da), gather(&r.critic_obs, dc));
                let mirror_obs = match &mirror {
                    Some(m) if !m.augmentation => {
                        let (mut a, mut c) = (Vec::new(), Vec::new());
                        m.actor.apply_rows(&a_obs_v, &mut a);
                        m.critic.apply_rows(&c_obs_v, &mut c);
                        Some((tensor2(&a, da, &self.dev)?, tensor2(&c, dc, &self.dev)?))
                    }
                    _ => None,
                };
                let (a_obs_v, c_obs_v, act_v, old_mean_v) = match augment {
                    Some(m) => {
                        let act = |x: &[NnReal], o: &mut Vec<NnReal>| m.actions.apply_rows(x, o);
                        (
                            mirrored(a_obs_v, &|x, o| m.actor.apply_rows(x, o)),
                            mirrored(c_obs_v, &|x, o| m.critic.apply_rows(x, o)),
                            mirrored(gather(&r.actions, na), &act),
                            mirrored(gather(&r.means, na), &act),
                        )
                    }
                    None => (
                        a_obs_v,
                        c_obs_v,
                        gather(&r.actions, na),
                        gather(&r.means, na),
                    ),
                };
                let a_obs = tensor2(&a_obs_v, da, &self.dev)?;
                let c_obs = tensor2(&c_obs_v, dc, &self.dev)?;
                let old_lp_v = repeated(gather(&r.log_probs, 1));
                let adv_v = repeated(gather(&r.advantages, k));
                let old_v_v = repeated(gather(&r.values, k));
                let ret_v = repeated(gather(&r.returns, k));
                let act = tensor2(&act_v, na, &self.dev)?;
                let old_mean = tensor2(&old_mean_v, na, &self.dev)?;
                let old_lp = Tensor::new(old_lp_v.as_slice(), &self.dev)?;
                let adv_streams = tensor2(&adv_v, k, &self.dev)?;
                let old_v = tensor2(&old_v_v, k, &self.dev)?;
                let ret = tensor2(&ret_v, k, &self.dev)?;
                let old_groups_v = match &self.cfg.advantage_mixing {
                    Some(_) => repeated(gather(&r.group_log_probs, 2)),
                    None => Vec::new(),
                };
                // The rollout's std: the KL is measured against the policy that acted.
                let old_std = if r.std.len() == na {
                    Tensor::new(r.std.as_slice(), &self.dev)?
                } else {
                    self.policy.std_at(self.iterations)?.detach()
                };

                let batch = Minibatch {
                    a_obs,
                    c_obs,
                    act,
                    old_mean,
                    old_lp,
                    adv_streams,
                    old_v,
                    ret,
                    old_groups: match &self.cfg.advantage_mixing {
                        Some(_) => Some(tensor2(&old_groups_v, 2, &self.dev)?),
                        None => None,
                    },
                    // Only where the regulariser is on this iteration (it reads nothing else).
                    history: match &self.roa {
                        Some(roa) if roa.cfg.reg_coef(self.iterations) > 0.0 => {
                            let h = roa.cfg.history_len * da;
                            // A history is `history_len` actor observations: each mirrored (its
                            // zero padding kept).
                            let hist = match augment {
                                Some(m) => mirrored(gather(&r.history, h), &|x, o| {
                                    m.actor.apply_rows_keeping_padding(x, o)
                                }),
                                None => gather(&r.history, h),
                            };
                            Some(tensor2(&hist, h, &self.dev)?)
                        }
                        _ => None,
                    },
                    raw: if self.fused_losses() {
                        Some(RawMinibatch {
                            act: act_v,
                            old_mean: old_mean_v,
                            old_lp: old_lp_v,
                            adv_streams: adv_v,
                            old_v: old_v_v,
                            ret: ret_v,
                            old_groups: old_groups_v,
                            old_std: old_std.to_vec1()?,
                        })
                    } else {
                        None
                    },
                    mirror: mirror.as_ref().map(|_| MinibatchMirror {
                        original_rows: chunk.len(),
                        observations: mirror_obs,
                    }),
                };
                let (actor, critic, mut grads, loss_value, roa_reg) =
                    if self.separate_backward && self.roa.is_none() {
                        // Actor and critic share no parameter: each loss is differentiated on its
                        // own, the two at once (each pass's serial bookkeeping overlaps the
                        // other's products). The gradients are those of the summed loss.
                        let (a, c) = rayon::join(
                            || -> Result<(ActorTerms, GradStore)> {
                                let a = self.actor_terms(&batch)?;
                                let g = a.loss.backward()?;
                                Ok((a, g))
                            },
                            || -> Result<(CriticTerms, GradStore)> {
                                let c = self.critic_terms(&batch)?;
                                let g = c.loss.backward()?;
                                Ok((c, g))
                            },
                        );
                        let ((a, mut grads), (c, mut critic_grads)) = (a?, c?);
                        for var in &vars {
                            if let Some(g) = critic_grads.remove(var) {
                                let previous = grads.insert(var, g);
                                debug_assert!(previous.is_none(), "a variable in both networks");
                            }
                        }
                        let loss_value =
                            a.loss.to_scalar::<NnReal>()? + c.loss.to_scalar::<NnReal>()?;
                        (a, c, grads, loss_value, 0.0)
                    } else {
                        let (a, c) = (self.actor_terms(&batch)?, self.critic_terms(&batch)?);
                        let total_loss = ((&a.surrogate + &c.loss)? - &a.bonus)?;
                        let total_loss = match (&a.mirror_loss, &self.cfg.symmetry) {
                            (Some(ml), Some(s)) if s.mirror_loss_coef > 0.0 => {
                                (total_loss + (ml * s.mirror_loss_coef)?)?
                            }
                            _ => total_loss,
                        };
                        let (total_loss, roa_reg) = match self.roa_regularization(&batch)? {
                            Some((reg, value)) => ((total_loss + reg)?, value),
                            None => (total_loss, 0.0),
                        };
                        let loss_value = total_loss.to_scalar::<NnReal>()?;
                        (a, c, total_loss.backward()?, loss_value, roa_reg)
                    };
                let kl = match (actor.kl, augment) {
                    (Some(kl), None) => kl,
                    // Under augmentation on the original rows only (rsl_rl's rule).
                    _ => {
                        let rows = chunk.len();
                        loss::gaussian_kl(
                            &batch.old_mean.narrow(0, 0, rows)?,
                            &old_std,
                            &actor.mean.detach().narrow(0, 0, rows)?,
                            &actor.std.detach(),
                        )?
                        .mean_all()?
                        .to_scalar::<NnReal>()? as f64
                    }
                };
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
                stats.surrogate += actor.surrogate.to_scalar::<NnReal>()? as f64;
                stats.value += critic.value_loss.to_scalar::<NnReal>()? as f64;
                stats.entropy += actor.entropy.to_scalar::<NnReal>()? as f64;
                stats.kl += kl;
                stats.clip_fraction += actor.clip_fraction.to_scalar::<NnReal>()? as f64;
                if let Some(ml) = &actor.mirror_loss {
                    stats.mirror_loss += ml.to_scalar::<NnReal>()? as f64;
                }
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
        stats.mirror_loss /= c;
        let std: Vec<NnReal> = self.policy.std_at(self.iterations)?.to_vec1()?;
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
