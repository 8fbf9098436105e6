//! Fidelity scenarios for choosing simulator settings: the stance, a PD step, a drop and a
//! push, each run on one quiet world (no randomization, perturbation or reset noise) of the
//! built-in Aliengo + Z1 under given [`SimOptions`]. `tests/sim.rs` holds the defaults to them
//! and compares the outcome classes with the reference settings
//! ([`SimOptions::reference`]); `examples/sim_settings` prints them next to each candidate's
//! speed.

use super::{
    BatchSim, BatchSimOptions, Disturbance, PerturbationOptions, RandomizationOptions, ResetNoise,
    SimOptions, SimRobot,
};
use crate::error::{Error, Result};
use crate::math::{Real, Vec3};

/// How a scenario ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Trunk above 0.25 m, roll and pitch within 0.5 rad, no trunk or link on the ground.
    Stands,
    /// Anything else (or the world diverged).
    Falls,
}

/// The stance held for `seconds` at the nominal targets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StanceReport {
    /// Trunk height at the end \[m\].
    pub height: Real,
    /// The nominal trunk height: where the lowest foot touches the ground at the nominal
    /// joints \[m\].
    pub nominal_height: Real,
    /// Peak-to-peak trunk height over the second half \[m\].
    pub height_drift: Real,
    /// Largest horizontal trunk displacement over the second half \[m\].
    pub xy_drift: Real,
    /// Σ foot normal force at the end over m·g (1 = the feet carry the robot).
    pub force_ratio: Real,
    /// Whether every foot is in contact at the end and none slips (< 1 cm/s).
    pub feet_planted: bool,
    /// Non-foot contact points at the end.
    pub collisions: u32,
}

/// A quiet one-world batch of the built-in robot under `sim`, dropped from `drop_height` \[m\].
pub fn quiet_world(sim: &SimOptions, drop_height: Real) -> Result<BatchSim> {
    quiet_batch(sim, 1, drop_height)
}

/// `worlds` quiet worlds of the built-in robot under `sim` (no randomization, perturbation or
/// reset noise), dropped from `drop_height` \[m\].
pub fn quiet_batch(sim: &SimOptions, worlds: usize, drop_height: Real) -> Result<BatchSim> {
    quiet_batch_of(SimRobot::aliengo_z1(), None, sim, worlds, drop_height)
}

/// `worlds` quiet worlds of `robot` under `sim` with the nominal joints `nominal_q` (`None`:
/// [`super::default_nominal_q`]), dropped from `drop_height` \[m\].
pub fn quiet_batch_of(
    robot: SimRobot,
    nominal_q: Option<Vec<Real>>,
    sim: &SimOptions,
    worlds: usize,
    drop_height: Real,
) -> Result<BatchSim> {
    BatchSim::new(
        robot,
        BatchSimOptions {
            num_envs: worlds,
            sim: sim.clone(),
            randomization: RandomizationOptions::disabled(),
            perturbation: PerturbationOptions::disabled(),
            reset_noise: ResetNoise::none(),
            nominal_q,
            drop_height,
            ..Default::default()
        },
    )
}

fn steps(sim: &SimOptions, seconds: Real) -> usize {
    (seconds / sim.control_dt()).round() as usize
}

fn diverged(what: &str, d: super::Divergence) -> Error {
    Error::InvalidArgument {
        what: what.into(),
        message: format!("the world diverged: {d}"),
    }
}

/// Holds the nominal stance for `seconds` (a 5 mm drop at the start, as at every reset).
pub fn stance(sim: &SimOptions, seconds: Real) -> Result<StanceReport> {
    stance_of(quiet_world(sim, 0.005)?, seconds)
}

/// [`stance`] on a one-world batch of any robot (e.g. [`quiet_batch_of`]).
pub fn stance_of(mut b: BatchSim, seconds: Real) -> Result<StanceReport> {
    let sim = &b.options().sim.clone();
    let nominal_height = b.nominal_state().trunk_pose.translation.z - b.options().drop_height;
    let q0 = b.nominal_state().q.clone();
    let n = steps(sim, seconds);
    let (mut zmin, mut zmax) = (Real::MAX, Real::MIN);
    let mut p_half: Option<Vec3> = None;
    let mut xy_drift: Real = 0.0;
    for k in 0..n {
        if let Some(d) = b.step_one_with(0, &q0, &Disturbance::default())? {
            return Err(diverged("stance", d));
        }
        if 2 * (k + 1) > n {
            let p = b.readout(0).trunk_pose.translation.vector;
            zmin = zmin.min(p.z);
            zmax = zmax.max(p.z);
            let p0 = *p_half.get_or_insert(p);
            xy_drift = xy_drift.max((p - p0).xy().norm());
        }
    }
    let r = b.readout(0);
    let mg = b.robot().total_mass * sim.gravity;
    let force: Real = r.feet.iter().map(|f| f.normal_force).sum();
    Ok(StanceReport {
        height: r.trunk_pose.translation.z,
        nominal_height,
        height_drift: zmax - zmin,
        xy_drift,
        force_ratio: force / mg,
        feet_planted: r.feet.iter().all(|f| f.contact && f.slip_speed < 0.01),
        collisions: r.collisions.total(),
    })
}

fn outcome(b: &BatchSim) -> Outcome {
    let r = b.readout(0);
    let down = r.collisions.trunk_ground + r.collisions.link_ground > 0;
    if r.trunk_pose.translation.z > 0.25 && r.roll.abs() < 0.5 && r.pitch.abs() < 0.5 && !down {
        Outcome::Stands
    } else {
        Outcome::Falls
    }
}

/// Drops the robot from `height` \[m\] above the ground at the nominal targets and waits 2 s.
pub fn drop(sim: &SimOptions, height: Real) -> Result<Outcome> {
    let mut b = quiet_world(sim, height)?;
    let q0 = b.nominal_state().q.clone();
    for _ in 0..steps(sim, 2.0) {
        if b.step_one_with(0, &q0, &Disturbance::default())?.is_some() {
            return Ok(Outcome::Falls);
        }
    }
    Ok(outcome(&b))
}

/// After 1 s of stance, pushes the trunk sideways (+y) with a force that changes the robot's
/// momentum by `m·dv` over 0.1 s, then waits 2 s at the nominal targets.
pub fn push(sim: &SimOptions, dv: Real) -> Result<Outcome> {
    let mut b = quiet_world(sim, 0.005)?;
    let q0 = b.nominal_state().q.clone();
    let m = b.robot().total_mass;
    let push_steps = steps(sim, 0.1).max(1);
    let force = m * dv / (push_steps as Real * sim.control_dt());
    let shove = Disturbance {
        trunk_force: Vec3::new(0.0, force, 0.0),
        ..Default::default()
    };
    let schedule = (0..steps(sim, 1.0))
        .map(|_| Disturbance::default())
        .chain((0..push_steps).map(|_| shove))
        .chain((0..steps(sim, 2.0)).map(|_| Disturbance::default()));
    for d in schedule {
        if b.step_one_with(0, &q0, &d)?.is_some() {
            return Ok(Outcome::Falls);
        }
    }
    Ok(outcome(&b))
}

/// The benchmark workload's PD targets for control step `k` (`cargo bench --bench sim`,
/// `examples/sim_settings`): every joint of every world on a slow sinusoid of ±0.2 rad around
/// the nominal stance, row-major `num_envs × dof`.
pub fn sinusoid_targets(sim: &BatchSim, k: usize) -> Vec<Real> {
    let dof = sim.robot().dof();
    let q0 = &sim.nominal_state().q;
    (0..sim.num_envs() * dof)
        .map(|i| q0[i % dof] + 0.2 * ((k as Real) * 0.1 + (i % dof) as Real).sin())
        .collect()
}

/// Step response of arm joint `joint1` (yaw, no gravity load) to a +0.5 rad target step from
/// the stance: its error after 0.2 s and after 1 s \[rad\].
pub fn arm_step(sim: &SimOptions) -> Result<(Real, Real)> {
    let mut b = quiet_world(sim, 0.005)?;
    let j = b.robot().joint_index("joint1")?;
    let mut q = b.nominal_state().q.clone();
    q[j] += 0.5;
    let mut early = Real::NAN;
    let (n_early, n) = (steps(sim, 0.2), steps(sim, 1.0));
    for k in 0..n {
        if let Some(d) = b.step_one_with(0, &q, &Disturbance::default())? {
            return Err(diverged("arm step", d));
        }
        if k + 1 == n_early {
            early = (b.readout(0).q[j] - q[j]).abs();
        }
    }
    Ok((early, (b.readout(0).q[j] - q[j]).abs()))
}
