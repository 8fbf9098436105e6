//! Simulator settings with documented defaults (TOML/serde, unknown fields rejected).

use crate::math::Real;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// PD gains of one joint: `τ = clamp(s·(Kp (q* − q) − Kd q̇), ±τ_max)`, `s` the motor strength.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// Stiffness [N·m/rad].
    pub kp: Real,
    /// Damping [N·m·s/rad].
    pub kd: Real,
}

/// Joint PD gains: one pair for the legs, one for the arm, per-joint overrides by name.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PdOptions {
    /// Leg joints (default Kp 80, Kd 2: the stance the rapier prototype held).
    pub leg: Gains,
    /// Arm joints (default Kp 40, Kd 1).
    pub arm: Gains,
    /// Per-joint overrides, keyed by joint name.
    pub overrides: BTreeMap<String, Gains>,
    /// Torque limits are the model's effort limits times this (default 1).
    pub effort_scale: Real,
    /// Adds the arm's gravity torque to each arm joint's PD torque (default true), as the Z1's
    /// own joint controller does: `τ_ff,k = −a_kᵀ Σ_{b below k} (c_b − p_k) × m_b g`, with the
    /// model's (not the randomized) masses and the current link poses, before the torque
    /// limit. Without it Kp 40 lets the arm sag: an arm commanded to exact IK solutions ends a
    /// median 0.16 m from its targets (`examples/ik_oracle`).
    pub arm_gravity_compensation: bool,
}

impl Default for PdOptions {
    fn default() -> Self {
        PdOptions {
            leg: Gains { kp: 80.0, kd: 2.0 },
            arm: Gains { kp: 40.0, kd: 1.0 },
            overrides: BTreeMap::new(),
            effort_scale: 1.0,
            arm_gravity_compensation: true,
        }
    }
}

/// Thresholds past which a world counts as exploded and is reset.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExplosionLimits {
    /// Largest trunk linear speed [m/s] (default 30).
    pub max_linear_speed: Real,
    /// Largest trunk angular speed [rad/s] (default 60).
    pub max_angular_speed: Real,
    /// Largest joint speed [rad/s] (default 200).
    pub max_joint_speed: Real,
    /// Largest distance of the trunk from its reset position [m] (default 1000).
    pub max_distance: Real,
}

impl Default for ExplosionLimits {
    fn default() -> Self {
        ExplosionLimits {
            max_linear_speed: 30.0,
            max_angular_speed: 60.0,
            max_joint_speed: 200.0,
            max_distance: 1000.0,
        }
    }
}

/// Physics settings of every world.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimOptions {
    /// Physics substep \[s\] (default 0.005).
    pub dt: Real,
    /// Substeps per control step (default 4: 50 Hz control).
    pub decimation: usize,
    /// rapier `num_solver_iterations` (default 1; the expensive knob for multibodies).
    pub solver_iterations: usize,
    /// rapier `num_internal_pgs_iterations` (default 4; cheap, and needed for a clean stance).
    pub pgs_iterations: usize,
    /// Rotor inertia added on every actuated DoF [kg·m²] (default 0.01; steadies the explicit
    /// PD on the light wrist links).
    pub armature: Real,
    /// Gravity magnitude along −z [m/s²] (default 9.81).
    pub gravity: Real,
    /// Whether the world has the ground plane (default true; false for free-fall checks).
    pub ground: bool,
    /// Nominal ground friction coefficient (default 1.0; randomized per world when enabled).
    pub ground_friction: Real,
    /// Joint PD drive.
    pub pd: PdOptions,
    /// Divergence detection.
    pub explosion: ExplosionLimits,
    /// Penetration depth [m] above which a contact point counts as a collision (default 0:
    /// any penetrating point; speculative contacts at positive distance never count).
    pub collision_depth: Real,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            dt: 0.005,
            decimation: 4,
            solver_iterations: 1,
            pgs_iterations: 4,
            armature: 0.01,
            gravity: 9.81,
            ground: true,
            ground_friction: 1.0,
            pd: PdOptions::default(),
            explosion: ExplosionLimits::default(),
            collision_depth: 0.0,
        }
    }
}

impl SimOptions {
    /// Control period `dt · decimation` \[s\].
    pub fn control_dt(&self) -> Real {
        self.dt * self.decimation as Real
    }

    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> crate::Result<()> {
        let bad = |m: &str| {
            Err(crate::Error::InvalidArgument {
                what: "sim options".into(),
                message: m.into(),
            })
        };
        if !(self.dt > 0.0 && self.dt.is_finite()) {
            return bad(&format!("dt must be positive, got {}", self.dt));
        }
        if self.decimation == 0 {
            return bad("decimation must be at least 1");
        }
        if self.solver_iterations == 0 {
            return bad("solver_iterations must be at least 1");
        }
        if self.armature < 0.0 {
            return bad("armature must be non-negative");
        }
        if self.ground_friction < 0.0 {
            return bad("ground_friction must be non-negative");
        }
        Ok(())
    }
}
