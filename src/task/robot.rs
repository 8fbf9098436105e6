//! The robot the task trains: the `[robot]` section of the training config, read into the
//! simulator's robot, `FS`'s arm chain and mount, the nominal stance and the PD gains.
//!
//! Three forms:
//!
//! ```toml
//! # 1. nothing: the built-in Aliengo + Z1 (seeded runs as before the section existed)
//!
//! # 2. one combined description (the vendor file's gripper welded, its two gripper meshes,
//! #    which are not shipped, left out)
//! [robot]
//! urdf = "../shared/robots/aliengo_z1/aliengo_z1.urdf"
//! frozen_joints = ["jointGripper"]
//! missing_meshes = "drop"
//!
//! # 3. a base and an arm, fixed together at load time
//! [robot]
//! base = "../shared/robots/go2/go2.urdf"
//! arm = "../shared/robots/z1/z1.urdf"
//! mount_link = "base"
//! mount_xyz = [0.1, 0.0, 0.057]
//! ```
//!
//! Paths are relative to the working directory, as `--config` is. The names the task needs
//! (feet, arm base, EE link, frozen joints) default to the Unitree naming. The task maps four
//! legs of three joints (hip, thigh, calf) and an arm of `n` joints, all on the chain to the EE
//! link: `12 + n` actions, and Table I's items sized from those counts
//! ([`super::observations::actor_items`]: 77 actor and 230 critic entries for the Aliengo + Z1's
//! 6-DoF arm); another layout is an error naming what differs.
//!
//! Everything downstream reads the loaded robot: `FS` and Algorithm 1 run on the URDF's arm
//! chain from `arm_base` to `ee_link`; the soft term, the IK prior, the planner's workspace and
//! the eval's FK targets follow from that chain's limits; the mirror maps of the symmetry option
//! from the simulated robot.

use crate::error::{Error, Result};
use crate::kinematics::robots::ARM_MOUNT_XYZ;
use crate::kinematics::{
    ArmFeasibility, Chain, IkOptions, JointKind, MeshReport, MeshResolver, MissingMeshes,
    RobotModel,
};
use crate::math::{Real, Vec3, pose_from_xyz_rpy};
use crate::sim::{Gains, PdOptions, RobotOptions, SimRobot};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// PD gains per joint group; a group left out gets the built-in group's gains scaled by the
/// ratio of the robot's mean effort limit in that group to the built-in's (so a robot with half
/// the Aliengo's leg torque gets half its leg stiffness and damping).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotGains {
    /// Leg joints (default: scaled from the effort limits).
    pub leg: Option<Gains>,
    /// Arm joints (default: scaled from the effort limits).
    pub arm: Option<Gains>,
}

/// The `[robot]` section. Every field is optional; with none of `urdf`, `base`, `arm` set it is
/// the built-in Aliengo + Z1 and the other fields must stay at their defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// A combined description (base and arm in one URDF).
    pub urdf: Option<PathBuf>,
    /// The quadruped's URDF, with `arm` fixed onto its `mount_link`.
    pub base: Option<PathBuf>,
    /// The arm's URDF, fixed by its root link onto the base.
    pub arm: Option<PathBuf>,
    /// The base link the arm is fixed onto (default `trunk`).
    pub mount_link: String,
    /// The arm root's position in the mount link \[m\] (default the Aliengo's
    /// `trunk_arm_joint`, 0.2535, 0, 0.056).
    pub mount_xyz: [Real; 3],
    /// The arm root's roll, pitch, yaw in the mount link \[rad\] (default 0).
    pub mount_rpy: [Real; 3],
    /// Folders `package://` mesh names are resolved against (see
    /// [`crate::kinematics::mesh`]); the URDF's folder and its parent are always tried after.
    pub package_dirs: Vec<PathBuf>,
    /// A collision mesh whose file is not found: `"error"` (default) or `"drop"`.
    pub missing_meshes: MissingMeshes,
    /// Foot links in the readouts' order (default `FR_foot, FL_foot, RR_foot, RL_foot`).
    pub feet: Vec<String>,
    /// The first link of the arm chain (default `link00`, the Z1 base).
    pub arm_base: String,
    /// The end-effector link (default `link06`, the Z1 flange).
    pub ee_link: String,
    /// Movable joints welded at `q = 0` (default none; the built-in welds the Z1 gripper).
    pub frozen_joints: Vec<String>,
    /// Nominal joint angles by name \[rad\]; joints not named take the Unitree defaults by
    /// name (`*_hip_joint` 0, `*_thigh_joint` 0.8, `*_calf_joint` −1.5, `joint1..6` the Z1
    /// home), others 0.
    pub stance: BTreeMap<String, Real>,
    /// If set, each leg's thigh and calf are solved so its foot stands under its thigh joint
    /// with the trunk this high above the ground \[m\] (the hips keep their stance angle).
    pub trunk_height: Option<Real>,
    /// PD gains per group.
    pub gains: RobotGains,
}

impl Default for RobotConfig {
    fn default() -> Self {
        let names = RobotOptions::default();
        RobotConfig {
            urdf: None,
            base: None,
            arm: None,
            mount_link: "trunk".into(),
            mount_xyz: ARM_MOUNT_XYZ,
            mount_rpy: [0.0; 3],
            package_dirs: Vec::new(),
            missing_meshes: MissingMeshes::Error,
            feet: names.feet,
            arm_base: names.arm_base,
            ee_link: names.ee_link,
            frozen_joints: Vec::new(),
            stance: BTreeMap::new(),
            trunk_height: None,
            gains: RobotGains::default(),
        }
    }
}

/// What loading a robot found and chose; a training run keeps it as `robot.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotReport {
    /// The model's name.
    pub name: String,
    /// Total mass \[kg\].
    pub mass: Real,
    /// The actuated joints, in action order.
    pub joints: Vec<String>,
    /// The nominal joint angles \[rad\], in action order.
    pub nominal_q: Vec<Real>,
    /// The PD gains of the leg and the arm joints.
    pub leg_gains: Gains,
    /// See [`RobotReport::leg_gains`].
    pub arm_gains: Gains,
    /// What became of each collision mesh (hulls, foot spheres, dropped files).
    pub meshes: MeshReport,
}

/// A robot read from the `[robot]` section, ready for [`super::LocoManip::with_robot`].
#[derive(Clone, Debug)]
pub struct TaskRobot {
    /// The kinematic model (meshes resolved).
    pub model: RobotModel,
    /// The simulator's robot.
    pub sim: SimRobot,
    /// `FS`: the arm chain from `arm_base` to `ee_link`, its mount in the trunk frame.
    pub fs: ArmFeasibility,
    /// What was found and chosen.
    pub report: RobotReport,
}

fn invalid(field: &str, message: String) -> Error {
    Error::InvalidArgument {
        what: format!("robot.{field}"),
        message,
    }
}

impl RobotConfig {
    /// Whether the section names no description (the built-in Aliengo + Z1).
    pub fn is_builtin(&self) -> bool {
        self.urdf.is_none() && self.base.is_none() && self.arm.is_none()
    }

    /// Checks the section's shape without reading files: one of the three forms, and on the
    /// built-in robot nothing else set.
    pub fn validate_shape(&self) -> Result<()> {
        if self.urdf.is_some() && (self.base.is_some() || self.arm.is_some()) {
            return Err(invalid(
                "urdf",
                "set beside robot.base/robot.arm: give either one combined description or a \
                 base and an arm"
                    .into(),
            ));
        }
        if self.base.is_some() != self.arm.is_some() {
            return Err(invalid(
                if self.base.is_some() { "arm" } else { "base" },
                "missing: robot.base and robot.arm go together (the arm is fixed onto the base)"
                    .into(),
            ));
        }
        if self.is_builtin() {
            let default = RobotConfig::default();
            let set: Vec<&str> = [
                ("mount_link", self.mount_link != default.mount_link),
                ("mount_xyz", self.mount_xyz != default.mount_xyz),
                ("mount_rpy", self.mount_rpy != default.mount_rpy),
                ("package_dirs", !self.package_dirs.is_empty()),
                (
                    "missing_meshes",
                    self.missing_meshes != default.missing_meshes,
                ),
                ("feet", self.feet != default.feet),
                ("arm_base", self.arm_base != default.arm_base),
                ("ee_link", self.ee_link != default.ee_link),
                ("frozen_joints", !self.frozen_joints.is_empty()),
                ("stance", !self.stance.is_empty()),
                ("trunk_height", self.trunk_height.is_some()),
                ("gains", self.gains != default.gains),
            ]
            .iter()
            .filter(|(_, s)| *s)
            .map(|(n, _)| *n)
            .collect();
            if !set.is_empty() {
                return Err(invalid(
                    set[0],
                    format!(
                        "robot.{} set without robot.urdf or robot.base + robot.arm: they describe \
                         a robot read from a URDF; the built-in Aliengo + Z1 takes its stance and \
                         gains from env.sim",
                        set.join(", robot.")
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Checks the section: its shape ([`Self::validate_shape`]) and its values (a positive
    /// trunk height, finite non-negative gains).
    pub fn validate(&self) -> Result<()> {
        self.validate_shape()?;
        if let Some(h) = self.trunk_height
            && !(h.is_finite() && h > 0.0)
        {
            return Err(invalid("trunk_height", format!("must be > 0 m, got {h}")));
        }
        for (name, g) in [
            ("gains.leg", &self.gains.leg),
            ("gains.arm", &self.gains.arm),
        ] {
            if let Some(g) = g
                && !(g.kp.is_finite() && g.kd.is_finite() && g.kp >= 0.0 && g.kd >= 0.0)
            {
                return Err(invalid(
                    name,
                    format!(
                        "kp and kd must be finite and >= 0, got {} and {}",
                        g.kp, g.kd
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The kinematic model the section describes with its meshes resolved (each file's against
    /// its own folder and the package folders), and what became of them (`None` for the
    /// built-in robot).
    fn read_model(&self) -> Result<Option<(RobotModel, MeshReport)>> {
        let read = |field: &str, p: &Path| -> Result<(RobotModel, MeshReport)> {
            if !p.is_file() {
                return Err(invalid(
                    field,
                    format!(
                        "'{}' is not a file (paths are relative to the working directory {})",
                        p.display(),
                        std::env::current_dir()
                            .map(|d| d.display().to_string())
                            .unwrap_or_default()
                    ),
                ));
            }
            let model = RobotModel::from_urdf_file(p)?;
            for f in &self.feet {
                if field != "arm" && model.link(f).is_err() {
                    return Err(invalid(
                        "feet",
                        format!("'{f}' is not a link of '{}'", model.name()),
                    ));
                }
            }
            let resolver = MeshResolver::for_urdf(p, &self.package_dirs);
            model.with_resolved_meshes(&resolver, self.missing_meshes, &self.feet)
        };
        if let Some(urdf) = &self.urdf {
            return read("urdf", urdf).map(Some);
        }
        let (Some(base), Some(arm)) = (&self.base, &self.arm) else {
            return Ok(None);
        };
        let (base_model, mut report) = read("base", base)?;
        let (arm_model, arm_report) = read("arm", arm)?;
        report.hulls.extend(arm_report.hulls);
        report.foot_spheres.extend(arm_report.foot_spheres);
        report.dropped.extend(arm_report.dropped);
        let mount = pose_from_xyz_rpy(self.mount_xyz, self.mount_rpy);
        let model = base_model.attach(&arm_model, &self.mount_link, mount, "pfg_arm_mount")?;
        Ok(Some((model, report)))
    }

    /// Reads the robot: `None` for the built-in one (the task builds it as it always has),
    /// else the model with its meshes resolved, the simulator's robot, `FS`, the stance and
    /// gains. Every name and the leg and arm layout are checked here, before any work.
    pub fn load(&self) -> Result<Option<TaskRobot>> {
        self.validate()?;
        let Some((model, meshes)) = self.read_model()? else {
            return Ok(None);
        };
        let raw = &model;
        for (field, l) in [("arm_base", &self.arm_base), ("ee_link", &self.ee_link)] {
            raw.link(l)
                .map_err(|_| invalid(field, format!("'{l}' is not a link of '{}'", raw.name())))?;
        }
        for j in &self.frozen_joints {
            if raw.joint(j).is_none() {
                return Err(invalid(
                    "frozen_joints",
                    format!("'{j}' is not a joint of '{}'", raw.name()),
                ));
            }
        }
        let options = RobotOptions {
            feet: self.feet.clone(),
            ee_link: self.ee_link.clone(),
            arm_base: self.arm_base.clone(),
            frozen_joints: self.frozen_joints.clone(),
            arm_joints: None,
        };
        let sim = SimRobot::new(&model, &options)?;
        check_legs(&model, &sim, &self.feet, &self.frozen_joints)?;
        let fs = arm_feasibility(&model, &self.arm_base, &self.ee_link)?;
        let arm: Vec<&str> = sim
            .arm_joint_indices()
            .into_iter()
            .map(|k| sim.joints[k].name.as_str())
            .collect();
        if arm != fs.chain().joint_names() {
            return Err(invalid(
                "ee_link",
                format!(
                    "the arm chain '{}' → '{}' has the joints {:?}, but the actuated joints below \
                     the arm base are {arm:?}; every arm joint must be on the chain (freeze the \
                     others with robot.frozen_joints)",
                    self.arm_base,
                    self.ee_link,
                    fs.chain().joint_names()
                ),
            ));
        }
        let nominal_q = self.nominal_q(&sim)?;
        let pd = PdOptions::default();
        let builtin = SimRobot::aliengo_z1();
        let leg_gains = self
            .gains
            .leg
            .unwrap_or_else(|| scaled(pd.leg, &sim, &builtin, false));
        let arm_gains = self
            .gains
            .arm
            .unwrap_or_else(|| scaled(pd.arm, &sim, &builtin, true));
        let report = RobotReport {
            name: model.name().to_string(),
            mass: sim.total_mass,
            joints: sim.joints.iter().map(|j| j.name.clone()).collect(),
            nominal_q,
            leg_gains,
            arm_gains,
            meshes,
        };
        Ok(Some(TaskRobot {
            model,
            sim,
            fs,
            report,
        }))
    }

    /// The nominal joint angles: the Unitree defaults by name, the `stance` entries, then the
    /// `trunk_height` solve.
    fn nominal_q(&self, sim: &SimRobot) -> Result<Vec<Real>> {
        let mut q = crate::sim::default_nominal_q(sim);
        for (name, &angle) in &self.stance {
            let k = sim
                .joint_index(name)
                .map_err(|e| invalid("stance", e.to_string()))?;
            if !angle.is_finite() || !sim.joints[k].limits.contains(angle) {
                return Err(invalid(
                    "stance",
                    format!(
                        "'{name}' = {angle} rad is outside its limits [{}, {}]",
                        sim.joints[k].limits.lower, sim.joints[k].limits.upper
                    ),
                ));
            }
            q[k] = angle;
        }
        for (k, j) in sim.joints.iter().enumerate() {
            if !self.stance.contains_key(&j.name) && !j.limits.contains(q[k]) {
                return Err(invalid(
                    "stance",
                    format!(
                        "the default angle {} rad of '{}' is outside its limits [{}, {}]; give it \
                         in robot.stance",
                        q[k], j.name, j.limits.lower, j.limits.upper
                    ),
                ));
            }
        }
        if let Some(h) = self.trunk_height {
            for foot in 0..sim.feet.len() {
                solve_leg_height(sim, foot, h, &mut q)?;
            }
        }
        Ok(q)
    }
}

impl TaskRobot {
    /// Puts the robot's stance and gains into the env's simulator settings.
    pub fn configure(&self, env: &mut super::LocoManipConfig) {
        env.sim.nominal_q = Some(self.report.nominal_q.clone());
        env.sim.sim.pd.leg = self.report.leg_gains;
        env.sim.sim.pd.arm = self.report.arm_gains;
    }
}

/// The built-in group's gains `g` times the robot's mean effort limit over the built-in's, in
/// the group (`arm`: the arm joints, else the legs').
fn scaled(g: Gains, sim: &SimRobot, builtin: &SimRobot, arm: bool) -> Gains {
    let mean = |r: &SimRobot| {
        let e: Vec<Real> = r
            .joints
            .iter()
            .filter(|j| j.is_arm == arm)
            .map(|j| j.effort)
            .collect();
        e.iter().sum::<Real>() / e.len().max(1) as Real
    };
    let ratio = mean(sim) / mean(builtin);
    if !(ratio.is_finite() && ratio > 0.0) {
        return g;
    }
    Gains {
        kp: g.kp * ratio,
        kd: g.kd * ratio,
    }
}

/// Every foot hangs from the trunk through three actuated joints (hip, thigh, calf), and every
/// other actuated joint is the arm's.
fn check_legs(
    model: &RobotModel,
    sim: &SimRobot,
    feet: &[String],
    frozen: &[String],
) -> Result<()> {
    if feet.len() != 4 {
        return Err(invalid(
            "feet",
            format!("the task maps four legs, got {} feet", feet.len()),
        ));
    }
    for f in feet {
        let moving: Vec<&str> = model
            .path(model.root(), f)?
            .into_iter()
            .filter(|j| j.is_movable() && j.kind != JointKind::Fixed && !frozen.contains(&j.name))
            .map(|j| j.name.as_str())
            .collect();
        if moving.len() != 3 {
            return Err(invalid(
                "feet",
                format!(
                    "the leg of '{f}' has {} actuated joints ({}); the task maps three per leg \
                     (hip, thigh, calf)",
                    moving.len(),
                    moving.join(", ")
                ),
            ));
        }
    }
    let arm = sim.arm_joint_indices();
    if sim.dof() != 12 + arm.len() {
        return Err(Error::InvalidModel {
            model: sim.name.clone(),
            message: format!(
                "the task (Table I) needs the 12 leg joints and the arm's; got {} actuated \
                 joints, {} of them below the arm base (freeze the others with \
                 robot.frozen_joints)",
                sim.dof(),
                arm.len()
            ),
        });
    }
    Ok(())
}

/// `FS` on the arm chain `arm_base → ee_link`, its mount the pose of `arm_base` in the root
/// (trunk) frame through fixed joints only.
fn arm_feasibility(model: &RobotModel, arm_base: &str, ee_link: &str) -> Result<ArmFeasibility> {
    let to_base = Chain::from_model(model, model.root(), arm_base)?;
    if to_base.dof() != 0 {
        return Err(invalid(
            "arm_base",
            format!(
                "'{arm_base}' moves with the joints {:?}; the arm base must be fixed to the trunk",
                to_base.joint_names()
            ),
        ));
    }
    let chain = Chain::from_model(model, arm_base, ee_link).map_err(|e| {
        invalid(
            "ee_link",
            format!("the arm chain from '{arm_base}' does not reach '{ee_link}': {e}"),
        )
    })?;
    if chain.dof() == 0 {
        return Err(invalid(
            "ee_link",
            format!("the arm chain '{arm_base}' → '{ee_link}' has no joints"),
        ));
    }
    ArmFeasibility::new(chain, *to_base.home(), IkOptions::default())
}

/// Solves leg `foot`'s last two joints (thigh, calf) so its sphere touches the ground under its
/// thigh joint with the trunk `height` above the ground: Newton steps on the foot's (x, z) in
/// the trunk frame, a finite-difference Jacobian, from the current `q`.
fn solve_leg_height(sim: &SimRobot, foot: usize, height: Real, q: &mut [Real]) -> Result<()> {
    let f = &sim.feet[foot];
    let mut chain = Vec::new();
    let mut b = f.body;
    while let Some(j) = sim.bodies[b].joint {
        chain.push(j);
        b = sim.joints[j].parent;
    }
    chain.reverse();
    let [_, thigh, calf] = chain[..] else {
        return Err(invalid(
            "trunk_height",
            format!("leg of '{}' does not have three joints", f.link),
        ));
    };
    let thigh_x = sim.body_poses(q)[sim.joints[thigh].child]
        .translation
        .vector
        .x;
    let residual = |q: &[Real]| -> (Real, Real) {
        let p = foot_positions(sim, q)[foot];
        (p.x - thigh_x, p.z - f.radius + height)
    };
    for _ in 0..50 {
        let (rx, rz) = residual(q);
        if rx.abs() < 1e-9 && rz.abs() < 1e-9 {
            return Ok(());
        }
        let eps = 1e-6;
        let mut jac = [[0.0; 2]; 2];
        for (c, &k) in [thigh, calf].iter().enumerate() {
            q[k] += eps;
            let (x, z) = residual(q);
            q[k] -= eps;
            jac[0][c] = (x - rx) / eps;
            jac[1][c] = (z - rz) / eps;
        }
        let det = jac[0][0] * jac[1][1] - jac[0][1] * jac[1][0];
        if det.abs() < 1e-12 {
            break;
        }
        let dt = (jac[1][1] * rx - jac[0][1] * rz) / det;
        let dc = (-jac[1][0] * rx + jac[0][0] * rz) / det;
        let step = (dt * dt + dc * dc).sqrt();
        let s = if step > 0.2 { 0.2 / step } else { 1.0 };
        q[thigh] = sim.joints[thigh].limits.clamp(q[thigh] - s * dt);
        q[calf] = sim.joints[calf].limits.clamp(q[calf] - s * dc);
    }
    let (rx, rz) = residual(q);
    if rx.abs() < 1e-6 && rz.abs() < 1e-6 {
        return Ok(());
    }
    Err(invalid(
        "trunk_height",
        format!(
            "{height} m is not reachable by the leg of '{}' within its joint limits (left {:.3} m \
             off)",
            f.link,
            (rx * rx + rz * rz).sqrt()
        ),
    ))
}

/// The foot positions of `q` in the trunk frame (the centres of the foot spheres) \[m\].
pub fn foot_positions(sim: &SimRobot, q: &[Real]) -> Vec<Vec3> {
    let poses = sim.body_poses(q);
    sim.feet
        .iter()
        .map(|f| (poses[f.body] * nalgebra::Point3::from(f.center)).coords)
        .collect()
}

impl super::LocoManip {
    /// Builds `num_envs` envs of the robot `robot` describes: the built-in Aliengo + Z1 exactly
    /// as [`super::LocoManip::new`] does when the section is empty, else the loaded robot with
    /// its stance and gains put into `cfg`'s simulator settings.
    pub fn for_robot(
        cfg: super::LocoManipConfig,
        num_envs: usize,
        robot: &RobotConfig,
    ) -> Result<Self> {
        Ok(Self::for_robot_reported(cfg, num_envs, robot)?.0)
    }

    /// [`Self::for_robot`], with what loading the robot found (`None` for the built-in one).
    pub fn for_robot_reported(
        mut cfg: super::LocoManipConfig,
        num_envs: usize,
        robot: &RobotConfig,
    ) -> Result<(Self, Option<RobotReport>)> {
        match robot.load()? {
            None => Ok((Self::new(cfg, num_envs)?, None)),
            Some(r) => {
                r.configure(&mut cfg);
                let env = Self::with_robot(cfg, num_envs, r.sim, r.fs)?;
                Ok((env, Some(r.report)))
            }
        }
    }
}
