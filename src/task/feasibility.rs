//! The planner and FS stage of a control step: every env's world-frame EE reference from its
//! trajectory through the current {Proj}, `FS` by Algorithm 1 warm-started from the last
//! `^{ideal}q`, and (where a soft option is on) `F_soft`, its trunk gradient and minimiser.

use super::config::{ArmAction, PriorView};
use super::env::LocoManip;
use super::observations::item_range;
use super::planner::proj_frame;
use super::trunk_estimate::estimated_trunk_in_proj;
use crate::error::{Error, Result};
use crate::math::Real;
use crate::rl::Observations;

impl LocoManip {
    /// World-frame EE targets from the planner and `FS` by Algorithm 1 for every env, warm
    /// started from each env's previous `^{ideal}q`.
    pub(super) fn update_targets_and_ik(&mut self) -> Result<()> {
        let all: Vec<usize> = (0..self.spec.num_envs).collect();
        self.update_targets_and_ik_of(&all)
    }

    /// [`Self::update_targets_and_ik`] for the listed envs only (after resets).
    pub(super) fn update_targets_and_ik_of(&mut self, ids: &[usize]) -> Result<()> {
        let n = ids.len();
        let mut trunks = Vec::with_capacity(n);
        let mut targets = Vec::with_capacity(n);
        let mut q_ideal = Vec::with_capacity(n * self.arm.len());
        let mut q_real = Vec::with_capacity(n * self.arm.len());
        for &i in ids {
            let r = self.sim.readout(i);
            let t = &mut self.tasks[i];
            t.ee_target = proj_frame(&r.trunk_pose) * t.trajectory.pose(t.trajectory_t);
            trunks.push(r.trunk_pose);
            targets.push(t.ee_target);
            q_ideal.extend(&t.q_ideal);
            q_real.extend(self.arm.iter().map(|&j| r.q[j]));
        }
        let reports = self
            .fs
            .check_batch(&trunks, &targets, &mut q_ideal, &q_real)?;
        for (k, &i) in ids.iter().enumerate() {
            let t = &mut self.tasks[i];
            t.feasible = reports[k].success;
            let na = self.arm.len();
            t.q_ideal.copy_from_slice(&q_ideal[k * na..(k + 1) * na]);
        }
        self.update_soft_of(ids)
    }

    /// `F_soft`, its trunk gradient and the minimiser `q*` for the listed envs' current state
    /// and reference (nothing where no soft option is on). Warm-started from each env's last
    /// minimiser, or from the measured arm where it has none (a fresh env, or a checkpoint
    /// written without the soft options).
    pub(super) fn update_soft_of(&mut self, ids: &[usize]) -> Result<()> {
        let started = std::time::Instant::now();
        let r = self.update_soft_of_untimed(ids);
        self.times.soft += started.elapsed().as_secs_f64();
        r
    }

    pub(super) fn update_soft_of_untimed(&mut self, ids: &[usize]) -> Result<()> {
        let Some(sf) = &self.soft else {
            return Ok(());
        };
        let (n, na) = (ids.len(), self.arm.len());
        let mut trunks = Vec::with_capacity(n);
        let mut targets = Vec::with_capacity(n);
        let mut q_soft = Vec::with_capacity(n * na);
        for &i in ids {
            let (r, t) = (self.sim.readout(i), &self.tasks[i]);
            trunks.push(r.trunk_pose);
            targets.push(t.ee_target);
            if t.q_soft.len() == na {
                q_soft.extend(&t.q_soft);
            } else {
                q_soft.extend(self.arm.iter().map(|&j| r.q[j]));
            }
        }
        let points = sf.evaluate_with_lean(&trunks, &targets, &mut q_soft)?;
        for (k, &i) in ids.iter().enumerate() {
            let t = &mut self.tasks[i];
            t.q_soft = q_soft[k * na..(k + 1) * na].to_vec();
            t.soft_value = points[k].value;
            t.soft_lean
                .copy_from_slice(points[k].trunk_gradient.as_slice());
        }
        Ok(())
    }

    /// Under [`PriorView::Actor`] (and the IK prior), solves every env's prior from its actor
    /// observation `obs.actor` — roll, pitch and `q − q_nom` as the actor sees them (noise,
    /// latency) through [`estimated_trunk_in_proj`] — against the planner's reference in
    /// {Proj}, warm-started from the last prior; the next action is mapped on it. Nothing
    /// otherwise.
    pub(super) fn update_actor_prior(&mut self, obs: &Observations) -> Result<()> {
        if self.cfg.ik_prior_view != PriorView::Actor
            || self.cfg.arm_action != ArmAction::IkResidual
        {
            return Ok(());
        }
        let Some(sf) = &self.soft else {
            return Ok(());
        };
        let started = std::time::Instant::now();
        let layout = &self.actor_layout;
        let missing = |name: &str| Error::InvalidArgument {
            what: "env.ik_prior_view".into(),
            message: format!("\"actor\" needs the actor item '{name}'"),
        };
        let rp = item_range(layout, "roll_pitch").ok_or_else(|| missing("roll_pitch"))?;
        let jp = item_range(layout, "joint_pos").ok_or_else(|| missing("joint_pos"))?;
        let da = self.spec.actor_obs;
        let q_nom = &self.action_map.q_nominal;
        let robot = self.sim.robot();
        let (n, na) = (self.tasks.len(), self.arm.len());
        let mut trunks = Vec::with_capacity(n);
        let mut targets = Vec::with_capacity(n);
        let mut q = Vec::with_capacity(n * na);
        for (i, t) in self.tasks.iter().enumerate() {
            let row = &obs.actor[i * da..(i + 1) * da];
            let joints: Vec<Real> = row[jp.clone()]
                .iter()
                .zip(q_nom)
                .map(|(d, q0)| *d as Real + q0)
                .collect();
            let (roll, pitch) = (row[rp.start] as Real, row[rp.start + 1] as Real);
            trunks.push(estimated_trunk_in_proj(robot, roll, pitch, &joints));
            targets.push(t.trajectory.pose(t.trajectory_t));
            if t.q_prior.len() == na {
                q.extend(&t.q_prior);
            } else {
                let r = self.sim.readout(i);
                q.extend(self.arm.iter().map(|&j| r.q[j]));
            }
        }
        sf.evaluate_with_lean(&trunks, &targets, &mut q)?;
        for (i, t) in self.tasks.iter_mut().enumerate() {
            t.q_prior = q[i * na..(i + 1) * na].to_vec();
        }
        self.times.soft += started.elapsed().as_secs_f64();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use crate::rl::VecEnv;
    use crate::task::{ArmAction, LocoManip, LocoManipConfig, PriorView};

    fn cfg(noise: bool) -> LocoManipConfig {
        let mut c = LocoManipConfig {
            arm_action: ArmAction::IkResidual,
            ik_prior_view: PriorView::Actor,
            ..LocoManipConfig::default()
        };
        c.sim.randomization.enabled = false;
        c.sim.perturbation.enabled = false;
        c.noise.enabled = noise;
        c.latency_steps = [0, 0];
        c
    }

    /// The median and largest difference \[rad\] between the prior from the actor's view and
    /// the privileged minimiser over `steps` zero-action steps of 4 envs.
    fn prior_gap(noise: bool, steps: usize) -> (f64, f64) {
        let mut env = LocoManip::new(cfg(noise), 4).unwrap();
        env.reset(11).unwrap();
        let zeros = vec![0.0; 4 * env.spec().actions];
        let mut gaps = Vec::new();
        for _ in 0..steps {
            env.step(&zeros).unwrap();
            for t in &env.tasks {
                for (a, b) in t.q_prior.iter().zip(&t.q_soft) {
                    gaps.push((a - b).abs());
                }
            }
        }
        gaps.sort_by(|a, b| a.total_cmp(b));
        (gaps[gaps.len() / 2], gaps[gaps.len() - 1])
    }

    #[test]
    fn the_actors_prior_is_the_privileged_one_without_noise_and_moves_with_the_noise() {
        // Without noise or latency the actor sees the exact roll, pitch and joints; only the
        // leg-kinematics height differs from the simulator's (the feet sink a little into the
        // ground, or lift), so the two priors nearly agree.
        let (exact_median, exact_max) = prior_gap(false, 20);
        assert!(exact_max < 0.05, "{exact_max}");
        // With Table I's noise (roll and pitch σ = 0.05 rad, joints 0.01 rad) the actor's prior
        // moves with its readings: here by a median 0.13 rad, near the arm's singular
        // configurations by over 1 rad (a deployed robot would filter its attitude).
        let (noisy_median, _) = prior_gap(true, 20);
        assert!(
            noisy_median > 20.0 * exact_median.max(1e-4),
            "noisy {noisy_median} vs exact {exact_median}"
        );
    }

    #[test]
    fn the_actors_view_without_the_ik_prior_is_refused() {
        let c = LocoManipConfig {
            arm_action: ArmAction::JointOffset,
            ..cfg(false)
        };
        let e = LocoManip::new(c, 1).err().unwrap().to_string();
        assert!(
            e.contains("env.ik_prior_view") && e.contains("ik_residual"),
            "{e}"
        );
    }
}
