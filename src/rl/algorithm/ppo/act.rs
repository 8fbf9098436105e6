//! Acting and storing steps: the halves of the rollout loop, and the deterministic actor.

use super::*;

impl Ppo {
    /// `PpoConfig::reward_scaling` for one step's rewards `(N, heads)`: `R ← γR + r`, the
    /// statistics updated with `R`, `clip(r / √(Var[R] + 1e-8), ±10)` returned, and `R` reset
    /// for the envs whose episode ended.
    pub(super) fn scale_rewards(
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
        match self.collective.clone() {
            Some(comm) => {
                crate::rl::distributed::update_normalizer(&*comm, &mut self.return_norm, &batch)?
            }
            None => self.return_norm.update(&batch)?,
        }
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

    pub(super) fn normalized(&self, norm: &RunningNormalizer, x: &[NnReal]) -> Result<Vec<NnReal>> {
        let mut v = x.to_vec();
        if self.cfg.normalize_observations {
            norm.normalize(&mut v)?;
        }
        Ok(v)
    }

    /// The actor's input: the observations, with the privileged latent `z = μ(critic obs)`
    /// appended under ROA.
    pub(super) fn actor_input(&self, a_obs: &Tensor, c_obs: &Tensor) -> Result<Tensor> {
        match &self.roa {
            Some(roa) => Ok(Tensor::cat(
                &[a_obs, &roa.nets.privileged.forward(c_obs)?],
                1,
            )?),
            None => Ok(a_obs.clone()),
        }
    }

    /// One pass of the history encoder over the rollout on `‖sg(z) - ẑ‖²`; returns its mean.
    /// With `comm`, each step's gradient is averaged over the ranks (and a step skipped on
    /// every rank where any rank's loss is not finite).
    pub(super) fn adapt(
        roa: &mut RoaState,
        r: &Rollout,
        (da, dc, mb): (usize, usize, usize),
        dev: &Device,
        comm: Option<&dyn Collective>,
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
            let all_finite = match comm {
                Some(c) => {
                    let mut v = [value];
                    c.sum_f64(&mut v)?;
                    v[0].is_finite()
                }
                None => value.is_finite(),
            };
            if !all_finite {
                continue;
            }
            let mut grads = loss.backward()?;
            if let Some(c) = comm {
                average_gradients(c, &roa.vars, &mut grads)?;
            }
            roa.opt.step(&grads)?;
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

    pub(super) fn values_of(&self, critic_norm_obs: &[NnReal]) -> Result<Vec<NnReal>> {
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
            let actor = rows_except(&obs.actor, da, &buf.bad_actor);
            let critic = rows_except(&obs.critic, dc, &buf.bad_critic);
            match self.collective.clone() {
                // Every rank merges the statistics of the union of the ranks' batches.
                Some(comm) => {
                    use crate::rl::distributed::update_normalizer;
                    update_normalizer(&*comm, &mut self.actor_norm, &actor)?;
                    update_normalizer(&*comm, &mut self.critic_norm, &critic)?;
                }
                None => {
                    self.actor_norm.update(&actor)?;
                    self.critic_norm.update(&critic)?;
                }
            }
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
}
