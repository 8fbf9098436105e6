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

/// How the PD torque of a joint enters rapier's dynamics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PdIntegration {
    /// The torque `clamp(Kp (q* − q) − Kd q̇ + τ_ff, ±τ_max)` from the state at the start of
    /// each substep, applied as an external torque pair and held over the substep. Stable only
    /// while `Kd·dt / I` and `Kp·dt² / I` stay small on the lightest link (5 ms substeps for
    /// the Z1 wrist at the default gains).
    Explicit,
    /// Backward Euler inside rapier's multibody solve (the default): `Kp` becomes a joint
    /// spring with rest `q*` and `Kd` a joint damping, both put on the mass-matrix diagonal
    /// (`dt² Kp`, `dt Kd`), so the applied torque is `Kp (q* − q⁺) − Kd q̇⁺ + τ_ff` at the *end*
    /// of each rapier step — as PhysX's implicit joint drives (Isaac Gym / Isaac Lab
    /// `stiffness`/`damping` actuators) do; legged_gym's own PD is explicit. It stays stable at
    /// any step size and gain. A joint whose explicit PD torque at the start of the
    /// control substep reaches `τ_max` is driven explicitly with the clamped torque for that
    /// substep, so the effort limit keeps its meaning; within one substep the implicit torque
    /// can move past the limit by what the state changes in that substep. The readout reports
    /// the spring-damper torque at the end of the last rapier substep (the one applied there;
    /// with `solver_iterations > 1` earlier substeps applied others).
    #[default]
    Implicit,
}

/// How the robot's joints are grouped into rapier multibodies (reduced coordinates).
///
/// rapier rebuilds each multibody's dense mass matrix (`Σ JᵢᵀMᵢJᵢ` over its links, with the
/// Coriolis terms) and factors it at every step. Measured (`perf`, 2026-12-16), that work is
/// mostly a fixed cost per link (small dynamic-size products and their allocations) rather
/// than the DoF² the dense algebra suggests, so splitting the robot saves less than the
/// DoF count promises: `cargo bench --bench sim`, 256 worlds on 2 threads, 10 ms × 2, this
/// machine: whole 1.94k control steps/s, legs 2.48k (1.28×).
///
/// The split has a price in fidelity: a mount's fixed joint is solved by rapier's iterative
/// constraint solver, so it gives under load where the single multibody is exact — in the
/// stance about 1e-3 rad at the hips, under the bench's sinusoids up to 0.02 rad and 4 mm,
/// with domain randomization and pushes spikes to 0.05 rad and 1.2 cm
/// ([`super::World::mount_residual`], `leg_mounts_keep_the_model_mass_and_hold_to_the_trunk`).
/// More PGS iterations shrink the spikes only slowly (16: 0.024 rad, 1.5 mm, same speed).
/// Learning (300 iterations of `configs/aac_pfg.toml`, `pfg eval --targets 1000 --commands
/// 200`; docs/simulator.md): with 4 PGS iterations the policy learned to fall (779 of 1000
/// targets against 34 and 56 for `Whole`, seeds 1 and 2); with 16, 139 and 43 — one seed
/// inside `Whole`'s figures, one not — at 1.32× less simulation time. The split's foot-slip
/// penalty is about twice `Whole`'s from the first iteration on (cause not pinned down). So
/// the default stays [`Articulation::Whole`], and the split variants are experimental; if you
/// try `Legs`, set `pgs_iterations = 16`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Articulation {
    /// One multibody: the free-floating trunk with every limb below it (the default). Every
    /// joint is exact; nothing is solved iteratively but contacts and limits.
    #[default]
    Whole,
    /// Each leg in its own multibody on a mount (as [`Articulation::Limbs`]); the arm stays in
    /// the trunk's multibody, so the end-effector's kinematics stay exact in rapier (EE vs the
    /// readout's kinematics within 1e-6).
    Legs,
    /// The trunk is a plain rigid body, and each limb (the joints from one trunk joint down:
    /// each leg, the arm) is its own multibody rooted at a small *mount* body that a fixed
    /// impulse joint holds to the trunk at the limb's first joint frame. The mounts' mass is
    /// taken out of the trunk ([`crate::kinematics::Inertial::without`]), so the rigid
    /// composite has the model's mass, centre of mass and inertia exactly. With the arm on a
    /// mount the EE is off the readout's kinematics by up to 1e-3 (10 ms × 2; 6e-5 with 8 PGS
    /// iterations), past the 1e-4 that `tests/sim.rs` holds the default to.
    Limbs,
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
    /// Explicit or implicit (default) PD, see [`PdIntegration`].
    pub integration: PdIntegration,
}

impl Default for PdOptions {
    fn default() -> Self {
        PdOptions {
            leg: Gains { kp: 80.0, kd: 2.0 },
            arm: Gains { kp: 40.0, kd: 1.0 },
            overrides: BTreeMap::new(),
            effort_scale: 1.0,
            arm_gravity_compensation: true,
            integration: PdIntegration::Implicit,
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
    /// Largest distance of the trunk from its reset position \[m\] (default 1000).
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
///
/// # Why these defaults
/// Two 10 ms rapier steps per 50 Hz control step with the PD inside the solve
/// ([`PdIntegration::Implicit`]). rapier rebuilds and factors the multibody's dense 24×24 mass
/// matrix once per step — about half of a step's time — so the step count sets the speed: the
/// earlier settings ([`SimOptions::reference`]: explicit PD, 5 ms × 4) take four. The
/// explicit PD is unstable at one 20 ms step (`explicit_pd_is_what_needs_the_short_substeps`
/// in `tests/sim.rs`) and at 10 ms holds the default gains but not stiffer ones (arm Kp 300
/// keeps oscillating, `stiff_arm_gains_settle_only_with_the_implicit_drive`); the implicit
/// drive is stable at any step and gain.
/// Splitting the legs into multibodies of their own ([`Articulation::Legs`]) is 1.28×
/// faster at these steps but lets the hips give under load (see [`Articulation`]); one 20 ms
/// step with the legs split (~2× the defaults in `examples/sim_settings`) fails the PD step
/// response against the finely integrated reference (0.087 vs 0.127 rad at 0.2 s, tolerance
/// 0.03) and the gravity feedforward's hold of the arm (0.040 rad in 1 s, tolerance 0.03).
/// One 20 ms step would be faster still, but a policy trained on it learned slower
/// (`examples/sim_settings` and docs/simulator.md list the candidates with their speed, fidelity
/// scenarios and learning results). What was checked to stay the same (`tests/sim.rs`): the
/// 10 s stance (height within 1 cm, Σ foot force within 5 % of m·g), the PD step response, free
/// fall, EE kinematics against rapier's links, determinism for any thread count, the drop and
/// push outcomes of [`super::checks`] against the reference settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimOptions {
    /// Physics step \[s\] (default 0.01).
    pub dt: Real,
    /// Physics steps per control step (default 2: 50 Hz control).
    pub decimation: usize,
    /// rapier `num_solver_iterations` (default 1): rapier's internal substeps per physics step,
    /// each rebuilding the multibody mass matrix (as costly as a physics step, less the
    /// collision detection).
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
    /// Distance within which rapier creates speculative contacts \[m\] (rapier's
    /// `normalized_prediction_distance`; default 0.02, rapier's own). Longer steps need more:
    /// at one 20 ms step per control step, 2 cm let shanks reach the ground between collision
    /// detections (random actions: 114 terminations against the reference's 88), 10 cm
    /// restored the reference's termination count (`examples/sim_settings`).
    pub contact_prediction: Real,
    /// rapier's soft-CCD prediction distance of the leg links (thighs, shanks and feet) \[m\]
    /// (default 0: off). Soft CCD adds predictive contacts along a body's motion over the
    /// coming step (up to this distance), only for the bodies that have it, where
    /// `contact_prediction` enlarges every pair. Measured as the candidate for one 20 ms step
    /// (`examples/sim_settings`, 2026-12-16): it does not do what 10 cm of
    /// `contact_prediction` does — random-action terminations 123 (5 cm) and 125 (10 cm)
    /// against 121 without it and 89 with the wide prediction — at 82–92 % of the plain
    /// 20 ms step's speed.
    pub leg_soft_ccd: Real,
    /// How the joints are grouped into multibodies (default [`Articulation::Whole`]; see
    /// [`Articulation`] for the split's speed and its price).
    pub articulation: Articulation,
    /// Joint PD drive.
    pub pd: PdOptions,
    /// Divergence detection.
    pub explosion: ExplosionLimits,
    /// Penetration depth \[m\] above which a contact point counts as a collision (default 0:
    /// any penetrating point; speculative contacts at positive distance never count).
    pub collision_depth: Real,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            dt: 0.01,
            decimation: 2,
            solver_iterations: 1,
            pgs_iterations: 4,
            armature: 0.01,
            contact_prediction: 0.02,
            leg_soft_ccd: 0.0,
            gravity: 9.81,
            ground: true,
            ground_friction: 1.0,
            articulation: Articulation::Whole,
            pd: PdOptions::default(),
            explosion: ExplosionLimits::default(),
            collision_depth: 0.0,
        }
    }
}

impl SimOptions {
    /// The settings every simulator figure before the implicit drive was measured with: explicit
    /// PD, 5 ms × 4 substeps, 1 solver iteration, 4 PGS iterations. The fidelity checks compare
    /// the defaults against these.
    pub fn reference() -> Self {
        SimOptions {
            dt: 0.005,
            decimation: 4,
            solver_iterations: 1,
            pgs_iterations: 4,
            contact_prediction: 0.02,
            articulation: Articulation::Whole,
            pd: PdOptions {
                integration: PdIntegration::Explicit,
                ..PdOptions::default()
            },
            ..SimOptions::default()
        }
    }

    /// Control period `dt · decimation` \[s\].
    pub fn control_dt(&self) -> Real {
        self.dt * self.decimation as Real
    }

    /// Checks ranges; the error names the field (`sim.dt = 0: outside (0, 0.1]`).
    pub fn validate(&self) -> crate::Result<()> {
        let mut c = crate::ranges::Checker::new();
        self.check(&mut c, "sim");
        c.finish("sim options")
    }

    /// The range of every numeric field, with `at` the options' path in the configuration
    /// (see [`crate::ranges`]).
    pub fn check(&self, c: &mut crate::ranges::Checker, at: &str) {
        use crate::ranges::Interval as I;
        let f = |name: &str| format!("{at}.{name}");
        c.real(&f("dt"), self.dt, I::open_closed(0.0, 0.1));
        c.int(
            &f("decimation"),
            self.decimation as u64,
            I::closed(1.0, 1000.0),
        );
        c.int(
            &f("solver_iterations"),
            self.solver_iterations as u64,
            I::closed(1.0, 1000.0),
        );
        c.int(
            &f("pgs_iterations"),
            self.pgs_iterations as u64,
            I::closed(1.0, 1000.0),
        );
        c.real(&f("armature"), self.armature, I::NON_NEGATIVE);
        c.real(&f("gravity"), self.gravity, I::NON_NEGATIVE);
        c.real(&f("ground_friction"), self.ground_friction, I::NON_NEGATIVE);
        c.real(
            &f("contact_prediction"),
            self.contact_prediction,
            I::NON_NEGATIVE,
        );
        c.real(&f("leg_soft_ccd"), self.leg_soft_ccd, I::NON_NEGATIVE);
        c.real(&f("collision_depth"), self.collision_depth, I::NON_NEGATIVE);
        c.real(&f("pd.effort_scale"), self.pd.effort_scale, I::POSITIVE);
        for (name, g) in [("leg", &self.pd.leg), ("arm", &self.pd.arm)]
            .into_iter()
            .chain(self.pd.overrides.iter().map(|(k, g)| (k.as_str(), g)))
        {
            let group = if name == "leg" || name == "arm" {
                format!("pd.{name}")
            } else {
                format!("pd.overrides.{name}")
            };
            c.real(&f(&format!("{group}.kp")), g.kp, I::NON_NEGATIVE);
            c.real(&f(&format!("{group}.kd")), g.kd, I::NON_NEGATIVE);
        }
        let e = &self.explosion;
        c.real(
            &f("explosion.max_linear_speed"),
            e.max_linear_speed,
            I::POSITIVE,
        );
        c.real(
            &f("explosion.max_angular_speed"),
            e.max_angular_speed,
            I::POSITIVE,
        );
        c.real(
            &f("explosion.max_joint_speed"),
            e.max_joint_speed,
            I::POSITIVE,
        );
        c.real(&f("explosion.max_distance"), e.max_distance, I::POSITIVE);
    }
}
