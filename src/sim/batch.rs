//! N independent worlds stepped in parallel: one rayon task per world per control step.
//!
//! Each world owns a ChaCha8 stream (`seed`, stream = env index), so randomization, reset noise
//! and perturbations do not depend on the thread count or on which envs reset when.

use super::divergence::Divergence;
use super::options::SimOptions;
use super::randomization::{
    Disturbance, EnvParams, PerturbationOptions, PerturbationState, RandomizationOptions,
};
use super::robot::SimRobot;
use super::state::{EnvState, Readout};
use super::world::World;
use crate::error::{Error, Result};
use crate::kinematics::robots::{ALIENGO_STAND, Z1_HOME};
use crate::math::{Pose, Real, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Noise added to the nominal state at each reset (uniform in `±value`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ResetNoise {
    /// Joint position noise \[rad\] (default 0.1).
    pub joint_pos: Real,
    /// Joint velocity noise [rad/s] (default 0.1).
    pub joint_vel: Real,
    /// Trunk yaw \[rad\] (default π: any heading).
    pub yaw: Real,
    /// Trunk horizontal position \[m\] (default 0).
    pub xy: Real,
    /// Trunk linear velocity, each axis [m/s] (default 0.1).
    pub lin_vel: Real,
    /// Trunk angular velocity, each axis [rad/s] (default 0.1).
    pub ang_vel: Real,
}

impl Default for ResetNoise {
    fn default() -> Self {
        ResetNoise {
            joint_pos: 0.1,
            joint_vel: 0.1,
            yaw: std::f64::consts::PI,
            xy: 0.0,
            lin_vel: 0.1,
            ang_vel: 0.1,
        }
    }
}

impl ResetNoise {
    /// No noise: every reset is the nominal stance at rest.
    pub fn none() -> Self {
        ResetNoise {
            joint_pos: 0.0,
            joint_vel: 0.0,
            yaw: 0.0,
            xy: 0.0,
            lin_vel: 0.0,
            ang_vel: 0.0,
        }
    }
}

/// Everything a [`BatchSim`] is built from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BatchSimOptions {
    /// Number of worlds (default 64).
    pub num_envs: usize,
    /// Seed of every per-world stream (default 0).
    pub seed: u64,
    /// Physics settings.
    pub sim: SimOptions,
    /// Domain randomization at each reset.
    pub randomization: RandomizationOptions,
    /// Pushes and external wrenches.
    pub perturbation: PerturbationOptions,
    /// Reset noise.
    pub reset_noise: ResetNoise,
    /// Nominal joint positions; `None` = the Aliengo stand (hip 0, thigh 0.8, calf −1.5) and the
    /// Z1 home pose for the built-in robot, else zeros.
    pub nominal_q: Option<Vec<Real>>,
    /// Extra height above the feet-on-ground trunk height at reset \[m\] (default 0.005).
    pub drop_height: Real,
}

impl Default for BatchSimOptions {
    fn default() -> Self {
        BatchSimOptions {
            num_envs: 64,
            seed: 0,
            sim: SimOptions::default(),
            randomization: RandomizationOptions::default(),
            perturbation: PerturbationOptions::default(),
            reset_noise: ResetNoise::default(),
            nominal_q: None,
            drop_height: 0.005,
        }
    }
}

/// What happened in one batched step besides the readouts.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepReport {
    /// Worlds that diverged during the step, with the reason; each was reset (its readout is
    /// the reset state's).
    pub diverged: Vec<(usize, Divergence)>,
}

/// Everything needed to rebuild one world where it was (see [`BatchSim::snapshot`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorldSnapshot {
    /// Trunk and joint state.
    pub state: EnvState,
    /// Physical parameters.
    pub params: EnvParams,
    /// The world's random stream.
    pub rng: ChaCha8Rng,
    /// The perturbation process.
    pub perturbation: PerturbationState,
}

struct Slot {
    world: World,
    rng: ChaCha8Rng,
    perturbation: PerturbationState,
    disturbance: Disturbance,
    /// Extra trunk force for the next control step only ([`BatchSim::add_trunk_force`]).
    scripted_force: Vec3,
}

/// N worlds of one robot.
pub struct BatchSim {
    robot: Arc<SimRobot>,
    sim: Arc<SimOptions>,
    options: BatchSimOptions,
    nominal: EnvState,
    slots: Vec<Slot>,
}

impl BatchSim {
    /// Builds `options.num_envs` worlds, each reset with its own draw.
    pub fn new(robot: SimRobot, options: BatchSimOptions) -> Result<BatchSim> {
        options.sim.validate()?;
        if options.num_envs == 0 {
            return Err(Error::InvalidArgument {
                what: "num_envs".into(),
                message: "must be at least 1".into(),
            });
        }
        let robot = Arc::new(robot);
        let nominal_q = match &options.nominal_q {
            Some(q) => {
                if q.len() != robot.dof() {
                    return Err(Error::len_mismatch(
                        format!("nominal_q (robot '{}')", robot.name),
                        robot.dof(),
                        q.len(),
                    ));
                }
                q.clone()
            }
            None => default_nominal_q(&robot),
        };
        let nominal = nominal_state(&robot, &nominal_q, options.drop_height);
        let sim = Arc::new(options.sim.clone());
        let slots = (0..options.num_envs)
            .into_par_iter()
            .map(|i| {
                let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
                rng.set_stream(i as u64);
                build_slot(&robot, &sim, &options, &nominal, rng)
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(BatchSim {
            robot,
            sim,
            options,
            nominal,
            slots,
        })
    }

    /// The robot.
    pub fn robot(&self) -> &SimRobot {
        &self.robot
    }

    /// The options the batch was built with.
    pub fn options(&self) -> &BatchSimOptions {
        &self.options
    }

    /// Number of worlds.
    pub fn num_envs(&self) -> usize {
        self.slots.len()
    }

    /// The nominal (noise-free) reset state.
    pub fn nominal_state(&self) -> &EnvState {
        &self.nominal
    }

    /// World `i` (read-only: rapier poses, parameters).
    pub fn world(&self, i: usize) -> &World {
        &self.slots[i].world
    }

    /// The readout of world `i` after the last step or reset.
    pub fn readout(&self, i: usize) -> &Readout {
        self.slots[i].world.readout()
    }

    /// Every readout, env order.
    pub fn readouts(&self) -> impl Iterator<Item = &Readout> {
        self.slots.iter().map(|s| s.world.readout())
    }

    /// The state of every world, for checkpoints. Restoring rebuilds each world in its saved
    /// state with its parameters and random streams; rapier's contact caches and the previous
    /// step's q̇/τ (for q̈, τ̇) start afresh, so a restored run continues from the same state but
    /// is not bit-identical to the uninterrupted one.
    pub fn snapshot(&self) -> Vec<WorldSnapshot> {
        self.slots
            .iter()
            .map(|s| WorldSnapshot {
                state: s.world.state(),
                params: s.world.params().clone(),
                rng: s.rng.clone(),
                perturbation: s.perturbation.clone(),
            })
            .collect()
    }

    /// Rebuilds every world from [`BatchSim::snapshot`]'s output.
    pub fn restore(&mut self, snapshots: &[WorldSnapshot]) -> Result<()> {
        if snapshots.len() != self.slots.len() {
            return Err(Error::len_mismatch(
                "world snapshots (one per env)",
                self.slots.len(),
                snapshots.len(),
            ));
        }
        let (robot, sim) = (&self.robot, &self.sim);
        let slots = snapshots
            .par_iter()
            .map(|w| {
                let world = World::new(robot.clone(), sim.clone(), w.params.clone(), &w.state)?;
                Ok(Slot {
                    world,
                    rng: w.rng.clone(),
                    perturbation: w.perturbation.clone(),
                    disturbance: Disturbance::default(),
                    scripted_force: Vec3::zeros(),
                })
            })
            .collect::<Result<Vec<_>>>()?;
        self.slots = slots;
        Ok(())
    }

    /// Resets the listed worlds with fresh draws of parameters and reset noise.
    pub fn reset(&mut self, ids: &[usize]) -> Result<()> {
        self.check_ids(ids)?;
        let (robot, sim, options, nominal) = (&self.robot, &self.sim, &self.options, &self.nominal);
        // Rebuild in parallel: move the selected slots out, rebuild, put back.
        let mut chosen: Vec<(usize, ChaCha8Rng)> = ids
            .iter()
            .map(|&i| (i, self.slots[i].rng.clone()))
            .collect();
        chosen.sort_by_key(|c| c.0);
        chosen.dedup_by_key(|c| c.0);
        let rebuilt = chosen
            .into_par_iter()
            .map(|(i, rng)| build_slot(robot, sim, options, nominal, rng).map(|s| (i, s)))
            .collect::<Result<Vec<_>>>()?;
        for (i, s) in rebuilt {
            self.slots[i] = s;
        }
        Ok(())
    }

    /// Resets world `i` to exactly `state` (parameters redrawn).
    pub fn reset_to(&mut self, i: usize, state: &EnvState) -> Result<()> {
        self.check_ids(&[i])?;
        let slot = &mut self.slots[i];
        let params = EnvParams::sample(
            &self.robot,
            &self.options.randomization,
            self.sim.ground_friction,
            &mut slot.rng,
        );
        let world = World::new(self.robot.clone(), self.sim.clone(), params, state)?;
        slot.world = world;
        slot.perturbation = PerturbationState::new(&self.options.perturbation, &mut slot.rng);
        Ok(())
    }

    fn check_ids(&self, ids: &[usize]) -> Result<()> {
        match ids.iter().find(|&&i| i >= self.slots.len()) {
            Some(i) => Err(Error::InvalidArgument {
                what: "env index".into(),
                message: format!("{i} is out of range (num_envs = {})", self.slots.len()),
            }),
            None => Ok(()),
        }
    }

    /// One control step of every world toward PD `targets` (row-major `num_envs × dof`).
    ///
    /// A world that diverges is reset and listed in the report; no readout is ever NaN.
    pub fn step(&mut self, targets: &[Real]) -> Result<StepReport> {
        let dof = self.robot.dof();
        if targets.len() != self.slots.len() * dof {
            return Err(Error::Shape {
                what: "PD targets (row-major num_envs × dof)".into(),
                expected: format!(
                    "{} × {dof} = {} values",
                    self.slots.len(),
                    self.slots.len() * dof
                ),
                got: format!("{} values", targets.len()),
            });
        }
        if let Some(k) = targets.iter().position(|t| !t.is_finite()) {
            return Err(Error::NonFinite {
                what: format!(
                    "PD target of env {} joint '{}'",
                    k / dof,
                    self.robot.joints[k % dof].name
                ),
                value: targets[k].to_string(),
            });
        }
        let (robot, sim, options, nominal) = (&self.robot, &self.sim, &self.options, &self.nominal);
        let cdt = sim.control_dt();
        let outcomes: Vec<Option<Divergence>> = self
            .slots
            .par_iter_mut()
            .zip(targets.par_chunks(dof))
            .map(|(slot, t)| {
                slot.disturbance = slot.perturbation.advance(
                    &options.perturbation,
                    cdt,
                    robot.total_mass,
                    &mut slot.rng,
                );
                slot.disturbance.trunk_force += std::mem::take(&mut slot.scripted_force);
                match slot.world.step(t, &slot.disturbance) {
                    Ok(_) => None,
                    Err(d) => {
                        let rng = slot.rng.clone();
                        // Rebuilding from validated inputs cannot fail; keep the diverged
                        // world out of use either way.
                        if let Ok(fresh) = build_slot(robot, sim, options, nominal, rng) {
                            *slot = fresh;
                        }
                        Some(d)
                    }
                }
            })
            .collect();
        Ok(StepReport {
            diverged: outcomes
                .into_iter()
                .enumerate()
                .filter_map(|(i, d)| d.map(|d| (i, d)))
                .collect(),
        })
    }

    /// Adds `force` \[N, world frame\] on world `i`'s trunk during the next [`BatchSim::step`]
    /// only, on top of the perturbation process (scripted pushes, fault injection). Forces
    /// added twice before a step add up; the pending force is not part of a snapshot.
    pub fn add_trunk_force(&mut self, i: usize, force: Vec3) -> Result<()> {
        self.check_ids(&[i])?;
        if !force.iter().all(|f| f.is_finite()) {
            return Err(Error::NonFinite {
                what: format!("trunk force on env {i}"),
                value: format!("{force:?}"),
            });
        }
        self.slots[i].scripted_force += force;
        Ok(())
    }

    /// Steps world `i` alone with an explicit disturbance (tests, scripted perturbations).
    pub fn step_one_with(
        &mut self,
        i: usize,
        targets: &[Real],
        disturbance: &Disturbance,
    ) -> Result<Option<Divergence>> {
        self.check_ids(&[i])?;
        if targets.len() != self.robot.dof() {
            return Err(Error::len_mismatch(
                "PD targets",
                self.robot.dof(),
                targets.len(),
            ));
        }
        let slot = &mut self.slots[i];
        slot.disturbance = *disturbance;
        match slot.world.step(targets, disturbance) {
            Ok(_) => Ok(None),
            Err(d) => {
                let rng = slot.rng.clone();
                *slot = build_slot(&self.robot, &self.sim, &self.options, &self.nominal, rng)?;
                Ok(Some(d))
            }
        }
    }
}

fn build_slot(
    robot: &Arc<SimRobot>,
    sim: &Arc<SimOptions>,
    options: &BatchSimOptions,
    nominal: &EnvState,
    mut rng: ChaCha8Rng,
) -> Result<Slot> {
    let params = EnvParams::sample(robot, &options.randomization, sim.ground_friction, &mut rng);
    let state = noisy_state(robot, nominal, &options.reset_noise, &mut rng);
    let world = World::new(robot.clone(), sim.clone(), params, &state)?;
    let perturbation = PerturbationState::new(&options.perturbation, &mut rng);
    Ok(Slot {
        world,
        rng,
        perturbation,
        disturbance: Disturbance::default(),
        scripted_force: Vec3::zeros(),
    })
}

/// The Aliengo stand for every leg and the Z1 home pose for the arm joints (by name), zeros
/// for any other joint.
pub fn default_nominal_q(robot: &SimRobot) -> Vec<Real> {
    robot
        .joints
        .iter()
        .map(|j| {
            let n = j.name.as_str();
            if n.ends_with("_hip_joint") {
                ALIENGO_STAND[0]
            } else if n.ends_with("_thigh_joint") {
                ALIENGO_STAND[1]
            } else if n.ends_with("_calf_joint") {
                ALIENGO_STAND[2]
            } else if let Some(k) = n
                .strip_prefix("joint")
                .and_then(|d| d.parse::<usize>().ok())
                .filter(|k| (1..=6).contains(k))
            {
                Z1_HOME[k - 1]
            } else {
                0.0
            }
        })
        .collect()
}

/// The nominal state: level trunk at the height where the lowest foot touches the ground
/// (plus `drop`), joints at `q`, at rest.
pub fn nominal_state(robot: &SimRobot, q: &[Real], drop: Real) -> EnvState {
    let poses = robot.body_poses(q);
    let lowest = robot
        .feet
        .iter()
        .map(|f| (poses[f.body] * nalgebra::Point3::from(f.center)).z - f.radius)
        .fold(Real::INFINITY, Real::min);
    let height = if lowest.is_finite() { -lowest } else { 0.5 } + drop;
    EnvState {
        trunk_pose: Pose::from_parts(
            nalgebra::Translation3::new(0.0, 0.0, height),
            nalgebra::Rotation3::identity(),
        ),
        trunk_lin_vel: Vec3::zeros(),
        trunk_ang_vel: Vec3::zeros(),
        q: q.to_vec(),
        qd: vec![0.0; q.len()],
    }
}

fn noisy_state<R: Rng + ?Sized>(
    robot: &SimRobot,
    nominal: &EnvState,
    noise: &ResetNoise,
    rng: &mut R,
) -> EnvState {
    let mut u = |a: Real| {
        if a > 0.0 {
            rng.random_range(-a..=a)
        } else {
            0.0
        }
    };
    let mut s = nominal.clone();
    for (k, j) in robot.joints.iter().enumerate() {
        s.q[k] = j.limits.clamp(s.q[k] + u(noise.joint_pos));
        s.qd[k] = u(noise.joint_vel);
    }
    let yaw = u(noise.yaw);
    let (x, y) = (u(noise.xy), u(noise.xy));
    let t = nominal.trunk_pose.translation.vector;
    s.trunk_pose = Pose::from_parts(
        nalgebra::Translation3::new(t.x + x, t.y + y, t.z),
        nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), yaw),
    );
    s.trunk_lin_vel = Vec3::new(u(noise.lin_vel), u(noise.lin_vel), u(noise.lin_vel));
    s.trunk_ang_vel = Vec3::new(u(noise.ang_vel), u(noise.ang_vel), u(noise.ang_vel));
    s
}
