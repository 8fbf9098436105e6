//! The planner and FS stage of a control step: every env's world-frame EE reference from its
//! trajectory through the current {Proj}, `FS` by Algorithm 1 warm-started from the last
//! `^{ideal}q`, and (where a soft option is on) `F_soft`, its trunk gradient and minimiser.

use super::env::LocoManip;
use super::planner::proj_frame;
use crate::error::Result;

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
        let mut q_ideal = Vec::with_capacity(n * 6);
        let mut q_real = Vec::with_capacity(n * 6);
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
            t.q_ideal.copy_from_slice(&q_ideal[k * 6..(k + 1) * 6]);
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
        let n = ids.len();
        let mut trunks = Vec::with_capacity(n);
        let mut targets = Vec::with_capacity(n);
        let mut q_soft = Vec::with_capacity(n * 6);
        for &i in ids {
            let (r, t) = (self.sim.readout(i), &self.tasks[i]);
            trunks.push(r.trunk_pose);
            targets.push(t.ee_target);
            if t.q_soft.len() == 6 {
                q_soft.extend(&t.q_soft);
            } else {
                q_soft.extend(self.arm.iter().map(|&j| r.q[j]));
            }
        }
        let points = sf.evaluate_with_lean(&trunks, &targets, &mut q_soft)?;
        for (k, &i) in ids.iter().enumerate() {
            let t = &mut self.tasks[i];
            t.q_soft = q_soft[k * 6..(k + 1) * 6].to_vec();
            t.soft_value = points[k].value;
            t.soft_lean
                .copy_from_slice(points[k].trunk_gradient.as_slice());
        }
        Ok(())
    }
}
