//! The rapier simulator: stance, contact forces, PD tracking, free fall, EE agreement with the
//! kinematics, determinism, divergence handling and input errors.

mod common;

use pfg::kinematics::RobotModel;
use pfg::math::Real;
use pfg::sim::*;

fn quiet(num_envs: usize) -> BatchSimOptions {
    BatchSimOptions {
        num_envs,
        randomization: RandomizationOptions::disabled(),
        perturbation: PerturbationOptions::disabled(),
        reset_noise: ResetNoise::none(),
        ..Default::default()
    }
}

/// Steps env 0 holding `targets` for `seconds`, returning (time, readout) after each step.
fn hold(sim: &mut BatchSim, targets: &[Real], seconds: Real) -> Vec<(Real, Readout)> {
    let cdt = sim.options().sim.control_dt();
    let n = (seconds / cdt).round() as usize;
    let all: Vec<Real> = (0..sim.num_envs()).flat_map(|_| targets.to_vec()).collect();
    (0..n)
        .map(|k| {
            let rep = sim.step(&all).unwrap();
            assert!(rep.diverged.is_empty(), "diverged: {:?}", rep.diverged);
            ((k + 1) as Real * cdt, sim.readout(0).clone())
        })
        .collect()
}

#[test]
fn stands_ten_seconds_with_feet_carrying_mg() {
    let mut sim = BatchSim::new(SimRobot::aliengo_z1(), quiet(1)).unwrap();
    let q0 = sim.nominal_state().q.clone();
    let trace = hold(&mut sim, &q0, 10.0);
    let late: Vec<&Readout> = trace
        .iter()
        .filter(|(t, _)| *t > 5.0)
        .map(|(_, r)| r)
        .collect();
    let z: Vec<Real> = late.iter().map(|r| r.trunk_pose.translation.z).collect();
    let dz =
        z.iter().cloned().fold(Real::MIN, Real::max) - z.iter().cloned().fold(Real::MAX, Real::min);
    let p0 = late[0].trunk_pose.translation.vector;
    let dxy = late
        .iter()
        .map(|r| (r.trunk_pose.translation.vector - p0).xy().norm())
        .fold(0.0, Real::max);
    assert!(dz <= 0.01, "trunk height drift {dz} m over the last 5 s");
    assert!(dxy <= 0.02, "horizontal drift {dxy} m over the last 5 s");
    assert!(z[0] > 0.25, "trunk sagged to {} m", z[0]);
    let last = &trace.last().unwrap().1;
    let mg = sim.robot().total_mass * 9.81;
    let f: Real = last.feet.iter().map(|f| f.normal_force).sum();
    assert!(
        (f - mg).abs() <= 0.05 * mg,
        "Σ foot normal force {f} N vs m·g {mg} N"
    );
    assert!(last.feet.iter().all(|f| f.contact && f.slip_speed < 0.01));
    assert_eq!(last.collisions.total(), 0, "{:?}", last.collisions);
    assert!(last.projected_gravity.z < -0.99);
}

#[test]
fn arm_joint_pd_reaches_a_step_target() {
    let mut sim = BatchSim::new(SimRobot::aliengo_z1(), quiet(1)).unwrap();
    let mut q = sim.nominal_state().q.clone();
    let j1 = sim.robot().joint_index("joint1").unwrap();
    let j5 = sim.robot().joint_index("joint5").unwrap();
    q[j1] += 0.5;
    q[j5] += 0.4;
    let trace = hold(&mut sim, &q, 1.5);
    let r = &trace.last().unwrap().1;
    // Joint 1 (yaw) carries no gravity load: the PD settles to within 0.02 rad; joint 5 carries
    // the wrist's small load, Kp 40: within 0.05 rad.
    assert!(
        (r.q[j1] - q[j1]).abs() < 0.02,
        "joint1 {} vs {}",
        r.q[j1],
        q[j1]
    );
    assert!(
        (r.q[j5] - q[j5]).abs() < 0.05,
        "joint5 {} vs {}",
        r.q[j5],
        q[j5]
    );
    assert!(r.qd[j1].abs() < 0.05);
    // The applied torque is the PD law on the read state, within the effort limit.
    let limit = sim.robot().joints[j1].effort;
    assert!(r.tau[j1].abs() <= limit + 1e-9);
}

/// Largest arm-joint error after holding `q` for `seconds` with arm gains `(kp, kd)`.
fn arm_sag(kp: Real, kd: Real, compensate: bool, seconds: Real) -> Real {
    let mut opts = quiet(1);
    opts.sim.pd.arm = Gains { kp, kd };
    opts.sim.pd.arm_gravity_compensation = compensate;
    let mut sim = BatchSim::new(SimRobot::aliengo_z1(), opts).unwrap();
    let arm = sim.robot().arm_joint_indices();
    let mut q = sim.nominal_state().q.clone();
    // Upper arm raised, forearm reaching forward: a large shoulder and elbow load.
    q[arm[1]] = 1.3;
    q[arm[2]] = -1.0;
    q[arm[3]] = 0.0;
    let mut state = sim.nominal_state().clone();
    state.q = q.clone();
    sim.reset_to(0, &state).unwrap();
    let r = hold(&mut sim, &q, seconds).pop().unwrap().1;
    arm.iter()
        .map(|&j| (r.q[j] - q[j]).abs())
        .fold(0.0, Real::max)
}

#[test]
fn arm_gravity_compensation_holds_the_arm_up() {
    // Kp 0: nothing but the feedforward holds the arm; without it the arm drops.
    let held = arm_sag(0.0, 1.0, true, 1.0);
    let dropped = arm_sag(0.0, 1.0, false, 1.0);
    assert!(
        held < 0.03,
        "compensated arm with Kp 0 moved {held} rad in 1 s"
    );
    assert!(
        dropped > 0.3,
        "uncompensated arm with Kp 0 only moved {dropped} rad"
    );
    // The default gains: the static sag of the PD alone goes away.
    let with = arm_sag(40.0, 1.0, true, 1.5);
    let without = arm_sag(40.0, 1.0, false, 1.5);
    assert!(
        with < 0.03 && without > 4.0 * with,
        "sag {with} rad with, {without} without"
    );
}

#[test]
fn free_fall_follows_gravity() {
    let mut opts = quiet(1);
    opts.sim.ground = false;
    let mut sim = BatchSim::new(SimRobot::aliengo_z1(), opts).unwrap();
    let q0 = sim.nominal_state().q.clone();
    let (c0, v0) = sim.world(0).center_of_mass();
    assert!(v0.norm() < 1e-9, "v0 {v0:?}");
    let trace = hold(&mut sim, &q0, 0.5);
    let (c, v) = sim.world(0).center_of_mass();
    let t = trace.last().unwrap().0;
    let g = 9.81;
    // The COM of the whole robot falls freely whatever the joints do. rapier's velocity
    // readout lags one substep behind (v = −g (t − dt) measured), and the position carries the
    // first-order integration error: both within one substep's worth.
    let dt = sim.options().sim.dt;
    assert!(
        (v.z + g * t).abs() <= g * dt + 1e-4,
        "v_z {} vs {}",
        v.z,
        -g * t
    );
    let dz = c.z - c0.z;
    assert!(
        (dz + 0.5 * g * t * t).abs() <= g * dt * t + 1e-4,
        "fell {dz} m, expected {}",
        -0.5 * g * t * t
    );
    assert!((c.xy() - c0.xy()).norm() < 1e-4);
}

#[test]
fn ee_pose_from_kinematics_matches_rapier_link() {
    let mut sim = BatchSim::new(SimRobot::aliengo_z1(), quiet(1)).unwrap();
    let q0 = sim.nominal_state().q.clone();
    let arm = sim.robot().arm_joint_indices();
    assert_eq!(arm.len(), 6);
    let mut worst: Real = 0.0;
    let mut trace: Vec<(pfg::math::Pose, pfg::math::Vec3, pfg::math::Vec3)> = Vec::new();
    for k in 0..100 {
        let mut q = q0.clone();
        let t = k as Real * 0.02;
        for (i, &j) in arm.iter().enumerate() {
            q[j] += 0.4 * (1.7 * t + i as Real).sin();
        }
        let all = q.clone();
        sim.step(&all).unwrap();
        let r = sim.readout(0);
        let rapier = sim.world(0).ee_pose_rapier();
        let dp = (rapier.translation.vector - r.ee_pose.translation.vector).norm();
        let dr = (rapier.rotation.matrix() - r.ee_pose.rotation.matrix()).norm();
        worst = worst.max(dp).max(dr);
        trace.push((r.ee_pose, r.ee_lin_vel, r.ee_ang_vel));
    }
    assert!(worst < 1e-4, "EE pose mismatch {worst}");
    // The EE twist (trunk twist + J_s(q) q̇) is the derivative of the EE pose: central
    // differences over the 20 ms control steps of this slow motion.
    let dt = sim.options().sim.control_dt();
    let mut worst_v: Real = 0.0;
    let mut worst_w: Real = 0.0;
    // (The first 0.5 s are the PD's response to the step from the stance onto the sinusoids.)
    for k in 25..trace.len() - 1 {
        let v_fd =
            (trace[k + 1].0.translation.vector - trace[k - 1].0.translation.vector) / (2.0 * dt);
        let dr = trace[k + 1].0.rotation * trace[k - 1].0.rotation.inverse();
        let w_fd = pfg::kinematics::so3::log(&dr) / (2.0 * dt);
        worst_v = worst_v.max((v_fd - trace[k].1).norm());
        worst_w = worst_w.max((w_fd - trace[k].2).norm());
    }
    // The wrist's fast PD transients are under-resolved at 50 Hz, hence the looser ω bound;
    // the exact check of the formula is `body_twists_are_derivatives_of_body_poses`.
    assert!(
        worst_v < 0.03 && worst_w < 0.2,
        "EE twist vs finite differences: {worst_v} m/s, {worst_w} rad/s"
    );
}

#[test]
fn body_twists_are_derivatives_of_body_poses() {
    use pfg::math::{Pose, Vec3};
    let robot = SimRobot::aliengo_z1();
    let trunk = pfg::math::pose_from_xyz_rpy([0.3, -0.1, 0.4], [0.2, -0.3, 1.1]);
    let (w0, v0) = (Vec3::new(0.3, -0.5, 0.8), Vec3::new(0.4, 0.1, -0.2));
    let q: Vec<Real> = (0..robot.dof())
        .map(|i| 0.3 * ((i * 7) as Real).sin())
        .collect();
    let qd: Vec<Real> = (0..robot.dof())
        .map(|i| 1.5 * ((i * 3 + 1) as Real).cos())
        .collect();
    let tw = robot.body_twists(&trunk, (w0, v0), &q, &qd);
    let at = |h: Real| -> Vec<Pose> {
        // Trunk moved by its world twist for h seconds (rotation about its origin).
        let r = pfg::kinematics::so3::exp(&(w0 * h)) * trunk.rotation;
        let t = Pose::from_parts(
            nalgebra::Translation3::from(trunk.translation.vector + v0 * h),
            r,
        );
        let qh: Vec<Real> = q.iter().zip(&qd).map(|(a, b)| a + b * h).collect();
        robot.body_poses(&qh).iter().map(|p| t * p).collect()
    };
    let h = 1e-6;
    let (plus, minus) = (at(h), at(-h));
    for k in 0..robot.bodies.len() {
        let v_fd = (plus[k].translation.vector - minus[k].translation.vector) / (2.0 * h);
        let w_fd = pfg::kinematics::so3::log(&(plus[k].rotation * minus[k].rotation.inverse()))
            / (2.0 * h);
        assert!(
            (v_fd - tw[k].1).norm() < 1e-6,
            "body {k}: v {:?} vs {:?}",
            v_fd,
            tw[k].1
        );
        assert!(
            (w_fd - tw[k].0).norm() < 1e-6,
            "body {k}: ω {:?} vs {:?}",
            w_fd,
            tw[k].0
        );
    }
}

fn run_random(sim: &mut BatchSim, steps: usize) -> Vec<Vec<Real>> {
    let dof = sim.robot().dof();
    let q0 = sim.nominal_state().q.clone();
    let mut out = Vec::new();
    for k in 0..steps {
        let targets: Vec<Real> = (0..sim.num_envs() * dof)
            .map(|i| q0[i % dof] + 0.3 * ((k * 7 + i * 13) as Real * 0.37).sin())
            .collect();
        sim.step(&targets).unwrap();
        for r in sim.readouts() {
            let mut v = r.q.clone();
            v.extend(r.trunk_pose.translation.vector.iter());
            v.extend(r.tau.iter());
            v.extend(r.disturbance.trunk_force.iter());
            out.push(v);
        }
    }
    out
}

#[test]
fn same_seed_same_trajectory_for_any_thread_count() {
    let opts = BatchSimOptions {
        num_envs: 4,
        seed: 7,
        ..Default::default()
    };
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let a = one.install(|| {
        let mut s = BatchSim::new(SimRobot::aliengo_z1(), opts.clone()).unwrap();
        run_random(&mut s, 60)
    });
    let b = two.install(|| {
        let mut s = BatchSim::new(SimRobot::aliengo_z1(), opts.clone()).unwrap();
        run_random(&mut s, 60)
    });
    assert_eq!(a, b, "same seed must give bit-identical trajectories");
    let mut other = opts.clone();
    other.seed = 8;
    let c = two.install(|| {
        let mut s = BatchSim::new(SimRobot::aliengo_z1(), other).unwrap();
        run_random(&mut s, 60)
    });
    assert_ne!(a, c, "another seed must change the randomization");
}

#[test]
fn huge_force_resets_the_env_with_a_report() {
    let mut sim = BatchSim::new(SimRobot::aliengo_z1(), quiet(2)).unwrap();
    let q0 = sim.nominal_state().q.clone();
    let kick = Disturbance {
        trunk_force: pfg::math::Vec3::new(1e9, 0.0, 1e9),
        ..Default::default()
    };
    let d = sim.step_one_with(0, &q0, &kick).unwrap();
    assert!(
        d.is_some(),
        "a 1e9 N force must be reported as a divergence"
    );
    // Env 0 is back at the nominal state (no reset noise here; rapier keeps f32).
    let r = sim.readout(0);
    let nominal = sim.nominal_state();
    for (got, want) in r.q.iter().zip(&nominal.q) {
        assert!((got - want).abs() < 1e-6, "q {:?} vs {:?}", r.q, nominal.q);
    }
    assert!(r.qd.iter().all(|v| *v == 0.0), "{:?}", r.qd);
    assert!(
        (r.trunk_pose.translation.vector - nominal.trunk_pose.translation.vector).norm() < 1e-5,
        "env 0 was not reset"
    );
    assert_eq!(sim.world(0).steps(), 0);
    // The batch keeps stepping; the other env is untouched.
    let all: Vec<Real> = q0.iter().chain(q0.iter()).cloned().collect();
    assert!(sim.step(&all).unwrap().diverged.is_empty());
    // NaN targets are bad input, reported with the env and joint.
    let mut bad = all.clone();
    bad[q0.len() + 3] = Real::NAN;
    let e = sim.step(&bad).unwrap_err().to_string();
    assert!(e.contains("env 1") && e.contains("FL_hip_joint"), "{e}");
    let e = sim.step(&all[..5]).unwrap_err().to_string();
    assert!(e.contains("PD targets"), "{e}");
}

/// The simulator's collision counts recomputed with parry from env `env`'s body poses: the
/// penetrating points (`dist < 0`) of every contact manifold between a non-foot collider and
/// the ground half-space `z ≤ 0` (trunk or link), and between an arm collider and a trunk or
/// leg collider of a body not joined to it by a joint (the pairs the simulator's collision
/// groups and joints leave in).
fn recount(sim: &BatchSim, env: usize) -> CollisionCounts {
    use rapier3d::parry::query::PersistentQueryDispatcher;
    use rapier3d::parry::query::{ContactManifold, DefaultQueryDispatcher};
    use rapier3d::parry::shape::HalfSpace;
    let robot = sim.robot();
    let world = sim.world(env);
    let mut colliders = Vec::new();
    for (k, b) in robot.bodies.iter().enumerate() {
        for (ci, (_, c)) in b.collisions.iter().enumerate() {
            if robot.feet.iter().any(|f| f.body == k && f.collision == ci) {
                continue;
            }
            let (builder, fix) = collider_for(&c.shape).unwrap();
            let pose = to_gpose(&(world.body_pose(k) * c.origin * fix));
            colliders.push((k, b.class, pose, builder.shape));
        }
    }
    let points = |p1: &rapier3d::math::Pose,
                  g1: &dyn rapier3d::parry::shape::Shape,
                  p2: &rapier3d::math::Pose,
                  g2: &dyn rapier3d::parry::shape::Shape|
     -> u32 {
        let mut manifolds: Vec<ContactManifold<(), ()>> = Vec::new();
        DefaultQueryDispatcher
            .contact_manifolds(&p1.inv_mul(p2), g1, g2, 0.0, &mut manifolds, &mut None)
            .unwrap();
        manifolds
            .iter()
            .map(|m| m.points.iter().filter(|p| p.dist < 0.0).count() as u32)
            .sum()
    };
    let ground = HalfSpace::new(rapier3d::math::Vector::Z);
    let origin = rapier3d::math::Pose::IDENTITY;
    let joined = |a: usize, b: usize| {
        robot
            .joints
            .iter()
            .any(|j| (j.parent, j.child) == (a, b) || (j.parent, j.child) == (b, a))
    };
    let mut c = CollisionCounts::default();
    for (i, (ka, ca, pa, ga)) in colliders.iter().enumerate() {
        let n = points(&origin, &ground, pa, &**ga);
        if *ca == BodyClass::Trunk {
            c.trunk_ground += n;
        } else {
            c.link_ground += n;
        }
        for (kb, cb, pb, gb) in &colliders[i + 1..] {
            if (*ca == BodyClass::Arm) != (*cb == BodyClass::Arm) && !joined(*ka, *kb) {
                c.arm_body += points(pa, &**ga, pb, &**gb);
            }
        }
    }
    c
}

#[test]
fn trunk_on_the_ground_counts_as_a_collision() {
    let mut sim = BatchSim::new(SimRobot::aliengo_z1(), quiet(1)).unwrap();
    let mut s = sim.nominal_state().clone();
    // The legs folded up over the trunk (thigh at π points the thigh up, the calf then folds
    // back at the knee) and the trunk level, 5 cm over the ground: its 0.112 m box reaches
    // 6 mm into the ground, the hip cylinders (radius 0.046) stay 4 mm above it, the arm is
    // at home. The box's bottom face is the contact: its four corners, and nothing else.
    let joints = sim.robot().joints.clone();
    for (q, j) in s.q.iter_mut().zip(&joints) {
        if j.name.ends_with("_thigh_joint") {
            *q = std::f64::consts::PI;
        }
    }
    s.trunk_pose.translation.z = 0.05;
    sim.reset_to(0, &s).unwrap();
    let q0 = s.q.clone();
    sim.step(&q0).unwrap();
    let r = sim.readout(0);
    let corners = CollisionCounts {
        trunk_ground: 4,
        link_ground: 0,
        arm_body: 0,
    };
    assert_eq!(r.collisions, corners);
    assert_eq!(recount(&sim, 0), corners);
    assert!(r.feet.iter().all(|f| !f.contact), "{:?}", r.feet);
    // Lowered to 4 cm with the legs at the nominal stance, the bottom face still gives its
    // four corners, while the leg links now reach into the ground too, as many points as
    // parry finds at the step's end poses. (The trunk moves during the step: at its end pose
    // two of the corners no longer penetrate; the simulator counts the last substep's contact
    // points, those with an impulse included.)
    let mut s = sim.nominal_state().clone();
    s.trunk_pose.translation.z = 0.04;
    sim.reset_to(0, &s).unwrap();
    let q0 = s.q.clone();
    sim.step(&q0).unwrap();
    let c = sim.readout(0).collisions;
    let again = recount(&sim, 0);
    assert_eq!((c.trunk_ground, c.arm_body), (4, 0), "{c:?}");
    assert!(c.link_ground > 0, "{c:?}");
    assert_eq!(
        (again.link_ground, again.arm_body),
        (c.link_ground, 0),
        "{again:?}"
    );
}

#[test]
fn a_drop_reports_clearance_air_time_and_touchdown_impulse() {
    let mut opts = quiet(1);
    opts.drop_height = 0.05;
    let mut sim = BatchSim::new(SimRobot::aliengo_z1(), opts).unwrap();
    let q0 = sim.nominal_state().q.clone();
    let start = sim.readout(0).clone();
    for f in &start.feet {
        assert!(
            (f.clearance - 0.05).abs() < 1e-4,
            "clearance {}",
            f.clearance
        );
        assert!(!f.contact);
    }
    let trace = hold(&mut sim, &q0, 1.0);
    // Nothing but the feet ever touches: no collision on any step, and no foot in contact
    // before the first touchdown (√(2h/g) ≈ 0.10 s) or without all four after 1 s.
    let first = trace
        .iter()
        .position(|(_, r)| r.feet.iter().any(|f| f.contact))
        .unwrap();
    assert!(
        trace[first].0 >= 0.06,
        "a foot touched down at {} s",
        trace[first].0
    );
    for (t, r) in &trace {
        assert_eq!(r.collisions.total(), 0, "{t} s: {:?}", r.collisions);
    }
    let mut touchdown = [None; 4];
    for (t, r) in &trace {
        for (i, f) in r.feet.iter().enumerate() {
            if f.touchdown_impulse > 0.0 && touchdown[i].is_none() {
                touchdown[i] = Some((*t, f.touchdown_impulse, f.touchdown_air_time));
            }
        }
    }
    // Free fall of 5 cm takes √(2h/g) ≈ 0.10 s; each foot lands once with a positive impulse
    // and reports the swing time it ended.
    for (i, td) in touchdown.iter().enumerate() {
        let (t, impulse, air) = td.unwrap_or_else(|| panic!("foot {i} never touched down"));
        assert!((0.06..=0.2).contains(&t), "foot {i} touched down at {t} s");
        assert!(impulse > 0.0);
        assert!((air - t).abs() < 1e-9, "air time {air} vs {t}");
    }
    let last = &trace.last().unwrap().1;
    assert!(
        last.feet
            .iter()
            .all(|f| f.contact && f.air_time == 0.0 && f.contact_time > 0.5)
    );
}

#[test]
fn arm_folded_onto_the_trunk_counts_as_a_collision() {
    let mut sim = BatchSim::new(SimRobot::aliengo_z1(), quiet(1)).unwrap();
    let arm = sim.robot().arm_joint_indices();
    let mut s = sim.nominal_state().clone();
    // Shoulder pitched fully forward-down with the elbow straight (found by a sweep; the home
    // pose touches nothing): the wrist (link06) reaches into the trunk box and the arm base.
    s.q[arm[1]] = 2.9;
    s.q[arm[2]] = 0.0;
    sim.reset_to(0, &s).unwrap();
    let q = s.q.clone();
    sim.step(&q).unwrap();
    let c = sim.readout(0).collisions;
    assert!(c.arm_body > 0, "{c:?}");
    assert_eq!(c.trunk_ground + c.link_ground, 0, "{c:?}");
    // As many points as parry finds between the arm and the trunk and legs at the poses.
    assert_eq!(recount(&sim, 0), c);
}

#[test]
fn randomization_and_perturbations_are_applied_and_exposed() {
    let opts = BatchSimOptions {
        num_envs: 3,
        seed: 3,
        ..Default::default()
    };
    let mut sim = BatchSim::new(SimRobot::aliengo_z1(), opts).unwrap();
    let nominal = SimRobot::aliengo_z1();
    let m = sim.world(0).arm_link_masses();
    assert_eq!(m.len(), 6);
    let arm_nominal: Vec<Real> = nominal
        .bodies
        .iter()
        .filter(|b| b.class == BodyClass::Arm)
        .map(|b| b.inertial.mass)
        .collect();
    assert!(
        m.iter()
            .zip(&arm_nominal)
            .any(|(a, b)| (a - b).abs() > 1e-3)
    );
    let f = sim.world(0).params().friction;
    assert!((0.5..=1.25).contains(&f));
    let q0 = sim.nominal_state().q.clone();
    let all: Vec<Real> = (0..3).flat_map(|_| q0.clone()).collect();
    sim.step(&all).unwrap();
    let d = sim.readout(0).disturbance;
    assert!(d.ee_force.norm() > 0.0 && d.ee_force.norm() <= 10.0);
    assert!(d.trunk_torque.norm() <= 4.0);
}

#[test]
fn vendor_urdf_builds_and_stands() {
    let Some(path) = common::vendor_file(
        "aliengo_z1/aliengo_z1_nomesh.urdf",
        "vendor_urdf_builds_and_stands",
    ) else {
        return;
    };
    let model = RobotModel::from_urdf_file(&path).unwrap();
    let robot = SimRobot::new(&model, &RobotOptions::default()).unwrap();
    assert_eq!(robot.dof(), 18);
    assert_eq!(robot.arm_joint_indices().len(), 6);
    let builtin = SimRobot::aliengo_z1();
    assert!(
        (robot.total_mass - builtin.total_mass).abs() < 0.05,
        "{} vs {}",
        robot.total_mass,
        builtin.total_mass
    );
    let mut sim = BatchSim::new(robot, quiet(1)).unwrap();
    let q0 = sim.nominal_state().q.clone();
    let trace = hold(&mut sim, &q0, 2.0);
    let r = &trace.last().unwrap().1;
    assert!(r.trunk_pose.translation.z > 0.25 && r.projected_gravity.z < -0.98);
}

#[test]
fn bad_robot_options_are_named() {
    let model = pfg::kinematics::robots::aliengo_z1();
    let mut o = RobotOptions::default();
    o.feet[0] = "FR_toe".into();
    let e = SimRobot::new(&model, &o).unwrap_err().to_string();
    assert!(e.contains("FR_toe"), "{e}");
    let mut o = RobotOptions::default();
    o.feet[0] = "FR_calf".into();
    let e = SimRobot::new(&model, &o).unwrap_err().to_string();
    assert!(e.contains("sphere"), "{e}");
    let mut opts = quiet(1);
    opts.sim.dt = -1.0;
    assert!(
        BatchSim::new(SimRobot::aliengo_z1(), opts)
            .err()
            .unwrap()
            .to_string()
            .contains("dt")
    );
    let toml_err = toml::from_str::<SimOptions>("dt = 0.005\nsubsteps = 3")
        .unwrap_err()
        .to_string();
    assert!(toml_err.contains("substeps"), "{toml_err}");
}

#[test]
fn implicit_pd_torque_is_the_pd_law_at_the_end_of_the_step() {
    // The default drive is backward Euler: the torque a leg joint (no feedforward) received is
    // Kp (q* − q⁺) − Kd q̇⁺ on the state the step ended in, which is the readout's state.
    assert_eq!(
        SimOptions::default().pd.integration,
        PdIntegration::Implicit
    );
    let mut sim = BatchSim::new(SimRobot::aliengo_z1(), quiet(1)).unwrap();
    let mut q = sim.nominal_state().q.clone();
    let legs: Vec<usize> = (0..sim.robot().dof())
        .filter(|&k| !sim.robot().joints[k].is_arm)
        .collect();
    for (i, &k) in legs.iter().enumerate() {
        q[k] += 0.1 * ((i as Real) * 1.3).sin();
    }
    let gains = sim.options().sim.pd.leg;
    let mut checked = 0;
    for (_, r) in hold(&mut sim, &q, 0.4) {
        for &k in &legs {
            let law = gains.kp * (q[k] - r.q[k]) - gains.kd * r.qd[k];
            if law.abs() < sim.robot().joints[k].effort {
                assert!(
                    (r.tau[k] - law).abs() < 1e-9,
                    "joint {k}: τ {} vs the PD law on the end state {law}",
                    r.tau[k]
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 100, "only {checked} unsaturated samples");
    // And what rapier integrates is that PD: the joint1 step response at 10 ms steps follows
    // the explicit PD integrated finely (1 ms × 20), the continuous-time reference; a wrong
    // gain or sign would not.
    let fine = SimOptions {
        dt: 0.001,
        decimation: 20,
        pd: PdOptions {
            integration: PdIntegration::Explicit,
            ..PdOptions::default()
        },
        ..SimOptions::default()
    };
    let (e_fine, e_new) = (
        checks::arm_step(&fine).unwrap(),
        checks::arm_step(&SimOptions::default()).unwrap(),
    );
    // (0.127 vs 0.105 rad of the 0.5 rad step: backward Euler responds a little faster.)
    assert!(
        (e_fine.0 - e_new.0).abs() < 0.03,
        "joint1 error after 0.2 s: {} (1 ms explicit) vs {} (10 ms implicit)",
        e_fine.0,
        e_new.0
    );
}

#[test]
fn torque_limit_binds_where_the_pd_saturates() {
    // A 1.5 rad step on a thigh asks for 120 N·m from Kp 80; the effort limit caps it (the
    // joint is then driven explicitly with the clamped torque), and per-joint gains apply.
    let mut opts = quiet(1);
    opts.sim
        .pd
        .overrides
        .insert("joint1".into(), Gains { kp: 0.0, kd: 1.0 });
    let mut sim = BatchSim::new(SimRobot::aliengo_z1(), opts).unwrap();
    let robot = sim.robot().clone();
    let thigh = robot.joint_index("FR_thigh_joint").unwrap();
    let j1 = robot.joint_index("joint1").unwrap();
    let mut q = sim.nominal_state().q.clone();
    let start = q.clone();
    q[thigh] += 1.5;
    q[j1] += 0.5;
    let trace = hold(&mut sim, &q, 0.1);
    let limit = robot.joints[thigh].effort;
    let first = &trace[0].1;
    assert!(
        (first.tau[thigh].abs() - limit).abs() < 1e-9,
        "saturated thigh τ {} vs limit {limit}",
        first.tau[thigh]
    );
    for (_, r) in &trace {
        for (k, j) in robot.joints.iter().enumerate() {
            assert!(
                r.tau[k].abs() <= j.effort * 1.05,
                "{}: τ {}",
                j.name,
                r.tau[k]
            );
        }
    }
    // Kp 0 on joint1: its target does not pull it (only the yaw-free feedforward acts).
    let moved = (trace.last().unwrap().1.q[j1] - start[j1]).abs();
    assert!(
        moved < 0.02,
        "joint1 with Kp 0 moved {moved} rad toward its target"
    );
}

#[test]
fn drop_and_push_outcomes_match_the_reference_settings() {
    // The outcome class of each scenario is the same under the defaults (implicit PD, 10 ms × 2)
    // as under the reference settings every earlier figure used (explicit PD, 5 ms × 4).
    let new = SimOptions::default();
    let old = SimOptions::reference();
    assert_ne!(new, old);
    use checks::Outcome::{Falls, Stands};
    for (what, expected, run) in [
        (
            "drop 0.1 m",
            Stands,
            Box::new(|s: &SimOptions| checks::drop(s, 0.1))
                as Box<dyn Fn(&SimOptions) -> pfg::Result<checks::Outcome>>,
        ),
        (
            "drop 0.5 m",
            Stands,
            Box::new(|s: &SimOptions| checks::drop(s, 0.5)),
        ),
        (
            "push 0.5 m/s",
            Stands,
            Box::new(|s: &SimOptions| checks::push(s, 0.5)),
        ),
        (
            "push 3 m/s",
            Falls,
            Box::new(|s: &SimOptions| checks::push(s, 3.0)),
        ),
    ] {
        let (a, b) = (run(&old).unwrap(), run(&new).unwrap());
        assert_eq!(a, expected, "{what} under the reference settings");
        assert_eq!(b, a, "{what}: defaults {b:?}, reference {a:?}");
    }
    // And the stance and PD step of the two agree.
    let (s_old, s_new) = (
        checks::stance(&old, 10.0).unwrap(),
        checks::stance(&new, 10.0).unwrap(),
    );
    assert!(
        (s_old.height - s_new.height).abs() < 0.005,
        "{s_old:?} vs {s_new:?}"
    );
    assert!((s_new.force_ratio - 1.0).abs() < 0.05 && s_new.feet_planted);
    let (e_old, e_new) = (
        checks::arm_step(&old).unwrap(),
        checks::arm_step(&new).unwrap(),
    );
    assert!(
        e_new.1 < 0.01 && e_old.1 < 0.01,
        "settled errors {e_old:?} / {e_new:?}"
    );
    assert!(
        (e_new.0 - e_old.0).abs() < 0.05,
        "0.2 s errors {e_old:?} / {e_new:?}"
    );
}

#[test]
fn explicit_pd_is_what_needs_the_short_substeps() {
    // The reason for the implicit default: at one 20 ms step the explicit PD on the light wrist
    // links is unstable, the implicit one holds the stance.
    let explicit = SimOptions {
        dt: 0.02,
        decimation: 1,
        pd: PdOptions {
            integration: PdIntegration::Explicit,
            ..PdOptions::default()
        },
        ..SimOptions::default()
    };
    let bad = checks::stance(&explicit, 2.0);
    let ok = checks::stance(&SimOptions::default(), 2.0).unwrap();
    assert!(
        bad.as_ref()
            .map(|s| s.height_drift > 0.01 || !s.feet_planted)
            .unwrap_or(true),
        "explicit PD at 20 ms held: {bad:?}"
    );
    assert!(ok.height_drift < 0.01 && ok.feet_planted, "{ok:?}");
}

#[test]
fn stiff_arm_gains_settle_only_with_the_implicit_drive() {
    // At the default 10 ms steps the explicit PD still works at the default gains, but not at
    // stiffer ones: with Kp 300 / Kd 3 on the arm a 0.5 rad step of joint1 keeps oscillating
    // (about 0.02 rad after 1 s), while the implicit drive settles.
    let at = |integration: PdIntegration| {
        let mut s = SimOptions::default();
        s.pd.integration = integration;
        s.pd.arm = Gains { kp: 300.0, kd: 3.0 };
        checks::arm_step(&s).unwrap().1
    };
    let (explicit, implicit) = (at(PdIntegration::Explicit), at(PdIntegration::Implicit));
    assert!(
        explicit > 0.01,
        "explicit PD at 10 ms settled to {explicit} rad"
    );
    assert!(implicit < 1e-3, "implicit PD left {implicit} rad");
}

#[test]
fn foot_state_machine_counts_flight_and_stance() {
    let dt = 0.02;
    let mut m = FootMemory {
        contact: true,
        ..Default::default()
    };
    // Standing: contact time grows, air time stays 0, no touchdown.
    for k in 1..=3 {
        let s = advance_foot(m, true, dt);
        assert_eq!(s.touchdown, None);
        assert!((s.memory.contact_time - k as Real * dt).abs() < 1e-12);
        assert_eq!(s.memory.air_time, 0.0);
        m = s.memory;
    }
    // Lift-off: contact time resets, air time grows for 5 steps.
    for k in 1..=5 {
        let s = advance_foot(m, false, dt);
        assert_eq!(s.touchdown, None);
        assert!(!s.memory.contact);
        assert_eq!(s.memory.contact_time, 0.0);
        assert!((s.memory.air_time - k as Real * dt).abs() < 1e-12);
        m = s.memory;
    }
    // Touchdown: the flight of 5 steps plus this one is reported once, stance restarts.
    let s = advance_foot(m, true, dt);
    assert!((s.touchdown.unwrap() - 6.0 * dt).abs() < 1e-12);
    assert!((s.memory.contact_time - dt).abs() < 1e-12);
    assert_eq!(s.memory.air_time, 0.0);
    assert!(s.memory.contact);
    let again = advance_foot(s.memory, true, dt);
    assert_eq!(again.touchdown, None);
}

#[test]
fn drive_is_implicit_inside_the_torque_limit_and_clamped_outside() {
    let g = JointGains {
        kp: 20.0,
        kd: 0.5,
        tau_max: 10.0,
    };
    // τ = 20 (0.3 − 0.1) − 0.5 · 2 + 1 = 4: inside the limit.
    assert!((g.pd(0.3, 0.1, 2.0, 1.0) - 4.0).abs() < 1e-12);
    let inside = g.choose(true, 0.3, 0.1, 2.0, 1.0);
    assert!(inside.implicit);
    assert_eq!(
        inside.explicit, 1.0,
        "implicit: only the feedforward is explicit"
    );
    // The explicit mode applies the whole law.
    let explicit = g.choose(false, 0.3, 0.1, 2.0, 1.0);
    assert!(!explicit.implicit);
    assert!((explicit.explicit - 4.0).abs() < 1e-12);
    // τ = 20 · 1 = 20 > 10: saturated, explicit and clamped in either mode.
    for mode in [true, false] {
        let sat = g.choose(mode, 1.0, 0.0, 0.0, 0.0);
        assert!(!sat.implicit);
        assert_eq!(sat.explicit, 10.0);
        assert_eq!(g.choose(mode, -1.0, 0.0, 0.0, 0.0).explicit, -10.0);
    }
}

#[test]
fn divergence_check_names_what_went_wrong() {
    let limits = ExplosionLimits::default();
    let origin = pfg::math::Vec3::zeros();
    let ok = Readout {
        q: vec![0.0; 3],
        qd: vec![0.0; 3],
        tau: vec![0.0; 3],
        ..Default::default()
    };
    assert_eq!(check_readout(&ok, &limits, &origin), Ok(()));
    let mut nan = ok.clone();
    nan.qd[1] = Real::NAN;
    assert_eq!(
        check_readout(&nan, &limits, &origin),
        Err(Divergence::NonFinite("joint state"))
    );
    let mut fast = ok.clone();
    fast.qd[2] = -2.0 * limits.max_joint_speed;
    match check_readout(&fast, &limits, &origin) {
        Err(Divergence::Limit { what, value, limit }) => {
            assert_eq!(what, "joint speed");
            assert_eq!(value, 2.0 * limits.max_joint_speed);
            assert_eq!(limit, limits.max_joint_speed);
        }
        other => panic!("expected a joint-speed limit, got {other:?}"),
    }
    let far = pfg::math::Vec3::new(limits.max_distance + 1.0, 0.0, 0.0);
    assert!(matches!(
        check_readout(&ok, &limits, &far),
        Err(Divergence::Limit {
            what: "trunk distance from its reset position",
            ..
        })
    ));
}

#[test]
fn leg_mounts_keep_the_model_mass_and_hold_to_the_trunk() {
    // `Articulation::Legs` puts each leg in its own multibody on a mount that a fixed joint
    // holds to the trunk; the mounts' mass comes out of the trunk, so the simulated bodies
    // carry the model's mass and centre of mass.
    assert_eq!(SimOptions::default().articulation, Articulation::Whole);
    let mut opts = quiet(2);
    opts.sim.articulation = Articulation::Legs;
    let mut sim = BatchSim::new(SimRobot::aliengo_z1(), opts).unwrap();
    let model_mass = sim.robot().total_mass;
    for i in 0..2 {
        let (m, c) = sim.world(i).simulated_mass_and_com();
        let (c_model, _) = sim.world(i).center_of_mass();
        assert!(
            (m - model_mass).abs() < 1e-4 * model_mass,
            "simulated {m} kg vs model {model_mass} kg"
        );
        assert!((c - c_model).norm() < 1e-5, "COM {c:?} vs {c_model:?}");
    }
    // The fixed joints are solved iteratively: in the stance they give a little under the
    // legs' load, under 4 s of sinusoids on every joint (the bench's workload) more. These
    // bounds are the residual measured on 2026-12-16 with rapier 0.36.1 at the default solver
    // settings (1 s stance ~1e-3 rad; sinusoids 3.6 mm / 0.019 rad) with some margin: what
    // the readout's kinematics do not see. Another rapier version or solver setting moves
    // them; the test then says by how much.
    let mut stance = MountResidual::default();
    let mut moving = MountResidual::default();
    for k in 0..250 {
        let t = if k < 50 {
            (0..2).flat_map(|_| sim.nominal_state().q.clone()).collect()
        } else {
            checks::sinusoid_targets(&sim, k)
        };
        let rep = sim.step(&t).unwrap();
        assert!(rep.diverged.is_empty());
        let worst = if k < 50 { &mut stance } else { &mut moving };
        for i in 0..2 {
            let r = sim.world(i).mount_residual();
            worst.translation = worst.translation.max(r.translation);
            worst.rotation = worst.rotation.max(r.rotation);
        }
    }
    assert!(
        stance.translation > 0.0 && stance.translation < 5e-4 && stance.rotation < 3e-3,
        "stance mount residual {stance:?}"
    );
    assert!(
        moving.translation < 5e-3 && moving.rotation < 3e-2,
        "mount residual under sinusoids {moving:?}"
    );
    // With one multibody there is nothing to hold.
    let whole = BatchSim::new(SimRobot::aliengo_z1(), quiet(1)).unwrap();
    assert_eq!(whole.world(0).mount_residual(), MountResidual::default());
}

#[test]
fn every_articulation_stands_and_tracks_the_same_stance() {
    // The same robot, three groupings of its joints into multibodies: the stance is the same
    // to a millimetre and the feet carry m·g.
    let (mut heights, mut joints) = (Vec::new(), Vec::<Vec<Real>>::new());
    for a in [Articulation::Whole, Articulation::Legs, Articulation::Limbs] {
        let mut opts = quiet(1);
        opts.sim.articulation = a;
        let mut sim = BatchSim::new(SimRobot::aliengo_z1(), opts).unwrap();
        let q0 = sim.nominal_state().q.clone();
        let r = hold(&mut sim, &q0, 2.0).pop().unwrap().1;
        let force: Real = r.feet.iter().map(|f| f.normal_force).sum();
        let mg = sim.robot().total_mass * 9.81;
        assert!(
            (force - mg).abs() < 0.05 * mg,
            "{a:?}: Σ foot force {force} vs m·g {mg}"
        );
        heights.push(r.trunk_pose.translation.z);
        joints.push(r.q.clone());
    }
    let spread = heights.iter().cloned().fold(Real::MIN, Real::max)
        - heights.iter().cloned().fold(Real::MAX, Real::min);
    assert!(spread < 2e-3, "stance heights {heights:?}");
    // The joints settle near where the single multibody's do (the same PD sag under the
    // load, less what the mounts give: 8.9e-3 rad at most, measured 2026-12-16).
    for (q, a) in joints[1..].iter().zip(["legs", "limbs"]) {
        let d = q
            .iter()
            .zip(&joints[0])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, Real::max);
        assert!(
            d < 0.015,
            "{a}: joints {d} rad from the whole multibody's stance"
        );
    }
}

/// The leg and arm joints split the robot's actuated joints: 12 leg and 6 arm joints of the
/// Aliengo + Z1, disjoint, together every joint, each group in joint order.
#[test]
fn leg_and_arm_joints_partition_the_actuated_joints() {
    let robot = SimRobot::aliengo_z1();
    let legs = robot.leg_joint_indices();
    let arm = robot.arm_joint_indices();
    assert_eq!((legs.len(), arm.len()), (12, 6));
    let mut all: Vec<usize> = legs.iter().chain(&arm).copied().collect();
    all.sort();
    assert_eq!(all, (0..robot.joints.len()).collect::<Vec<_>>());
    assert!(legs.windows(2).all(|w| w[0] < w[1]) && arm.windows(2).all(|w| w[0] < w[1]));
    assert!(legs.iter().all(|&j| !robot.joints[j].is_arm));
    assert!(arm.iter().all(|&j| robot.joints[j].is_arm));
}
