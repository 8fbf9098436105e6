//! The update: `epochs × minibatches` gradient steps on a rollout.

use super::terms::*;
use super::*;
use crate::rl::distributed::{pooled_mean_std, sums};

impl Ppo {
    /// `epochs × minibatches` gradient steps on a rollout.
    ///
    /// The steps run on a thread of rayon's pool (`rayon::scope`; inline when the caller is one
    /// already), so the split products of the fused layers fork and join between the pool's
    /// own threads rather than each being sent to the pool from outside and waited for: on 2
    /// threads this takes 15 % off the update of `configs/aac_pfg.toml` (docs/performance.md).
    /// Where the steps run changes no value.
    pub fn update(&mut self, r: &Rollout) -> Result<UpdateStats> {
        rayon::scope(|_| self.update_steps(r, None))
    }

    /// [`Ppo::update`] with the minibatch partition given: `orders[e]` is the permutation of
    /// the rollout's rows that epoch `e` cuts into minibatches (instead of one drawn from the
    /// learner's RNG, which is left untouched). What the data-parallel tests compare: the
    /// ranks' update against the one-process update on the union with the same partition.
    #[doc(hidden)]
    pub fn update_with_orders(
        &mut self,
        r: &Rollout,
        orders: &[Vec<usize>],
    ) -> Result<UpdateStats> {
        let total = r.log_probs.len();
        if orders.len() != self.cfg.epochs {
            return Err(Error::len_mismatch(
                "update orders (one per epoch)",
                self.cfg.epochs,
                orders.len(),
            ));
        }
        for (e, o) in orders.iter().enumerate() {
            let mut seen = vec![false; total];
            let ok = o.len() == total
                && o.iter()
                    .all(|&i| i < total && !std::mem::replace(&mut seen[i], true));
            if !ok {
                return Err(Error::InvalidArgument {
                    what: format!("update order of epoch {e}"),
                    message: format!("must be a permutation of the {total} rollout rows"),
                });
            }
        }
        rayon::scope(|_| self.update_steps(r, Some(orders)))
    }

    pub(super) fn update_steps(
        &mut self,
        r: &Rollout,
        orders: Option<&[Vec<usize>]>,
    ) -> Result<UpdateStats> {
        let comm = self.collective.clone();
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
        for epoch in 0..self.cfg.epochs {
            let idx: Vec<usize> = match orders {
                Some(o) => o[epoch].clone(),
                None => {
                    let mut idx: Vec<usize> = (0..total).collect();
                    for i in (1..total).rev() {
                        idx.swap(i, self.rng.random_range(0..=i));
                    }
                    idx
                }
            };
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

                // Data-parallel: the advantages are normalised with the statistics of the
                // union of the ranks' minibatches (of the summed streams and of each stream).
                let adv_norm = match &comm {
                    Some(c) => {
                        let rows = chunk.len();
                        let adv = gather(&r.advantages, k);
                        let row_sum = |i: usize| adv[i * k..(i + 1) * k].iter().sum::<NnReal>();
                        let mut local: Vec<f64> = sums((0..rows).map(row_sum)).to_vec();
                        for s in 0..k {
                            local.extend(sums((0..rows).map(|i| adv[i * k + s])));
                        }
                        let st = pooled_mean_std(&**c, &mut local)?;
                        Some(AdvantageNorm {
                            summed: st[0],
                            streams: st[1..].to_vec(),
                        })
                    }
                    None => None,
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
                    adv_norm,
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
                // Data-parallel: the mean gradient, the summed loss (finite only if every
                // rank's is) and the mean KL of the ranks, the same on every rank.
                let (loss_value, kl) = match &comm {
                    Some(c) => {
                        average_gradients(&**c, &vars, &mut grads)?;
                        let mut v = [loss_value as f64, kl];
                        c.sum_f64(&mut v)?;
                        (v[0] as NnReal, v[1] / c.size() as f64)
                    }
                    None => (loss_value, kl),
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
                    self.lr = self
                        .cfg
                        .schedule
                        .next(self.lr, kl, self.iterations as usize);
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
                stats.adaptation_loss =
                    Self::adapt(roa, r, (da, dc, mb), &self.dev, comm.as_deref())?;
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
        // Data-parallel: the rank-local means averaged (KL, learning rate and gradient norm are
        // already the ranks' own common values).
        if let Some(comm) = &comm {
            let skipped = stats.skipped_non_finite as f64;
            let mut means = [
                &mut stats.surrogate,
                &mut stats.value,
                &mut stats.entropy,
                &mut stats.clip_fraction,
                &mut stats.roa_regularization,
                &mut stats.mirror_loss,
                &mut stats.adaptation_loss,
            ];
            let mut v: Vec<f64> = means.iter().map(|m| **m).collect();
            v.push(skipped);
            comm.sum_f64(&mut v)?;
            let size = comm.size() as f64;
            for (m, total) in means.iter_mut().zip(&v) {
                **m = total / size;
            }
            // Every rank skipped the same steps (the skip reads reduced values).
            stats.skipped_non_finite = (v[7] / size).round() as usize;
        }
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
