//! The command planner of the paper (Sec. III-D): end-effector reference trajectories as cubic
//! polynomials on SE(3) in the body-projected frame {Proj}.
//!
//! `{Proj}` is the trunk frame projected onto the ground: origin on the ground under the trunk
//! origin, yaw aligned with the trunk, roll and pitch zero ([`proj_frame`]). A trajectory runs
//! from `T_init` (the EE pose in {Proj} when it starts) to `T_end` (position uniform in a ball of
//! radius 1.0 m around the body-frame origin, orientation uniform on SO(3)):
//!
//! ```text
//! T_ref(t) = T_init ⊕ (s(t) ΔT),   ΔT = T_end ⊖ T_init = log(T_init⁻¹ T_end),
//! s(t) = 3 t²/t_total² − 2 t³/t_total³   (s(0) = 0, s(t_total) = 1, ṡ = 0 at both ends)
//! ```
//!
//! and its body twist (in the frame of `T_ref(t)`) is `ṡ(t) ΔT`, since `exp(sΔ)` commutes
//! with `Δ`.

use crate::kinematics::{Chain, se3, so3};
use crate::math::{Pose, Real, Rot3, Twist, Vec3};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// `{Proj}` of a trunk pose: `(x, y, 0)` with the trunk's yaw.
pub fn proj_frame(trunk_world: &Pose) -> Pose {
    let r = trunk_world.rotation.matrix();
    // Yaw of the trunk x axis projected on the ground plane.
    let yaw = r[(1, 0)].atan2(r[(0, 0)]);
    let t = trunk_world.translation.vector;
    Pose::from_parts(
        nalgebra::Translation3::new(t.x, t.y, 0.0),
        Rot3::from_axis_angle(&Vec3::z_axis(), yaw),
    )
}

/// The trunk origin expressed in its own {Proj} frame: `(0, 0, z)`, `z` the trunk height above
/// the ground (the centre of the target ball).
pub fn trunk_origin_in_proj(trunk_world: &Pose) -> Vec3 {
    (proj_frame(trunk_world).inverse() * trunk_world)
        .translation
        .vector
}

/// The cubic time scaling `s(τ) = 3τ² − 2τ³` of `τ = t / t_total` (clamped to `[0, 1]`) and
/// its time derivative `ṡ = (6τ − 6τ²) / t_total` \[1/s\].
pub fn cubic_scaling(t: Real, total: Real) -> (Real, Real) {
    if total <= 0.0 {
        return (1.0, 0.0);
    }
    let tau = (t / total).clamp(0.0, 1.0);
    let s = 3.0 * tau * tau - 2.0 * tau * tau * tau;
    let sd = if (0.0..1.0).contains(&tau) {
        (6.0 * tau - 6.0 * tau * tau) / total
    } else {
        0.0
    };
    (s, sd)
}

/// One reference trajectory in {Proj}.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EeTrajectory {
    /// Start pose `T_init` in {Proj}.
    pub init: Pose,
    /// End pose `T_end` in {Proj}.
    pub end: Pose,
    /// `ΔT = T_end ⊖ T_init` (twist `(ω, v)`).
    pub delta: Twist,
    /// `t_total` \[s\].
    pub duration: Real,
}

impl EeTrajectory {
    /// The trajectory from `init` to `end` in `duration` seconds.
    pub fn new(init: Pose, end: Pose, duration: Real) -> Self {
        EeTrajectory {
            init,
            end,
            delta: se3::ominus(&end, &init),
            duration,
        }
    }

    /// A trajectory that holds `pose`.
    pub fn hold(pose: Pose) -> Self {
        EeTrajectory::new(pose, pose, 0.0)
    }

    /// `T_ref(t)` in {Proj}.
    pub fn pose(&self, t: Real) -> Pose {
        let (s, _) = cubic_scaling(t, self.duration);
        se3::oplus(&self.init, &(self.delta * s))
    }

    /// The planned body twist `ṡ(t) ΔT` (in the frame of `T_ref(t)`), `(ω, v)`.
    pub fn body_twist(&self, t: Real) -> Twist {
        let (_, sd) = cubic_scaling(t, self.duration);
        self.delta * sd
    }

    /// The planned twist in {Proj} axes at the reference point: `Ad_{T_ref} (ṡ ΔT)` with the
    /// linear part taken at the EE origin (rotated body twist).
    pub fn proj_twist(&self, t: Real) -> Twist {
        let b = self.body_twist(t);
        let r = self.pose(t).rotation;
        se3::twist(&(r * se3::angular(&b)), &(r * se3::linear(&b)))
    }
}

/// Where and how trajectories are sampled.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerOptions {
    /// Radius of the target ball around the body-frame origin \[m\] (paper: 1.0).
    pub radius: Real,
    /// Lowest allowed target height above the ground \[m\] (default 0.05; the paper does not
    /// say; targets under the ground are redrawn).
    pub min_height: Real,
    /// `t_total` range \[s\] (default [2, 4]; not given in the paper).
    pub duration_s: [Real; 2],
    /// Hold time at `T_end` before the next trajectory \[s\] (default [0.5, 1.5]).
    pub hold_s: [Real; 2],
    /// Target-distance curriculum length in training iterations (default 0: off, the paper's
    /// distribution from the start). While it runs, each drawn `T_end` is pulled toward
    /// `T_init` by [`toward_init`] with a level growing linearly from `curriculum_start` to 1;
    /// from then on (and outside training: `pfg play`, `pfg eval`) the level is 1. Not in the
    /// paper: at a few million samples most targets of the full distribution are out of reach
    /// and teach the arm little.
    pub curriculum_iterations: usize,
    /// The level at iteration 0 (default 0.25).
    pub curriculum_start: Real,
    /// Where training's `T_end` come from (default [`TargetDistribution::Ball`], the paper's).
    pub targets: TargetDistribution,
    /// Clearance \[m\] the planned EE path of a training target must keep from the ground and
    /// from the trunk's collision boxes (default 0: off, every draw kept, the paper's). Above
    /// zero, [`TargetSampler::sample_for_path`] redraws a target whose path
    /// ([`path_is_clear`]) comes closer, [`MAX_REDRAWS`] draws at most. Not in the paper: a
    /// target behind the trunk or under the ground teaches the arm to push into them.
    pub path_clearance: Real,
}

/// Draws [`TargetSampler::sample_for_path`] makes at most (the first and its redraws); it
/// keeps the last when none of them clears.
pub const MAX_REDRAWS: usize = 100;

/// Points `s = k / PATH_CHECK_SEGMENTS` at which [`path_is_clear`] samples the planned path
/// (the straight segments between them are checked).
pub const PATH_CHECK_SEGMENTS: usize = 16;

/// A box the EE's planned path keeps clear of: its centre pose in the trunk frame and its
/// half extents \[m\] (the trunk's collision boxes, [`TargetSampler::with_trunk_boxes`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObstacleBox {
    /// Box frame in the trunk frame (centre and axes).
    pub pose: Pose,
    /// Half extents along the box axes \[m\].
    pub half_extents: Vec3,
}

/// The collision boxes of the simulated robot's trunk body (body 0, which carries every link
/// fixed to the trunk), in the trunk frame, a convex hull as its bounding box; its other
/// primitives (spheres, cylinders, capsules) are left out.
pub fn trunk_collision_boxes(robot: &crate::sim::SimRobot) -> Vec<ObstacleBox> {
    robot
        .bodies
        .first()
        .map(|trunk| {
            trunk
                .collisions
                .iter()
                .filter_map(|(_, c)| match &c.shape {
                    crate::kinematics::Shape::Box { size } => Some(ObstacleBox {
                        pose: c.origin,
                        half_extents: size * 0.5,
                    }),
                    crate::kinematics::Shape::ConvexHull { points } => {
                        let (center, size) = crate::kinematics::mesh::bounding_box(points);
                        Some(ObstacleBox {
                            pose: c.origin * Pose::translation(center.x, center.y, center.z),
                            half_extents: size * 0.5,
                        })
                    }
                    _ => None,
                })
                .collect()
        })
        .unwrap_or_default()
}

/// Whether the straight segment `a → b` (trunk frame) stays outside `bx` grown by `clearance`
/// along each of its axes: a slab test of the segment against the grown box, in the box frame
/// (`t ∈ [0, 1]` of `a + t (b − a)` clipped by the three slabs `|x_i| ≤ h_i + c`; clear when the
/// interval is empty). The grown box contains the exact `clearance` neighbourhood (whose
/// edges and corners are rounded), so this errs on the side of "not clear" near them.
pub fn segment_clears_box(a: &Vec3, b: &Vec3, bx: &ObstacleBox, clearance: Real) -> bool {
    let inv = bx.pose.inverse();
    let (pa, pb) = (
        inv * nalgebra::Point3::from(*a),
        inv * nalgebra::Point3::from(*b),
    );
    let d = pb - pa;
    let (mut lo, mut hi) = (0.0 as Real, 1.0 as Real);
    for i in 0..3 {
        let e = bx.half_extents[i] + clearance;
        if d[i].abs() < 1e-12 {
            if pa[i].abs() > e {
                return true;
            }
            continue;
        }
        let (t1, t2) = ((-e - pa[i]) / d[i], (e - pa[i]) / d[i]);
        let (t1, t2) = if t1 <= t2 { (t1, t2) } else { (t2, t1) };
        lo = lo.max(t1);
        hi = hi.min(t2);
        if lo > hi {
            return true;
        }
    }
    false
}

/// Whether the planner's EE path from `init` to `end` (both in {Proj}; the path
/// `T_init ⊕ s ΔT`, `s ∈ [0, 1]`, as [`EeTrajectory::pose`] follows it) keeps `clearance`
/// from the ground (`z ≥ clearance` in {Proj} at every sampled point but the start, where
/// the EE already is) and from every box of `boxes` (trunk frame, the trunk at
/// `trunk_in_proj`), checked on the [`PATH_CHECK_SEGMENTS`] straight segments between
/// points of the path.
pub fn path_is_clear(
    init: &Pose,
    end: &Pose,
    trunk_in_proj: &Pose,
    boxes: &[ObstacleBox],
    clearance: Real,
) -> bool {
    let delta = se3::ominus(end, init);
    let to_trunk = trunk_in_proj.inverse();
    let point = |k: usize| {
        let s = k as Real / PATH_CHECK_SEGMENTS as Real;
        let p = se3::oplus(init, &(delta * s)).translation.vector;
        (p, (to_trunk * nalgebra::Point3::from(p)).coords)
    };
    let (_, mut prev) = point(0);
    // A box the EE already is within (grown by the clearance) is not checked: no path from
    // there could keep the clearance.
    let checked: Vec<&ObstacleBox> = boxes
        .iter()
        .filter(|bx| segment_clears_box(&prev, &prev, bx, clearance))
        .collect();
    for k in 1..=PATH_CHECK_SEGMENTS {
        let (in_proj, next) = point(k);
        if in_proj.z < clearance {
            return false;
        }
        if checked
            .iter()
            .any(|bx| !segment_clears_box(&prev, &next, bx, clearance))
        {
            return false;
        }
        prev = next;
    }
    true
}

/// The distribution of the EE targets `T_end` drawn during training.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetDistribution {
    /// The paper's: position uniform in the ball of `radius` around the trunk origin (redrawn
    /// below `min_height`), orientation uniform on SO(3) ([`sample_end_pose`]). Most of these
    /// poses are out of the Z1's reach from a nominal trunk.
    #[default]
    Ball,
    /// The evaluation's: FK of a uniform random arm configuration with the trunk at its
    /// nominal pose, in {Proj} (as [`crate::task::eval::pose_targets`] draws the 5000 targets):
    /// reachable from the nominal stance by construction, though some fold the arm into the
    /// trunk or the ground. Not in the paper (an option of this library).
    ArmFk,
}

/// Draws training's `T_end` in {Proj} from a [`TargetDistribution`].
#[derive(Clone, Debug)]
pub struct TargetSampler {
    distribution: TargetDistribution,
    chain: Chain,
    /// Arm base in the trunk frame.
    mount: Pose,
    /// The nominal trunk pose in its own {Proj} (its height and tilt).
    nominal_in_proj: Pose,
    /// What a target's path keeps clear of besides the ground (trunk frame).
    boxes: Vec<ObstacleBox>,
}

impl TargetSampler {
    /// A sampler for `distribution`, with the arm `chain` mounted at `mount` (trunk frame) on
    /// a trunk whose nominal world pose is `nominal_trunk`.
    pub fn new(
        distribution: TargetDistribution,
        chain: &Chain,
        mount: &Pose,
        nominal_trunk: &Pose,
    ) -> TargetSampler {
        TargetSampler {
            distribution,
            chain: chain.clone(),
            mount: *mount,
            nominal_in_proj: proj_frame(nominal_trunk).inverse() * nominal_trunk,
            boxes: Vec::new(),
        }
    }

    /// The same sampler whose [`Self::sample_for_path`] also keeps paths clear of `boxes`
    /// (trunk frame; e.g. [`trunk_collision_boxes`] of the simulated robot).
    pub fn with_trunk_boxes(mut self, boxes: Vec<ObstacleBox>) -> Self {
        self.boxes = boxes;
        self
    }

    /// The `T_end` in {Proj} of a trajectory that starts at `init` ({Proj}) with the trunk at
    /// `trunk_world`, at target-curriculum `level`: a [`Self::sample`] pulled toward `init` by
    /// [`toward_init`]. Drawn once where `options.path_clearance` is 0 (the same draws as
    /// without this check), else redrawn while the path to the pulled pose is not clear
    /// ([`path_is_clear`] against the ground and the trunk boxes), [`MAX_REDRAWS`] draws at
    /// most; if none clears, the last is kept (the episode then gets a hard target rather
    /// than none).
    pub fn sample_for_path<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        init: &Pose,
        trunk_world: &Pose,
        options: &PlannerOptions,
        level: Real,
    ) -> Pose {
        let mut draw = || toward_init(init, &self.sample(rng, trunk_world, options), level);
        let c = options.path_clearance;
        // A NaN clearance (refused by the config checks) also means off.
        if c.is_nan() || c <= 0.0 {
            return draw();
        }
        let trunk_in_proj = proj_frame(trunk_world).inverse() * trunk_world;
        let mut end = draw();
        for _ in 1..MAX_REDRAWS {
            if path_is_clear(init, &end, &trunk_in_proj, &self.boxes, c) {
                break;
            }
            end = draw();
        }
        end
    }

    /// One `T_end` in {Proj} for a trunk at `trunk_world` (the ball is centred on it; the
    /// arm-FK targets sit on the nominal trunk, as the evaluation's do).
    pub fn sample<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        trunk_world: &Pose,
        options: &PlannerOptions,
    ) -> Pose {
        match self.distribution {
            TargetDistribution::Ball => {
                sample_end_pose(rng, &trunk_origin_in_proj(trunk_world), options)
            }
            TargetDistribution::ArmFk => {
                let q = self.chain.sample_uniform(rng);
                self.nominal_in_proj * self.mount * self.chain.forward_unchecked(&q)
            }
        }
    }
}

impl Default for PlannerOptions {
    fn default() -> Self {
        PlannerOptions {
            radius: 1.0,
            min_height: 0.05,
            duration_s: [2.0, 4.0],
            hold_s: [0.5, 1.5],
            curriculum_iterations: 0,
            curriculum_start: 0.25,
            targets: TargetDistribution::Ball,
            path_clearance: 0.0,
        }
    }
}

/// A rotation uniform on SO(3) (Shoemake's method: a uniform unit quaternion).
pub fn uniform_rotation<R: Rng + ?Sized>(rng: &mut R) -> Rot3 {
    let (u1, u2, u3): (Real, Real, Real) = (rng.random(), rng.random(), rng.random());
    let tau = std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let q = nalgebra::Quaternion::new(
        b * (tau * u3).cos(),
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
    );
    nalgebra::UnitQuaternion::from_quaternion(q).to_rotation_matrix()
}

/// `T_end` in {Proj}: position uniform in the ball of `options.radius` around `body_origin`
/// (the trunk origin in {Proj}), redrawn below `min_height`; orientation uniform on SO(3).
pub fn sample_end_pose<R: Rng + ?Sized>(
    rng: &mut R,
    body_origin: &Vec3,
    options: &PlannerOptions,
) -> Pose {
    let r = options.radius.max(0.0);
    let mut p = *body_origin;
    for _ in 0..1000 {
        let v = Vec3::new(
            rng.random_range(-1.0..=1.0),
            rng.random_range(-1.0..=1.0),
            rng.random_range(-1.0..=1.0),
        );
        if v.norm_squared() > 1.0 {
            continue;
        }
        let c = body_origin + v * r;
        if c.z >= options.min_height {
            p = c;
            break;
        }
    }
    Pose::from_parts(nalgebra::Translation3::from(p), uniform_rotation(rng))
}

/// The curriculum's pull of a drawn target toward the trajectory's start: position
/// `p = p_init + λ (p_end − p_init)`, rotation `R = R_init exp(λ log(R_initᵀ R_end))` (the
/// geodesic from `R_init` to `R_end`, a fraction `λ` of the way). `λ = 1` returns `end`,
/// `λ = 0` returns `init`; `λ` is clamped to \[0, 1\]. Both ends above the ground keep the
/// result above it (the segment between them is).
pub fn toward_init(init: &Pose, end: &Pose, level: Real) -> Pose {
    let l = if level.is_finite() {
        level.clamp(0.0, 1.0)
    } else {
        1.0
    };
    if l >= 1.0 {
        return *end;
    }
    let p = init.translation.vector + (end.translation.vector - init.translation.vector) * l;
    let r_rel = init.rotation.inverse() * end.rotation;
    let r = init.rotation * so3::exp(&(so3::log(&r_rel) * l));
    Pose::from_parts(nalgebra::Translation3::from(p), r)
}

/// The curriculum level after `iteration` training iterations (1 when the curriculum is off
/// or over).
pub fn curriculum_level(options: &PlannerOptions, iteration: usize) -> Real {
    if options.curriculum_iterations == 0 || iteration >= options.curriculum_iterations {
        return 1.0;
    }
    let f = iteration as Real / options.curriculum_iterations as Real;
    let s0 = options.curriculum_start.clamp(0.0, 1.0);
    s0 + (1.0 - s0) * f
}

/// Uniform draw in `[lo, hi]` (returns `lo` when `hi ≤ lo`).
pub fn uniform_in<R: Rng + ?Sized>(rng: &mut R, range: [Real; 2]) -> Real {
    if range[1] > range[0] {
        rng.random_range(range[0]..=range[1])
    } else {
        range[0]
    }
}
