//! The minibatch as tensors and the actor's and critic's loss terms on it (fused or as tensor
//! ops), with the mirror and ROA terms.

use super::*;

/// One minibatch of the rollout as tensors: observations `(B, ·)`, actions, the acting policy's
/// means and log-probabilities `(B,)`, advantages, values and returns `(B, heads)`, the
/// per-group log-probabilities `(B, 2)` (advantage mixing) and the histories (ROA).
pub(super) struct Minibatch {
    pub(super) a_obs: Tensor,
    pub(super) c_obs: Tensor,
    pub(super) act: Tensor,
    pub(super) old_mean: Tensor,
    pub(super) old_lp: Tensor,
    pub(super) adv_streams: Tensor,
    pub(super) old_v: Tensor,
    pub(super) ret: Tensor,
    pub(super) old_groups: Option<Tensor>,
    pub(super) history: Option<Tensor>,
    /// The same minibatch as plain rows, for the fused losses ([`Ppo::fused_losses`]).
    pub(super) raw: Option<RawMinibatch>,
    /// Under `ppo.symmetry`: how the rows mirror ([`MinibatchMirror`]).
    pub(super) mirror: Option<MinibatchMirror>,
    /// Data-parallel training: the advantage statistics of the union of the ranks'
    /// minibatches, used instead of this minibatch's own.
    pub(super) adv_norm: Option<AdvantageNorm>,
}

/// Mean and std `(μ, σ + 1e-8)` of the advantages over the union of the ranks' minibatches:
/// of the sum over the streams, and of each stream (advantage mixing).
pub(super) struct AdvantageNorm {
    pub(super) summed: (NnReal, NnReal),
    pub(super) streams: Vec<(NnReal, NnReal)>,
}

impl AdvantageNorm {
    /// `(a − μ) / σ` with the pooled statistics of `which` (`None`: the summed advantages).
    fn apply(&self, which: Option<usize>, adv: &[NnReal]) -> Vec<NnReal> {
        let (mean, std) = match which {
            Some(s) => self.streams[s],
            None => self.summed,
        };
        adv.iter().map(|a| (a - mean) / std).collect()
    }

    fn apply_tensor(&self, which: Option<usize>, adv: &Tensor) -> Result<Tensor> {
        let (mean, std) = match which {
            Some(s) => self.streams[s],
            None => self.summed,
        };
        Ok(adv.affine(1.0 / std as f64, -(mean as f64) / std as f64)?)
    }
}

/// The mirror of a minibatch of `original_rows` rows: with augmentation the minibatch holds
/// them and then their mirrors (`2 · original_rows` rows); without, `observations` holds the
/// mirrored actor and critic observations for the mirror loss.
pub(super) struct MinibatchMirror {
    pub(super) original_rows: usize,
    pub(super) observations: Option<(Tensor, Tensor)>,
}

/// The mirrors of one update, the normalised observations' taken through the normalisers'
/// statistics at the update's start.
pub(super) struct UpdateMirror {
    pub(super) augmentation: bool,
    pub(super) actor: NormalizedMirror,
    pub(super) critic: NormalizedMirror,
    pub(super) actions: SignedPermutation,
}

/// A minibatch's rows as the fused losses read them (row-major, as in the rollout).
pub(super) struct RawMinibatch {
    pub(super) act: Vec<NnReal>,
    pub(super) old_mean: Vec<NnReal>,
    pub(super) old_lp: Vec<NnReal>,
    pub(super) adv_streams: Vec<NnReal>,
    pub(super) old_v: Vec<NnReal>,
    pub(super) ret: Vec<NnReal>,
    pub(super) old_groups: Vec<NnReal>,
    pub(super) old_std: Vec<NnReal>,
}

/// The actor's loss terms on a minibatch (scalars but `mean (B, actions)`, `std (actions,)`).
pub(super) struct ActorTerms {
    pub(super) mean: Tensor,
    pub(super) std: Tensor,
    pub(super) surrogate: Tensor,
    pub(super) clip_fraction: Tensor,
    pub(super) entropy: Tensor,
    /// The entropy bonus (`entropy_coef · H`, or the per-action weighted sum).
    pub(super) bonus: Tensor,
    /// `surrogate − entropy bonus (+ mirror_loss_coef · mirror loss)`.
    pub(super) loss: Tensor,
    /// The unweighted mirror loss, under `ppo.symmetry`.
    pub(super) mirror_loss: Option<Tensor>,
    /// The mean KL to the acting policy, where the fused loss computed it.
    pub(super) kl: Option<f64>,
}

/// The critic's loss terms on a minibatch.
pub(super) struct CriticTerms {
    pub(super) value_loss: Tensor,
    /// `value_coef · value_loss`.
    pub(super) loss: Tensor,
}

impl Ppo {
    /// Whether the minibatch losses run as the two fused ops of [`crate::rl::fused_loss`]: on the
    /// faer kernels (`F32`, CPU); the candle kernels and other devices keep [`loss`]'s tensor
    /// ops (the candle kernels' runs stay bit for bit).
    pub(super) fn fused_losses(&self) -> bool {
        self.fused_losses_allowed
            && self.policy.kernels() == crate::rl::MlpKernels::Faer
            && self.dev.is_cpu()
            && self.policy.dtype() == candle_core::DType::F32
    }

    /// [`Ppo::actor_terms`] through the fused actor loss.
    pub(super) fn actor_terms_fused(
        &self,
        raw: &RawMinibatch,
        adv_norm: Option<&AdvantageNorm>,
        mean: Tensor,
        std: Tensor,
    ) -> Result<ActorTerms> {
        use crate::rl::fused_loss::{ActorLoss, ActorOut, SurrogateGroup, normalize};
        let (na, k) = (self.actions, self.heads);
        let rows = raw.old_lp.len();
        let by_rows = |v: Vec<NnReal>, which: Option<usize>| match adv_norm {
            Some(n) => n.apply(which, &v),
            None => normalize(&v),
        };
        let stream = |s: usize| -> Vec<NnReal> {
            by_rows(
                (0..rows).map(|i| raw.adv_streams[i * k + s]).collect(),
                Some(s),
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
                    advantages: by_rows(summed, None),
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
    pub(super) fn actor_terms(&self, b: &Minibatch) -> Result<ActorTerms> {
        let mean = self
            .policy
            .action_mean(&self.actor_input(&b.a_obs, &b.c_obs)?)?;
        let std = self.policy.std_at(self.iterations)?;
        let terms = match &b.raw {
            Some(raw) => self.actor_terms_fused(raw, b.adv_norm.as_ref(), mean, std)?,
            None => self.actor_terms_tensor(b, mean, std)?,
        };
        self.with_mirror_loss(b, terms)
    }

    /// Adds the mirror loss to the actor's terms under `ppo.symmetry`: from the minibatch's
    /// mirrored half (augmentation) or its mirrored observations.
    pub(super) fn with_mirror_loss(&self, b: &Minibatch, mut t: ActorTerms) -> Result<ActorTerms> {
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
    pub(super) fn actor_terms_tensor(
        &self,
        b: &Minibatch,
        mean: Tensor,
        std: Tensor,
    ) -> Result<ActorTerms> {
        let na = self.actions;
        let (surrogate, clip_fraction) = match (&self.cfg.advantage_mixing, &b.old_groups) {
            (Some(m), Some(old_groups)) => {
                let beta = m.beta(self.iterations);
                let stream = |s: usize| -> Result<Tensor> {
                    let a = b.adv_streams.narrow(1, s, 1)?.flatten_all()?;
                    match &b.adv_norm {
                        Some(n) => n.apply_tensor(Some(s), &a),
                        None => Ok(loss::normalize_advantages(&a)?),
                    }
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
                let adv = match &b.adv_norm {
                    Some(n) => n.apply_tensor(None, &b.adv_streams.sum(1)?)?,
                    None => loss::normalize_advantages(&b.adv_streams.sum(1)?)?,
                };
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
    pub(super) fn critic_terms(&self, b: &Minibatch) -> Result<CriticTerms> {
        let v = self.policy.values(&b.c_obs)?;
        let value_loss = match &b.raw {
            Some(raw) => crate::rl::fused_loss::ValueLoss {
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
    pub(super) fn roa_regularization(&self, b: &Minibatch) -> Result<Option<(Tensor, f64)>> {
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

    /// The mirrors of this update, where `ppo.symmetry` is on.
    pub(super) fn update_mirror(&self) -> Result<Option<UpdateMirror>> {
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
}
