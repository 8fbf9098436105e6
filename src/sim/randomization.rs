//! Domain randomization (per-world physical parameters) and perturbations (pushes and random
//! external wrenches), sampled from a per-world seeded RNG so results do not depend on threads.

use super::robot::{BodyClass, SimRobot};
use crate::math::{Real, Vec3};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// A closed interval `[lo, hi]` sampled uniformly.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Range(pub Real, pub Real);

impl From<Range> for [Real; 2] {
    fn from(r: Range) -> Self {
        [r.0, r.1]
    }
}

impl Range {
    /// Uniform sample (returns `lo` when `hi ≤ lo`).
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> Real {
        if self.1 > self.0 {
            rng.random_range(self.0..=self.1)
        } else {
            self.0
        }
    }
}

/// What is randomized per world at each reset. Defaults follow legged_gym's ranges where it
/// has one; set `enabled = false` for the nominal robot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RandomizationOptions {
    /// Master switch (default true).
    pub enabled: bool,
    /// Trunk mass scale (default [0.85, 1.15]).
    pub trunk_mass_scale: Range,
    /// Leg link mass scale (default [0.9, 1.1]).
    pub leg_mass_scale: Range,
    /// Arm link mass scale, one draw per arm body (default [0.8, 1.2]).
    pub arm_mass_scale: Range,
    /// Ground friction coefficient (default [0.5, 1.25]).
    pub friction: Range,
    /// Motor strength scale on every PD torque (default [0.9, 1.1]).
    pub motor_strength: Range,
}

impl Default for RandomizationOptions {
    fn default() -> Self {
        RandomizationOptions {
            enabled: true,
            trunk_mass_scale: Range(0.85, 1.15),
            leg_mass_scale: Range(0.9, 1.1),
            arm_mass_scale: Range(0.8, 1.2),
            friction: Range(0.5, 1.25),
            motor_strength: Range(0.9, 1.1),
        }
    }
}

impl RandomizationOptions {
    /// No randomization: nominal masses, the nominal friction, full motor strength.
    pub fn disabled() -> Self {
        RandomizationOptions {
            enabled: false,
            ..Default::default()
        }
    }
}

/// The physical parameters one world was built with (the critic may observe them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvParams {
    /// Mass scale of every body (trunk first), in [`SimRobot::bodies`] order.
    pub mass_scale: Vec<Real>,
    /// Ground friction coefficient.
    pub friction: Real,
    /// Motor strength scale.
    pub motor_strength: Real,
}

impl EnvParams {
    /// The nominal parameters.
    pub fn nominal(robot: &SimRobot, friction: Real) -> Self {
        EnvParams {
            mass_scale: vec![1.0; robot.bodies.len()],
            friction,
            motor_strength: 1.0,
        }
    }

    /// A draw from `options` (nominal when disabled).
    pub fn sample<R: Rng + ?Sized>(
        robot: &SimRobot,
        options: &RandomizationOptions,
        nominal_friction: Real,
        rng: &mut R,
    ) -> Self {
        if !options.enabled {
            return EnvParams::nominal(robot, nominal_friction);
        }
        let leg = options.leg_mass_scale.sample(rng);
        let mass_scale = robot
            .bodies
            .iter()
            .map(|b| match b.class {
                BodyClass::Trunk => options.trunk_mass_scale.sample(rng),
                BodyClass::Leg => leg,
                BodyClass::Arm => options.arm_mass_scale.sample(rng),
            })
            .collect();
        EnvParams {
            mass_scale,
            friction: options.friction.sample(rng),
            motor_strength: options.motor_strength.sample(rng),
        }
    }
}

/// Pushes and random wrenches. Forces are world-frame, held between resamples.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerturbationOptions {
    /// Master switch (default true).
    pub enabled: bool,
    /// Seconds between trunk pushes (default 8; legged_gym uses 15).
    pub push_interval_s: Real,
    /// Largest horizontal velocity change of a push [m/s] (default 0.5). A push is applied as
    /// the force `m Δv / T_control` over one control step, so it shows in the disturbance.
    pub push_max_dv: Real,
    /// Seconds between resamples of the external wrenches, drawn per world (default [2, 5]).
    pub wrench_interval_s: Range,
    /// Largest force at the EE \[N\] (default 10).
    pub ee_force_max: Real,
    /// Largest torque at the EE [N·m] (default 1).
    pub ee_torque_max: Real,
    /// Largest force at the trunk \[N\] (default 20).
    pub trunk_force_max: Real,
    /// Largest torque at the trunk [N·m] (default 4).
    pub trunk_torque_max: Real,
}

impl Default for PerturbationOptions {
    fn default() -> Self {
        PerturbationOptions {
            enabled: true,
            push_interval_s: 8.0,
            push_max_dv: 0.5,
            wrench_interval_s: Range(2.0, 5.0),
            ee_force_max: 10.0,
            ee_torque_max: 1.0,
            trunk_force_max: 20.0,
            trunk_torque_max: 4.0,
        }
    }
}

impl PerturbationOptions {
    /// No pushes, no wrenches.
    pub fn disabled() -> Self {
        PerturbationOptions {
            enabled: false,
            ..Default::default()
        }
    }
}

/// External wrenches acting on one world during a control step (world frame, at the trunk
/// frame origin and at the EE frame origin).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Disturbance {
    /// Force on the trunk \[N\] (random wrench plus any push).
    pub trunk_force: Vec3,
    /// Torque on the trunk [N·m].
    pub trunk_torque: Vec3,
    /// Force at the EE \[N\].
    pub ee_force: Vec3,
    /// Torque at the EE [N·m].
    pub ee_torque: Vec3,
}

impl Disturbance {
    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        [
            self.trunk_force,
            self.trunk_torque,
            self.ee_force,
            self.ee_torque,
        ]
        .iter()
        .all(|v| v.iter().all(|x| x.is_finite()))
    }
}

/// The per-world perturbation process: timers and the currently held random wrench.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PerturbationState {
    /// Held random wrench (no push).
    pub wrench: Disturbance,
    /// Seconds until the next wrench resample.
    pub until_wrench: Real,
    /// Seconds until the next push.
    pub until_push: Real,
}

/// A vector uniform in the ball of radius `r`.
pub fn sample_in_ball<R: Rng + ?Sized>(rng: &mut R, r: Real) -> Vec3 {
    if r <= 0.0 {
        return Vec3::zeros();
    }
    loop {
        let v = Vec3::new(
            rng.random_range(-1.0..=1.0),
            rng.random_range(-1.0..=1.0),
            rng.random_range(-1.0..=1.0),
        );
        if v.norm_squared() <= 1.0 {
            return v * r;
        }
    }
}

impl PerturbationState {
    /// A fresh process (timers drawn, wrench sampled).
    pub fn new<R: Rng + ?Sized>(options: &PerturbationOptions, rng: &mut R) -> Self {
        let mut s = PerturbationState::default();
        if options.enabled {
            s.resample_wrench(options, rng);
            s.until_push = options.push_interval_s;
        }
        s
    }

    fn resample_wrench<R: Rng + ?Sized>(&mut self, o: &PerturbationOptions, rng: &mut R) {
        self.wrench = Disturbance {
            trunk_force: sample_in_ball(rng, o.trunk_force_max),
            trunk_torque: sample_in_ball(rng, o.trunk_torque_max),
            ee_force: sample_in_ball(rng, o.ee_force_max),
            ee_torque: sample_in_ball(rng, o.ee_torque_max),
        };
        self.until_wrench = o.wrench_interval_s.sample(rng);
    }

    /// Advances the timers by one control step of `dt` seconds and returns the disturbance for
    /// that step; `total_mass` scales a push into a force.
    pub fn advance<R: Rng + ?Sized>(
        &mut self,
        o: &PerturbationOptions,
        dt: Real,
        total_mass: Real,
        rng: &mut R,
    ) -> Disturbance {
        if !o.enabled {
            return Disturbance::default();
        }
        self.until_wrench -= dt;
        if self.until_wrench <= 0.0 {
            self.resample_wrench(o, rng);
        }
        let mut d = self.wrench;
        self.until_push -= dt;
        if self.until_push <= 0.0 && o.push_interval_s > 0.0 {
            self.until_push += o.push_interval_s;
            let a = rng.random_range(0.0..std::f64::consts::TAU);
            let dv = rng.random_range(0.0..=o.push_max_dv);
            d.trunk_force += Vec3::new(a.cos(), a.sin(), 0.0) * (total_mass * dv / dt);
        }
        d
    }
}
