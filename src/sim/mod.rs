//! The rapier3d simulator of the legged manipulator.
//!
//! - [`SimRobot`]: a [`crate::kinematics::RobotModel`] prepared for simulation (links merged
//!   across fixed joints, actuated joints in model order, feet, EE, collision classes);
//! - [`World`]: one rapier world (floating trunk, its joints in one multibody or one per leg
//!   ([`Articulation`]), implicit or explicit PD, contacts, readouts);
//! - [`BatchSim`]: N independent worlds stepped in parallel with rayon, with domain
//!   randomization, perturbations, resets and divergence handling;
//! - options: [`SimOptions`], [`RandomizationOptions`], [`PerturbationOptions`];
//! - [`checks`]: the fidelity scenarios (stance, PD step, drop, push) settings are judged by.
//!
//! Units: SI; frames: z up, the trunk frame as in the URDF (x forward, y left). Joint vectors
//! follow [`SimRobot::joints`] (for the built-in Aliengo+Z1: the 12 leg joints FR, FL, RR, RL ×
//! hip, thigh, calf, then the arm's `joint1`…`joint6`).

mod actuation;
mod articulation;
mod batch;
mod build;
pub mod checks;
mod contacts;
mod convert;
mod divergence;
mod options;
mod randomization;
mod robot;
mod state;
mod world;

pub use actuation::{Drive, JointGains};
pub use articulation::MountResidual;
pub use batch::{
    BatchSim, BatchSimOptions, ResetNoise, StepReport, WorldSnapshot, default_nominal_q,
};
pub use build::{align_x_to, collider_for, mass_properties};
pub use contacts::{CONTACT_DISTANCE, FootMemory, FootStep, advance_foot};
pub use convert::{from_gpose, to_gpose};
pub use divergence::{Divergence, check_readout};
pub use options::{Articulation, ExplosionLimits, Gains, PdIntegration, PdOptions, SimOptions};
pub use randomization::{
    Disturbance, EnvParams, PerturbationOptions, PerturbationState, RandomizationOptions, Range,
};
pub use robot::{BodyClass, RobotOptions, SimBody, SimFoot, SimJoint, SimRobot};
pub use state::{CollisionCounts, EnvState, FootReadout, Readout};
pub use world::World;
