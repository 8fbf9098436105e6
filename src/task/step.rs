//! A control step of [`LocoManip`] as named stages (the `VecEnv` implementation): actuation,
//! the simulator, commands and trajectories, planner references and FS, rewards and
//! terminations, the envs that ended (final critic observations and resets) and the
//! observations; and the task state's snapshot for checkpoints.

use super::actuation::{delay_arm, invalid_action_rows};
use super::commands::{DrawLevels, GateState, GateTally, gated_level, gated_ranges};
use super::config::{PriorView, SoftReward};
use super::env::{LocoManip, StageTimes};
use super::episode::{episode_terms, velocity_tracking_reward};
use super::observe::critic_one;
use super::planner::curriculum_level;
use super::rewards::{RewardContext, soft_feasibility_value};
use super::state::EnvTask;
use super::terminations::{fell, timed_out};
use crate::error::{Error, Result};
use crate::math::{NnReal, Real, Vec3};
use crate::rl::{EnvSpec, Observations, Step, VecEnv};
use rayon::prelude::*;

/// What one env's step produced.
struct EnvOutcome {
    rewards: [Real; 2],
    terminated: bool,
    truncated: bool,
}

impl VecEnv for LocoManip {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// The left–right mirror derived from the robot model ([`super::mirror`]).
    fn mirror_maps(&self) -> Result<crate::rl::MirrorMaps> {
        super::mirror::mirror_maps(
            self.sim.robot(),
            &self.fs,
            &self.action_map,
            &self.actor_layout,
            &self.critic_layout,
        )
    }

    /// The worlds (state, parameters, random streams) and the task state of every env. A
    /// restored run continues from the saved states; see [`BatchSim::snapshot`](crate::sim::BatchSim::snapshot) for why it is
    /// not bit-identical to an uninterrupted one (the learner's part of a checkpoint is).
    fn save_state(&self) -> Result<serde_json::Value> {
        self.snapshot_json()
    }

    fn load_state(&mut self, state: &serde_json::Value) -> Result<()> {
        let times = self.times;
        let r = self.restore_json(state);
        self.times = times;
        r
    }

    /// Sets the curricula's levels (target distance, command ranges) and the reward blend's
    /// scale from the iterations done.
    fn set_training_progress(&mut self, iteration: usize) {
        let target = curriculum_level(&self.cfg.planner, iteration);
        self.levels = DrawLevels::at(&self.cfg, iteration, target);
        let gated = &self.cfg.commands.gated;
        if gated.enabled {
            if iteration != self.gate.iteration {
                // The tally is of the iteration just finished.
                self.gate.level = gated_level(gated, self.gate.level, self.gate.tally, iteration);
                self.gate.tally = GateTally::default();
                self.gate.iteration = iteration;
            }
            self.levels.commands = gated_ranges(&self.cfg.commands, self.gate.level);
        }
        if !self.blend.is_empty() {
            self.blend_scale =
                self.cfg
                    .rewards
                    .blend
                    .apply(&mut self.rewards, &self.blend, iteration);
        }
    }

    /// Adds the force to env `env`'s trunk during the next control step (world frame, on top
    /// of the randomized perturbations); see [`BatchSim::add_trunk_force`](crate::sim::BatchSim::add_trunk_force).
    fn push_trunk(&mut self, env: usize, force: [Real; 3]) -> Result<()> {
        self.sim.add_trunk_force(env, Vec3::from(force))
    }

    fn reset(&mut self, seed: u64) -> Result<Observations> {
        // Stage times count control steps only.
        let times = self.times;
        self.init_tasks(seed)?;
        self.update_targets_and_ik()?;
        self.times = times;
        self.observe()
    }

    fn step(&mut self, actions: &[NnReal]) -> Result<Step> {
        let n = self.spec.num_envs;
        let na = self.spec.actions;
        if actions.len() != n * na {
            return Err(Error::len_mismatch(
                "actions (row-major num_envs × the actuated joints)",
                n * na,
                actions.len(),
            ));
        }
        let mut laps = crate::laps::Laps::start();
        let mut times = self.times;

        // Actuation. A non-finite action row is not applied: that env acts as with action 0 for
        // the step (the nominal pose; under `ik_residual` the arm follows its IK prior), and the
        // rejection is reported in `Step::invalid_actions`. The learner stores the sampled
        // action, so such a step trains on an action that was not applied (rare by design).
        let invalid_actions = invalid_action_rows(actions, na);
        let targets = self.actuate(actions, &invalid_actions);
        laps.add_to(&mut times.actuation);
        self.step_from_targets(&targets, invalid_actions, laps, times)
    }
}

impl LocoManip {
    /// One control step with the joint PD targets `(N, n_joints)` \[rad\] given, by a deployed
    /// controller ([`super::Controller`]) instead of the env's own action map: `actions` are the
    /// policy's action rows the targets came from, which the observations' last-action items
    /// hold (clipped as the env clips them; a row with a NaN is held as zeros). Everything after
    /// the actuation is [`VecEnv::step`]'s.
    pub fn step_with_targets(&mut self, targets: &[Real], actions: &[NnReal]) -> Result<Step> {
        let n = self.spec.num_envs;
        let na = self.spec.actions;
        if targets.len() != n * na || actions.len() != n * na {
            return Err(Error::Shape {
                what: "step_with_targets targets and actions (row-major num_envs × the actuated joints each)".into(),
                expected: format!("{} each", n * na),
                got: format!("{} and {}", targets.len(), actions.len()),
            });
        }
        if let Some(k) = targets.iter().position(|t| !t.is_finite()) {
            return Err(Error::NonFinite {
                what: format!("PD target {} of env {}", k % na, k / na),
                value: targets[k].to_string(),
            });
        }
        let mut laps = crate::laps::Laps::start();
        let mut times = self.times;
        let invalid_actions = invalid_action_rows(actions, na);
        for (e, t) in self.tasks.iter_mut().enumerate() {
            let rejected = invalid_actions.iter().any(|(i, _)| *i == e);
            let a = self
                .action_map
                .clipped(&actions[e * na..(e + 1) * na], rejected);
            t.last_actions.push(a);
        }
        laps.add_to(&mut times.actuation);
        self.step_from_targets(targets, invalid_actions, laps, times)
    }

    /// The control step after the actuation stage: simulation, commands, planner and FS,
    /// rewards and terminations, episodes and resets, observations.
    fn step_from_targets(
        &mut self,
        targets: &[Real],
        invalid_actions: Vec<(usize, String)>,
        mut laps: crate::laps::Laps,
        mut times: StageTimes,
    ) -> Result<Step> {
        let n = self.spec.num_envs;

        // Simulation.
        let report = self.sim.step(targets)?;
        laps.add_to(&mut times.simulation);
        let diverged: Vec<usize> = report.diverged.iter().map(|(i, _)| *i).collect();

        // Commands, planner references, FS (and the soft term, timed apart).
        let cdt = self.sim.options().sim.control_dt();
        for (i, t) in self.tasks.iter_mut().enumerate() {
            t.advance_commands(
                self.sim.readout(i),
                &self.cfg,
                &self.levels,
                &self.targets,
                cdt,
            );
        }
        // Φ(s) of the potential form, before the update below overwrites it.
        let soft_prev: Vec<Real> = if self.cfg.soft_feasibility.reward == SoftReward::Potential {
            self.tasks.iter().map(|t| t.soft_value).collect()
        } else {
            Vec::new()
        };
        let soft_before = self.times.soft;
        self.update_targets_and_ik()?;
        laps.add_to(&mut times.planner_fs);
        let soft = self.times.soft - soft_before;
        times.planner_fs -= soft;
        times.soft += soft;

        // Rewards and terminations.
        let outcomes = self.score(&diverged, &soft_prev);
        let streams = self.spec.reward_streams.len();
        let mut step = Step {
            rewards: Vec::with_capacity(n * streams),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            diverged: report
                .diverged
                .iter()
                .map(|(i, d)| (*i, d.to_string()))
                .collect(),
            invalid_actions,
            ..Default::default()
        };
        let mut done = Vec::new();
        for (i, o) in outcomes.iter().enumerate() {
            let term = o.terminated || diverged.contains(&i);
            for s in 0..streams {
                step.rewards.push(o.rewards[s] as NnReal);
            }
            step.terminated.push(term);
            step.truncated.push(!term && o.truncated);
            if term || o.truncated {
                done.push(i);
            }
        }
        laps.add_to(&mut times.rewards);

        // Episode statistics and resets (the soft term's share timed apart).
        let soft_before = self.times.soft;
        self.finish_episodes(&done, &mut step)?;
        times.soft += self.times.soft - soft_before;
        times.resets -= self.times.soft - soft_before;
        laps.add_to(&mut times.resets);

        // Observations.
        step.obs = self.observe()?;
        laps.add_to(&mut times.observations);
        times.steps += 1;
        self.times = times;
        Ok(step)
    }

    /// The actuation stage: every env's PD targets from its action row (rejected rows as
    /// action 0); records the clipped actions as the envs' last actions.
    fn actuate(&mut self, actions: &[NnReal], invalid: &[(usize, String)]) -> Vec<Real> {
        let na = self.spec.actions;
        let map = &self.action_map;
        let mut targets = Vec::with_capacity(self.tasks.len() * na);
        for (e, t) in self.tasks.iter_mut().enumerate() {
            let rejected = invalid.iter().any(|(i, _)| *i == e);
            let row = &actions[e * na..(e + 1) * na];
            let a = map.clipped(row, rejected);
            let applied = delay_arm(&a, &self.arm, &mut t.arm_pending, self.cfg.arm_action_delay);
            let prior = match self.cfg.ik_prior_view {
                PriorView::Privileged => &t.q_soft,
                PriorView::Actor => &t.q_prior,
            };
            map.targets(&applied, prior, &mut targets);
            t.last_actions.push(a);
        }
        targets
    }

    /// The reward and termination stage: per env, the stream rewards of the Table II terms (and
    /// the soft term, where on), whether it fell, and whether it timed out; advances the
    /// episode counters. `soft_prev` is `Φ(s)` of the potential form (empty otherwise). A world
    /// in `diverged` was reset by the simulator during the step: it scores 0 in every stream
    /// and terminates (its readout is the reset state, which the step did not reach).
    fn score(&mut self, diverged: &[usize], soft_prev: &[Real]) -> Vec<EnvOutcome> {
        let max_steps = self.spec.max_episode_steps;
        let (sim, rewards, robot, arm, cfg) =
            (&self.sim, &self.rewards, &self.robot, &self.arm, &self.cfg);
        let soft_form = cfg.soft_feasibility.reward;
        self.tasks
            .par_iter_mut()
            .enumerate()
            .map(|(i, t)| {
                if diverged.contains(&i) {
                    // The world was reset inside the step: its readout is the fresh start, not
                    // a state the step reached, so no term is scored on it (0 in every stream,
                    // the term sums unchanged) and the episode terminates.
                    t.steps += 1;
                    return EnvOutcome {
                        rewards: [0.0; 2],
                        terminated: true,
                        truncated: false,
                    };
                }
                let r = sim.readout(i);
                let fell = fell(r, &cfg.termination);
                let soft = (soft_form != SoftReward::Off).then(|| {
                    soft_feasibility_value(
                        soft_form,
                        cfg.soft_feasibility.gamma,
                        soft_prev.get(i).copied().unwrap_or(0.0),
                        t.soft_value,
                        fell,
                    )
                });
                let ctx = RewardContext {
                    readout: r,
                    robot,
                    command: &t.command,
                    ee_target: &t.ee_target,
                    feasible: t.feasible,
                    q_ideal_arm: &t.q_ideal,
                    arm_joints: arm,
                    params: &cfg.rewards.params,
                    soft_feasibility: soft,
                };
                let rewards = rewards.evaluate(&ctx, &mut t.term_sums);
                if let Some(sum) = t.velocity_sum.as_mut() {
                    let v = super::rewards::linear_velocity(&ctx);
                    if v.is_finite() {
                        *sum += v;
                    }
                }
                t.steps += 1;
                if t.feasible {
                    t.feasible_steps += 1;
                }
                EnvOutcome {
                    rewards,
                    terminated: fell,
                    truncated: timed_out(fell, t.steps, max_steps),
                }
            })
            .collect()
    }

    /// The episode stage for the envs in `done`: their final critic observations (for time-out
    /// bootstrapping) and episode statistics into `step`, then their resets (world, task state,
    /// references and FS).
    fn finish_episodes(&mut self, done: &[usize], step: &mut Step) -> Result<()> {
        if done.is_empty() {
            return Ok(());
        }
        for &i in done {
            let c = critic_one(
                &self.critic_layout,
                self.sim.readout(i),
                &self.sim,
                i,
                &self.tasks[i],
                &self.arm,
                &self.action_map.q_nominal,
                &self.fs,
            )?;
            step.final_critic_obs.push((i, c));
        }
        let ended: Vec<&EnvTask> = done.iter().map(|&i| &self.tasks[i]).collect();
        step.episode_terms = episode_terms(self.rewards.terms(), &ended);
        if self.cfg.commands.gated.enabled {
            for t in &ended {
                if let Some(v) = velocity_tracking_reward(self.rewards.terms(), t) {
                    self.gate.tally.sum += v;
                    self.gate.tally.episodes += 1;
                }
            }
            step.episode_terms
                .push(("command_level".into(), self.gate.level as NnReal));
        }
        if !self.blend.is_empty() {
            step.episode_terms
                .push(("reward_blend".into(), self.blend_scale as NnReal));
        }
        self.sim.reset(done)?;
        for &i in done {
            let rng = self.tasks[i].rng.clone();
            self.tasks[i] = self.fresh_task(i, rng);
        }
        self.update_targets_and_ik_of(done)
    }

    fn snapshot_json(&self) -> Result<serde_json::Value> {
        let v = serde_json::json!({
            "kind": "loco_manip",
            "seed": self.seed,
            "worlds": self.sim.snapshot(),
            "tasks": self.tasks,
            "gate": self.gate,
        });
        Ok(v)
    }

    fn restore_json(&mut self, v: &serde_json::Value) -> Result<()> {
        let bad = |m: String| Error::InvalidArgument {
            what: "loco_manip checkpoint".into(),
            message: m,
        };
        if v.get("kind").and_then(|k| k.as_str()) != Some("loco_manip") {
            return Err(bad("not a loco_manip environment state".into()));
        }
        let worlds: Vec<crate::sim::WorldSnapshot> =
            serde_json::from_value(v["worlds"].clone()).map_err(|e| bad(e.to_string()))?;
        let tasks: Vec<EnvTask> =
            serde_json::from_value(v["tasks"].clone()).map_err(|e| bad(e.to_string()))?;
        if tasks.len() != self.spec.num_envs {
            return Err(Error::len_mismatch(
                "loco_manip checkpoint envs",
                self.spec.num_envs,
                tasks.len(),
            ));
        }
        if tasks
            .iter()
            .any(|t| t.term_sums.len() != self.rewards.terms().len())
        {
            return Err(bad(format!(
                "the checkpoint logs a different set of reward terms (this env has {})",
                self.rewards.terms().len()
            )));
        }
        let gate: GateState = match v.get("gate") {
            Some(g) => serde_json::from_value(g.clone()).map_err(|e| bad(e.to_string()))?,
            None => GateState::default(),
        };
        self.sim.restore(&worlds)?;
        self.tasks = tasks;
        self.gate = gate;
        self.seed = v["seed"].as_u64().unwrap_or(0);
        // A checkpoint written without the soft options holds no minimisers: compute them now,
        // before a step reads them.
        let missing: Vec<usize> = (0..self.tasks.len())
            .filter(|&i| self.tasks[i].q_soft.len() != self.arm.len())
            .collect();
        self.update_soft_of(&missing)
    }
}
