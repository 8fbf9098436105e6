//! The loco-manipulation task: planner, observation layout, reward terms, env behaviour and the
//! evaluation helpers.

mod common;

use pfg::kinematics::se3;
use pfg::math::{Pose, Real, Vec3, pose_from_xyz_rpy};
use pfg::rl::VecEnv;
use pfg::sim::{Readout, SimRobot};
use pfg::task::planner::{
    EeTrajectory, PlannerOptions, cubic_scaling, curriculum_level, proj_frame, sample_end_pose,
    toward_init, trunk_origin_in_proj, uniform_rotation,
};
use pfg::task::rewards::{self, PoseError, RewardContext, RewardParams, VelocityCommand};
use pfg::task::{ACTOR_ITEMS, CRITIC_ITEMS, LocoManip, LocoManipConfig, Stream};
use rand::SeedableRng;

fn close(a: &Pose, b: &Pose) -> Real {
    (a.to_homogeneous() - b.to_homogeneous()).amax()
}

#[test]
fn planner_starts_at_init_ends_at_end_with_zero_velocity() {
    let init = pose_from_xyz_rpy([0.3, 0.0, 0.6], [0.1, 0.2, -0.3]);
    let end = pose_from_xyz_rpy([0.5, -0.3, 0.2], [2.0, -0.7, 1.4]);
    let tr = EeTrajectory::new(init, end, 3.0);
    assert!(close(&tr.pose(0.0), &init) < 1e-12);
    assert!(close(&tr.pose(3.0), &end) < 1e-9);
    assert!(close(&tr.pose(7.0), &end) < 1e-9, "holds after the end");
    assert!(tr.body_twist(0.0).norm() < 1e-12);
    assert!(tr.body_twist(3.0).norm() < 1e-12);
    // The planned body twist is the derivative of the pose: T⁻¹ Ṫ by central differences.
    for &t in &[0.4, 1.5, 2.7] {
        let h = 1e-5;
        let d = se3::log(&(tr.pose(t).inverse() * tr.pose(t + h))) / h;
        let d2 = se3::log(&(tr.pose(t - h).inverse() * tr.pose(t))) / h;
        let fd = (d + d2) * 0.5;
        assert!((fd - tr.body_twist(t)).norm() < 1e-5, "t = {t}");
    }
    // s(τ) = 3τ² − 2τ³ is monotone with s(½) = ½.
    assert!((cubic_scaling(1.5, 3.0).0 - 0.5).abs() < 1e-12);
    let mut last = -1.0;
    for k in 0..=100 {
        let s = cubic_scaling(k as Real * 0.03, 3.0).0;
        assert!(s >= last);
        last = s;
    }
}

#[test]
fn proj_frame_keeps_yaw_and_drops_roll_pitch_and_height() {
    let trunk = pose_from_xyz_rpy([1.0, -2.0, 0.4], [0.2, -0.15, 0.9]);
    let p = proj_frame(&trunk);
    assert!((p.translation.vector - Vec3::new(1.0, -2.0, 0.0)).norm() < 1e-12);
    let z = p.rotation * Vec3::z();
    assert!((z - Vec3::z()).norm() < 1e-12, "roll and pitch zero");
    let x_trunk = trunk.rotation * Vec3::x();
    let x_proj = p.rotation * Vec3::x();
    let heading = x_trunk.y.atan2(x_trunk.x);
    assert!((x_proj.y.atan2(x_proj.x) - heading).abs() < 1e-12);
    // The trunk origin in its own {Proj} is straight above the origin, at the trunk height.
    let o = trunk_origin_in_proj(&trunk);
    assert!((o - Vec3::new(0.0, 0.0, 0.4)).norm() < 1e-12, "{o:?}");
}

/// Regression: the target ball was centred on the *rotated world position* of the trunk (an
/// isometry times a vector applies only the rotation), so once a robot walked away from the
/// world origin its targets were metres away. With the trunk reset far from the origin and
/// turned, every planned target must stay in the ball around the trunk.
#[test]
fn targets_follow_the_trunk_far_from_the_world_origin() {
    let mut cfg = LocoManipConfig::default();
    cfg.sim.reset_noise.xy = 20.0;
    cfg.planner.duration_s = [0.2, 0.3];
    cfg.planner.hold_s = [0.0, 0.1];
    let n = 4;
    let mut env = LocoManip::new(cfg.clone(), n).unwrap();
    env.reset(11).unwrap();
    let far = (0..n)
        .map(|i| {
            env.sim()
                .readout(i)
                .trunk_pose
                .translation
                .vector
                .xy()
                .norm()
        })
        .fold(0.0, Real::max);
    assert!(
        far > 3.0,
        "reset noise should place a trunk far away: {far}"
    );
    let mut worst: Real = 0.0;
    for _ in 0..100 {
        env.step(&vec![0.0; n * 18]).unwrap();
        for i in 0..n {
            let r = env.sim().readout(i);
            let (t, _) = env.ee_target(i);
            let centre = proj_frame(&r.trunk_pose)
                .transform_point(&trunk_origin_in_proj(&r.trunk_pose).into())
                .coords;
            assert!((centre - r.trunk_pose.translation.vector).norm() < 1e-9);
            worst = worst.max((t.translation.vector - r.trunk_pose.translation.vector).norm());
        }
    }
    // 1 m ball; the path between two poses may bulge a little beyond it.
    assert!(worst < 1.2, "a target {worst} m from its trunk");
    assert!(worst > 0.5, "targets should spread over the ball: {worst}");
}

#[test]
fn targets_lie_in_the_ball_above_ground_with_uniform_rotations() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let opts = pfg::task::planner::PlannerOptions::default();
    let body = Vec3::new(0.0, 0.0, 0.4);
    let mut mean_z_axis = Vec3::zeros();
    let n = 4000;
    for _ in 0..n {
        let t = sample_end_pose(&mut rng, &body, &opts);
        let p = t.translation.vector;
        assert!((p - body).norm() <= 1.0 + 1e-12 && p.z >= opts.min_height);
        mean_z_axis += t.rotation * Vec3::z();
    }
    // A uniform rotation sends z anywhere on the sphere: the mean axis vanishes (σ ≈ 1/√(3n)).
    assert!((mean_z_axis / n as Real).norm() < 0.05);
    let r = uniform_rotation(&mut rng);
    assert!((r.matrix() * r.matrix().transpose() - pfg::math::Mat3::identity()).norm() < 1e-12);
}

#[test]
fn curriculum_pulls_targets_along_the_geodesic_and_ends_at_the_paper_distribution() {
    let init = pose_from_xyz_rpy([0.5, 0.1, 0.6], [0.2, -0.3, 0.4]);
    let end = pose_from_xyz_rpy([-0.2, 0.7, 0.1], [2.5, 0.9, -1.7]);
    assert!(close(&toward_init(&init, &end, 1.0), &end) < 1e-12);
    assert!(close(&toward_init(&init, &end, 0.0), &init) < 1e-12);
    assert!(close(&toward_init(&init, &end, 7.0), &end) < 1e-12);
    let pair = |a: &Pose, b: &Pose| {
        (
            (a.translation.vector - b.translation.vector).norm(),
            pfg::kinematics::so3::log(&(a.rotation.inverse() * b.rotation)).norm(),
        )
    };
    let (d, theta) = pair(&init, &end);
    for l in [0.25, 0.5, 0.8] {
        let m = toward_init(&init, &end, l);
        let (dm, tm) = pair(&init, &m);
        let (dr, tr) = pair(&m, &end);
        // On the segment and on the geodesic: distances split as λ : 1 − λ.
        assert!((dm - l * d).abs() < 1e-12 && (dr - (1.0 - l) * d).abs() < 1e-12);
        assert!((tm - l * theta).abs() < 1e-9 && (tr - (1.0 - l) * theta).abs() < 1e-9);
    }
    // The level ramps linearly from the start value and is 1 when off or over.
    let mut o = PlannerOptions::default();
    assert_eq!(curriculum_level(&o, 0), 1.0);
    o.curriculum_iterations = 100;
    o.curriculum_start = 0.2;
    assert!((curriculum_level(&o, 0) - 0.2).abs() < 1e-12);
    assert!((curriculum_level(&o, 50) - 0.6).abs() < 1e-12);
    assert_eq!(curriculum_level(&o, 100), 1.0);
    // Outside training the env draws from the paper's distribution; the runner's progress
    // sets the level.
    let cfg = LocoManipConfig {
        planner: o,
        ..Default::default()
    };
    let mut env = LocoManip::new(cfg, 1).unwrap();
    assert_eq!(env.target_level(), 1.0);
    env.set_training_progress(25);
    assert!((env.target_level() - 0.4).abs() < 1e-12);
}

/// The arm-FK target distribution is the evaluation's: drawn on the nominal trunk whatever
/// the trunk's pose, with the eval targets' mean and spread, each the FK of an in-limit arm
/// configuration (reachable by construction), where many of the paper's ball targets lie
/// beyond the arm's reach.
#[test]
fn arm_fk_targets_follow_the_evaluation_distribution_and_are_reachable() {
    use pfg::kinematics::ArmFeasibility;
    use pfg::task::eval::{EvalOptions, pose_targets};
    use pfg::task::planner::{TargetDistribution, TargetSampler};
    let fs = ArmFeasibility::aliengo_z1();
    let env = LocoManip::new(quiet_cfg(), 1).unwrap();
    let nominal = env.sim().nominal_state().trunk_pose;
    let opts = PlannerOptions::default();
    let draw = |d: TargetDistribution, trunk: &Pose, n: usize, seed: u64| {
        let s = TargetSampler::new(d, fs.chain(), fs.mount(), &nominal);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| s.sample(&mut rng, trunk, &opts))
            .collect::<Vec<Pose>>()
    };
    // Independent of where the trunk is: the targets sit on the nominal trunk.
    let moved = pose_from_xyz_rpy([3.0, -2.0, 0.3], [0.2, -0.1, 1.0]);
    let a = draw(TargetDistribution::ArmFk, &nominal, 50, 9);
    let b = draw(TargetDistribution::ArmFk, &moved, 50, 9);
    assert!(a.iter().zip(&b).all(|(x, y)| close(x, y) == 0.0));
    // Same distribution as the evaluation's 5000 targets: mean position within a few
    // standard errors, per axis.
    let n = 3000;
    let ours = draw(TargetDistribution::ArmFk, &nominal, n, 1);
    let eval = pose_targets(
        &pfg::kinematics::ArmFeasibility::aliengo_z1(),
        &nominal,
        &EvalOptions {
            targets: n,
            ..EvalOptions::default()
        },
    );
    for axis in 0..3 {
        let stats = |v: &[Pose]| {
            let x: Vec<Real> = v.iter().map(|p| p.translation.vector[axis]).collect();
            let m = x.iter().sum::<Real>() / x.len() as Real;
            let sd = (x.iter().map(|y| (y - m).powi(2)).sum::<Real>() / x.len() as Real).sqrt();
            (m, sd)
        };
        let ((m1, s1), (m2, s2)) = (stats(&ours), stats(&eval));
        let se = (s1 * s1 / n as Real + s2 * s2 / n as Real).sqrt();
        assert!(
            (m1 - m2).abs() < 4.0 * se,
            "axis {axis}: {m1} vs {m2} (se {se})"
        );
        assert!(
            (s1 / s2 - 1.0).abs() < 0.1,
            "axis {axis}: spread {s1} vs {s2}"
        );
    }
    // Each target is FK of a configuration inside the joint limits, seen from the nominal
    // trunk's arm base (replaying the draws); the ball's positions reach beyond any of them.
    let proj = pfg::task::planner::proj_frame(&nominal);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut reach: Real = 0.0;
    for t in &ours[..200] {
        let q = fs.chain().sample_uniform(&mut rng);
        let in_base = fs.target_in_arm_base(&nominal, &(proj * *t));
        assert!(close(&in_base, &fs.chain().forward_unchecked(&q)) < 1e-9);
        reach = reach.max(in_base.translation.vector.norm());
    }
    let ball = draw(TargetDistribution::Ball, &nominal, 500, 3);
    let beyond = ball
        .iter()
        .filter(|t| {
            fs.target_in_arm_base(&nominal, &(proj * **t))
                .translation
                .vector
                .norm()
                > reach
        })
        .count();
    assert!(
        beyond > 100,
        "{beyond} of 500 ball targets beyond the arm-FK reach {reach} m"
    );
}

/// The path check's geometry on hand cases: a slab test of segments against a (rotated) box
/// grown by the clearance, and the ground.
#[test]
fn segments_and_paths_clear_boxes_and_the_ground_on_hand_cases() {
    use pfg::task::planner::{ObstacleBox, path_is_clear, segment_clears_box};
    let unit = ObstacleBox {
        pose: Pose::identity(),
        half_extents: Vec3::new(0.3, 0.1, 0.05),
    };
    let v = Vec3::new;
    // (from, to, clearance, clear?): through the centre; ending inside; along a face at more /
    // less than the clearance; stopping short of the box; degenerate segments outside and
    // inside; a diagonal that misses a corner and one that cuts it.
    let cases = [
        (v(-1.0, 0.0, 0.0), v(1.0, 0.0, 0.0), 0.0, false),
        (v(0.0, 0.0, 1.0), v(0.2, 0.0, 0.0), 0.0, false),
        (v(-1.0, 0.0, 0.08), v(1.0, 0.0, 0.08), 0.02, true),
        (v(-1.0, 0.0, 0.08), v(1.0, 0.0, 0.08), 0.04, false),
        (v(-1.0, 0.0, 0.0), v(-0.35, 0.0, 0.0), 0.04, true),
        (v(-1.0, 0.0, 0.0), v(-0.35, 0.0, 0.0), 0.06, false),
        (v(0.0, 0.5, 0.0), v(0.0, 0.5, 0.0), 0.1, true),
        (v(0.0, 0.05, 0.0), v(0.0, 0.05, 0.0), 0.0, false),
        (v(0.2, 0.3, 0.0), v(0.5, 0.0, 0.0), 0.0, true),
        (v(0.2, 0.25, 0.0), v(0.3, 0.0, 0.0), 0.0, false),
    ];
    for (k, (a, b, c, clear)) in cases.iter().enumerate() {
        assert_eq!(segment_clears_box(a, b, &unit, *c), *clear, "case {k}");
    }
    // The same box turned 90° about z and moved: its long side now runs along y.
    let turned = ObstacleBox {
        pose: pose_from_xyz_rpy([1.0, 0.0, 0.0], [0.0, 0.0, std::f64::consts::FRAC_PI_2]),
        ..unit
    };
    assert!(!segment_clears_box(
        &v(0.5, 0.25, 0.0),
        &v(1.5, 0.25, 0.0),
        &turned,
        0.0
    ));
    assert!(segment_clears_box(
        &v(0.5, 0.35, 0.0),
        &v(1.5, 0.35, 0.0),
        &turned,
        0.0
    ));
    // Paths: the trunk 0.4 m up in {Proj}; a path from in front of it to behind it crosses
    // it, one over it clears; one that dips under the clearance above ground does not.
    let trunk = pose_from_xyz_rpy([0.0, 0.0, 0.4], [0.0, 0.0, 0.0]);
    let at = |x: Real, z: Real| pose_from_xyz_rpy([x, 0.0, z], [0.0, 0.0, 0.0]);
    let boxes = [unit];
    assert!(!path_is_clear(
        &at(0.6, 0.4),
        &at(-0.6, 0.4),
        &trunk,
        &boxes,
        0.02
    ));
    assert!(path_is_clear(
        &at(0.6, 0.7),
        &at(-0.6, 0.7),
        &trunk,
        &boxes,
        0.02
    ));
    assert!(!path_is_clear(
        &at(0.6, 0.1),
        &at(0.6, 0.01),
        &trunk,
        &boxes,
        0.02
    ));
    assert!(path_is_clear(
        &at(0.6, 0.1),
        &at(0.6, 0.03),
        &trunk,
        &boxes,
        0.02
    ));
    // The check follows the planner's screw path, not the chord: a near half turn about z
    // between two points beside the trunk swings the EE around the vertical axis through their
    // midpoint, through the box, while the straight chord passes it.
    let a = pose_from_xyz_rpy([0.3, 0.15, 0.4], [0.0, 0.0, 0.0]);
    let b = pose_from_xyz_rpy(
        [-0.3, 0.15, 0.4],
        [0.0, 0.0, -(std::f64::consts::PI - 1e-3)],
    );
    let in_trunk = |p: &Pose| p.translation.vector - trunk.translation.vector;
    assert!(segment_clears_box(&in_trunk(&a), &in_trunk(&b), &unit, 0.0));
    let swing = EeTrajectory::new(a, b, 1.0).pose(0.5).translation.vector;
    assert!(
        (swing - Vec3::new(0.0, -0.15, 0.4)).norm() < 1e-3,
        "{swing:?}"
    );
    assert!(!path_is_clear(&a, &b, &trunk, &boxes, 0.0));
}

/// `planner.path_clearance` off draws exactly the targets of the sampler without it; on, every
/// kept training target's path clears the ground and the robot's trunk box, the kept ones are
/// the first clear ones of the same draws, and under the target curriculum the pulled pose's
/// path is the one checked. From the forward, raised start below, about a tenth of the paper's
/// ball targets and 1 % of the arm-FK ones have paths within 3 cm of the trunk or the ground.
#[test]
fn path_clearance_redraws_training_targets_whose_paths_cross_the_trunk_or_the_ground() {
    use pfg::kinematics::ArmFeasibility;
    use pfg::task::planner::{
        TargetDistribution, TargetSampler, path_is_clear, trunk_collision_boxes,
    };
    let fs = ArmFeasibility::aliengo_z1();
    let env = LocoManip::new(quiet_cfg(), 1).unwrap();
    let nominal = env.sim().nominal_state().trunk_pose;
    let boxes = trunk_collision_boxes(env.sim().robot());
    // The Aliengo trunk box (0.647 × 0.15 × 0.112 m); the arm base is a cylinder, left out.
    assert_eq!(boxes.len(), 1);
    assert!((boxes[0].half_extents - Vec3::new(0.3235, 0.075, 0.056)).norm() < 1e-9);
    let trunk_in_proj = proj_frame(&nominal).inverse() * nominal;
    // The EE at a forward, raised start pose in {Proj}.
    let init = pose_from_xyz_rpy([0.45, 0.0, 0.75], [0.0, 0.3, 0.0]);
    let c = 0.03;
    let count_refused = |d: TargetDistribution| {
        let sampler = TargetSampler::new(d, fs.chain(), fs.mount(), &nominal);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        (0..400)
            .map(|_| sampler.sample(&mut rng, &nominal, &PlannerOptions::default()))
            .filter(|t| !path_is_clear(&init, t, &trunk_in_proj, &boxes, c))
            .count()
    };
    let (ball, arm_fk) = (
        count_refused(TargetDistribution::Ball),
        count_refused(TargetDistribution::ArmFk),
    );
    assert!(
        (20..150).contains(&ball),
        "{ball} of 400 ball targets refused"
    );
    assert!(
        (1..20).contains(&arm_fk),
        "{arm_fk} of 400 arm-FK targets refused"
    );

    let sampler = TargetSampler::new(TargetDistribution::Ball, fs.chain(), fs.mount(), &nominal)
        .with_trunk_boxes(boxes.clone());
    let opts = |clearance: Real| PlannerOptions {
        path_clearance: clearance,
        ..PlannerOptions::default()
    };
    let draw = |clearance: Real, level: Real, seed: u64, n: usize| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| sampler.sample_for_path(&mut rng, &init, &nominal, &opts(clearance), level))
            .collect::<Vec<Pose>>()
    };
    let plain = {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        (0..400)
            .map(|_| sampler.sample(&mut rng, &nominal, &opts(0.0)))
            .collect::<Vec<Pose>>()
    };
    // Off: the same draws.
    let off = draw(0.0, 1.0, 5, 400);
    assert!(off.iter().zip(&plain).all(|(x, y)| close(x, y) == 0.0));
    // On: every kept path clear, the first kept target the first clear plain draw.
    let on = draw(c, 1.0, 5, 400);
    assert!(
        on.iter()
            .all(|t| path_is_clear(&init, t, &trunk_in_proj, &boxes, c)
                && t.translation.vector.z >= c)
    );
    let first_clear = plain
        .iter()
        .find(|t| path_is_clear(&init, t, &trunk_in_proj, &boxes, c))
        .unwrap();
    assert!(close(&on[0], first_clear) == 0.0);
    // Under the target curriculum the pulled pose is returned and its path is the one checked.
    assert!(draw(c, 0.3, 6, 100).iter().all(|t| path_is_clear(
        &init,
        t,
        &trunk_in_proj,
        &boxes,
        c
    )));
    let pulled = draw(0.0, 0.3, 6, 1)[0];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
    let drawn = sampler.sample(&mut rng, &nominal, &opts(0.0));
    assert!(close(&pulled, &toward_init(&init, &drawn, 0.3)) == 0.0);
    // A start inside the grown trunk box does not refuse every path.
    let on_top = Pose::from_parts(
        nalgebra::Translation3::from(
            (trunk_in_proj * nalgebra::Point3::new(0.0, 0.0, 0.07)).coords,
        ),
        trunk_in_proj.rotation,
    );
    let away = pose_from_xyz_rpy([0.5, 0.0, 0.8], [0.0, 0.0, 0.0]);
    assert!(path_is_clear(&on_top, &away, &trunk_in_proj, &boxes, c));
}

#[test]
fn command_curriculum_widens_the_ranges_on_its_schedule() {
    use pfg::task::{CommandCurriculum, CommandOptions, command_ranges};
    let mut o = CommandOptions::default();
    let base = command_ranges(&o, 0);
    assert_eq!((base.vx, base.vy, base.wz), (o.vx, o.vy, o.wz));
    // Off (the default): the ranges never move.
    assert_eq!(command_ranges(&o, 1_000_000), base);
    o.curriculum = CommandCurriculum {
        enabled: true,
        start_iteration: 100,
        end_iteration: 300,
        vx: [-1.4, 1.2],
        vy: [-1.3, 1.3],
        wz: [-2.0, 2.0],
        zero_probability: None,
    };
    assert_eq!(command_ranges(&o, 99), base);
    assert_eq!(command_ranges(&o, 100), base);
    // Halfway each end is halfway: vx [−1, 1] → [−1.4, 1.2] gives [−1.2, 1.1].
    let mid = command_ranges(&o, 200);
    assert!((mid.vx[0] + 1.2).abs() < 1e-12 && (mid.vx[1] - 1.1).abs() < 1e-12);
    assert!((mid.vy[0] + 0.9).abs() < 1e-12 && (mid.vy[1] - 0.9).abs() < 1e-12);
    assert!((mid.wz[0] + 1.5).abs() < 1e-12 && (mid.wz[1] - 1.5).abs() < 1e-12);
    for it in [300, 301, 10_000] {
        let r = command_ranges(&o, it);
        assert_eq!((r.vx, r.vy, r.wz), ([-1.4, 1.2], [-1.3, 1.3], [-2.0, 2.0]));
    }
    // A step: start = end jumps from the base to the final ranges.
    o.curriculum.start_iteration = 300;
    assert_eq!(command_ranges(&o, 299), base);
    assert_eq!(command_ranges(&o, 300).vx, [-1.4, 1.2]);

    // In the env: degenerate ranges make every draw the range's value, so the commands show
    // which ranges the env drew from. Commands resample every control step.
    let mut cfg = quiet_cfg();
    cfg.commands = CommandOptions {
        vx: [0.0, 0.0],
        vy: [0.0, 0.0],
        wz: [0.0, 0.0],
        resample_s: 0.01,
        zero_probability: 0.0,
        curriculum: CommandCurriculum {
            enabled: true,
            start_iteration: 10,
            end_iteration: 20,
            vx: [1.0, 1.0],
            vy: [-0.5, -0.5],
            wz: [0.4, 0.4],
            zero_probability: None,
        },
        ..Default::default()
    };
    let mut env = LocoManip::new(cfg, 2).unwrap();
    env.reset(1).unwrap();
    let zeros = vec![0.0; 2 * env.spec().actions];
    let drawn = |env: &mut LocoManip| {
        env.step(&zeros).unwrap();
        (0..2).map(|i| env.command(i)).collect::<Vec<_>>()
    };
    assert!(
        drawn(&mut env)
            .iter()
            .all(|c| *c == VelocityCommand::default())
    );
    env.set_training_progress(15);
    assert_eq!(env.command_ranges().vx, [0.5, 0.5]);
    for c in drawn(&mut env) {
        assert!((c.vx - 0.5).abs() < 1e-12 && (c.vy + 0.25).abs() < 1e-12);
        assert!((c.wz - 0.2).abs() < 1e-12);
    }
    env.set_training_progress(20);
    for c in drawn(&mut env) {
        assert_eq!((c.vx, c.vy, c.wz), (1.0, -0.5, 0.4));
    }
}

#[test]
fn the_zero_command_share_moves_over_the_curriculum_window() {
    use pfg::task::{CommandCurriculum, CommandOptions, zero_command_probability};
    let mut o = CommandOptions::default();
    // Without a final share, or with the curriculum off, the configured one throughout.
    assert_eq!(zero_command_probability(&o, 0), 0.2);
    o.curriculum.zero_probability = Some(0.6);
    assert_eq!(zero_command_probability(&o, 10_000), 0.2);
    o.curriculum = CommandCurriculum {
        enabled: true,
        start_iteration: 100,
        end_iteration: 300,
        zero_probability: Some(0.6),
        ..Default::default()
    };
    assert_eq!(zero_command_probability(&o, 100), 0.2);
    // Halfway: 0.2 + 0.5 (0.6 - 0.2).
    assert!((zero_command_probability(&o, 200) - 0.4).abs() < 1e-12);
    assert_eq!(zero_command_probability(&o, 300), 0.6);
    assert_eq!(zero_command_probability(&o, 5_000), 0.6);

    // In the env: from never zero to always zero over iterations 10-20, commands redrawn every
    // control step, 32 envs.
    let mut cfg = quiet_cfg();
    cfg.commands = CommandOptions {
        vx: [0.5, 1.0],
        resample_s: 0.01,
        zero_probability: 0.0,
        curriculum: CommandCurriculum {
            enabled: true,
            start_iteration: 10,
            end_iteration: 20,
            zero_probability: Some(1.0),
            ..Default::default()
        },
        ..Default::default()
    };
    let n = 32;
    let mut env = LocoManip::new(cfg, n).unwrap();
    env.reset(3).unwrap();
    let zeros = vec![0.0; n * env.spec().actions];
    let zero_share = |env: &mut LocoManip, steps: usize| {
        let mut zero = 0;
        for _ in 0..steps {
            env.step(&zeros).unwrap();
            zero += (0..n)
                .filter(|&i| env.command(i) == VelocityCommand::default())
                .count();
        }
        zero as f64 / (steps * n) as f64
    };
    assert_eq!(zero_share(&mut env, 5), 0.0);
    env.set_training_progress(15);
    // 640 draws at p = 0.5: a share outside [0.4, 0.6] is 5 standard deviations off.
    let half = zero_share(&mut env, 20);
    assert!((0.4..=0.6).contains(&half), "zero share at λ = 0.5: {half}");
    env.set_training_progress(20);
    assert_eq!(zero_share(&mut env, 5), 1.0);
}

#[test]
fn observation_layout_matches_table_one() {
    let dims =
        |items: &[pfg::task::ObsItem]| items.iter().map(|i| (i.name, i.dim)).collect::<Vec<_>>();
    assert_eq!(
        dims(&ACTOR_ITEMS),
        vec![
            ("command", 9),
            ("roll_pitch", 2),
            ("joint_pos", 18),
            ("joint_vel", 18),
            ("trunk_lin_vel", 3),
            ("trunk_ang_vel", 3),
            ("ee_pose_body", 6),
            ("last_action", 18)
        ]
    );
    let critic: usize = CRITIC_ITEMS.iter().map(|i| i.dim).sum();
    assert_eq!(critic, 230);
    let expect = [
        ("command", 9),
        ("joint_states", 72),
        ("planned_ee_twist", 6),
        ("desired_arm_q", 6),
        ("ik_status", 1),
        ("trunk_lin_vel", 3),
        ("trunk_ang_vel", 3),
        ("action_history", 36),
        ("foot_clearance", 4),
        ("foot_period", 4),
        ("foot_position", 12),
        ("foot_slip", 4),
        ("foot_touchdown_impulse", 4),
        ("trunk_disturbance", 6),
        ("ee_pose_body", 6),
        ("ee_lin_vel", 3),
        ("ee_ang_vel", 3),
        ("ee_disturbance", 6),
        ("arm_link_masses", 6),
        ("arm_jacobian", 36),
    ];
    assert_eq!(dims(&CRITIC_ITEMS), expect.to_vec());
}

fn standing_readout() -> (Readout, SimRobot) {
    let cfg = quiet_cfg();
    let mut env = LocoManip::new(cfg, 1).unwrap();
    env.reset(0).unwrap();
    for _ in 0..50 {
        env.step(&[0.0; 18]).unwrap();
    }
    (env.sim().readout(0).clone(), SimRobot::aliengo_z1())
}

use common::quiet_task_cfg as quiet_cfg;

/// A reward context with FS = 1 and no soft term.
fn feasible_context<'a>(
    r: &'a Readout,
    robot: &'a SimRobot,
    command: &'a VelocityCommand,
    target: &'a Pose,
    q_ideal_arm: &'a [Real],
    arm_joints: &'a [usize],
    params: &'a RewardParams,
) -> RewardContext<'a> {
    RewardContext {
        readout: r,
        robot,
        command,
        ee_target: target,
        feasible: true,
        q_ideal_arm,
        arm_joints,
        params,
        soft_feasibility: None,
    }
}

#[test]
fn reward_terms_on_hand_cases() {
    let (mut r, robot) = standing_readout();
    let arm = robot.arm_joint_indices();
    let params = RewardParams::default();
    let q_arm: Vec<Real> = arm.iter().map(|&j| r.q[j]).collect();
    let cmd = VelocityCommand {
        vx: 0.5,
        vy: 0.0,
        wz: 0.2,
    };
    r.trunk_lin_vel_body = Vec3::new(0.3, 0.0, 0.0);
    r.trunk_ang_vel_body = Vec3::new(0.0, 0.0, 0.0);
    let target = r.ee_pose;
    let ctx = |feasible: bool, q_ideal: &[Real], r: &Readout| -> Real {
        let c = RewardContext {
            readout: r,
            robot: &robot,
            command: &cmd,
            ee_target: &target,
            feasible,
            q_ideal_arm: q_ideal,
            arm_joints: &arm,
            params: &params,
            soft_feasibility: None,
        };
        rewards::kinematics(&c)
    };
    // FS = 1 with q_ideal = q: exp(0) = 1; far away: the 0.2 floor; FS = 0: nothing.
    assert!((ctx(true, &q_arm, &r) - 1.0).abs() < 1e-12);
    let off: Vec<Real> = q_arm.iter().map(|q| q + 0.05).collect();
    assert!((ctx(true, &off, &r) - (-0.3f64).exp()).abs() < 1e-12);
    let far: Vec<Real> = q_arm.iter().map(|q| q + 1.0).collect();
    assert!((ctx(true, &far, &r) - 0.2).abs() < 1e-12);
    assert_eq!(ctx(false, &q_arm, &r), 0.0);
    let c = feasible_context(&r, &robot, &cmd, &target, &q_arm, &arm, &params);
    assert!((rewards::linear_velocity(&c) - (-0.2f64 / 0.25).exp()).abs() < 1e-12);
    assert!((rewards::angular_velocity(&c) - (-0.04f64 / 0.25).exp()).abs() < 1e-12);
    assert!((rewards::pose_tracking(&c) - 1.0).abs() < 1e-12);
    // A target 0.3 m ahead and turned 0.5 rad about z: the split form rewards the two parts
    // separately, the twist form the norm of log(T_cmd⁻¹ T).
    let moved = target * pose_from_xyz_rpy([0.3, 0.0, 0.0], [0.0, 0.0, 0.5]);
    let c_moved = RewardContext {
        ee_target: &moved,
        ..c
    };
    let split = 0.5 * ((-0.3f64 / 0.3).exp() + (-0.5f64 / 1.0).exp());
    assert!((rewards::pose_tracking(&c_moved) - split).abs() < 1e-9);
    let twist_params = RewardParams {
        pose_error: PoseError::Twist,
        ..params.clone()
    };
    let c_twist = RewardContext {
        params: &twist_params,
        ..c_moved
    };
    let xi = se3::ominus(&moved, &r.ee_pose).norm();
    assert!(xi > 0.5 && xi < 0.3 + 0.5);
    assert!((rewards::pose_tracking(&c_twist) - (-xi / 0.5).exp()).abs() < 1e-12);
    let tau2: Real = r.tau.iter().map(|t| t * t).sum();
    assert_eq!(rewards::torque(&c), tau2);
    assert_eq!(rewards::joint_limit(&c), 0.0);
    // Standing: all feet down, no clearance reward, no slip to speak of.
    assert_eq!(rewards::clearance(&c), 0.0);
    let mut r2 = r.clone();
    let j = robot.joint_index("FR_calf_joint").unwrap();
    r2.q[j] = robot.joints[j].limits.lower; // at the hard limit: outside the 96 % band
    let c2 = RewardContext { readout: &r2, ..c };
    assert_eq!(rewards::joint_limit(&c2), 1.0);
    let mut w = rewards::default_weights();
    assert_eq!(w.len(), 12);
    assert_eq!(w["kinematics"], 0.16);
    assert_eq!(w["slip"], -0.15);
    w.insert("smoothness".into(), 1.0);
    let e = rewards::builtin_terms(&w).unwrap_err().to_string();
    assert!(
        e.contains("smoothness") && e.contains("torque_smooth"),
        "{e}"
    );
}

/// `position_fine` is an extension term: absent from the paper's reward, in it (last, on the
/// arm stream) once `rewards.weights` names it, with the analytic value `exp(−‖Δp‖/σ_f)`; a
/// config whose fine scale is not positive is refused by name.
#[test]
fn position_fine_joins_the_reward_only_when_named() {
    let names = |w: &std::collections::BTreeMap<String, Real>| -> Vec<(String, Real, Stream)> {
        rewards::builtin_terms(w)
            .unwrap()
            .into_iter()
            .map(|t| (t.name, t.weight, t.stream))
            .collect()
    };
    let paper = names(&rewards::default_weights());
    assert_eq!(paper.len(), 12);
    assert!(paper.iter().all(|(n, _, _)| n != "position_fine"));
    let mut w = rewards::default_weights();
    w.insert("position_fine".into(), 0.4);
    let with = names(&w);
    assert_eq!(with.len(), 13);
    assert_eq!(with[..12], paper[..]);
    assert_eq!(with[12], ("position_fine".to_string(), 0.4, Stream::Arm));

    let (r, robot) = standing_readout();
    let arm = robot.arm_joint_indices();
    let params = RewardParams::default();
    let q_arm: Vec<Real> = arm.iter().map(|&j| r.q[j]).collect();
    let cmd = VelocityCommand::default();
    let target = r.ee_pose * pose_from_xyz_rpy([0.03, -0.04, 0.0], [0.0, 0.0, 0.7]);
    let c = feasible_context(&r, &robot, &cmd, &target, &q_arm, &arm, &params);
    // 5 cm away (3-4-5 in the EE frame; the rotation does not count): e^{-1}.
    assert!((rewards::position_fine(&c) - (-1.0f64).exp()).abs() < 1e-9);
    // Steeper than the coarse part of pose_tracking near the target, flatter far from it.
    let slope = |sigma: Real, d: Real| (-d / sigma).exp() / sigma;
    assert!(
        slope(params.pose_position_fine_sigma, 0.02)
            > 4.0 * slope(params.pose_position_sigma, 0.02)
    );
    assert!(
        slope(params.pose_position_fine_sigma, 0.4) < 0.1 * slope(params.pose_position_sigma, 0.4)
    );

    let e = pfg::config::TrainConfig::from_toml_str(
        "[env.rewards.weights]\nposition_fine = 0.4\n[env.rewards.params]\npose_position_fine_sigma = 0.0\n",
        "fine.toml",
        &[],
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("env.rewards.params.pose_position_fine_sigma"),
        "{e}"
    );
}

#[test]
fn env_steps_deterministically_with_named_errors() {
    let mut cfg = LocoManipConfig::default();
    cfg.sim.num_envs = 3;
    let run = |cfg: &LocoManipConfig| {
        let mut env = LocoManip::new(cfg.clone(), 3).unwrap();
        let mut obs = env.reset(5).unwrap();
        let mut rewards = Vec::new();
        for k in 0..30 {
            let a: Vec<f32> = (0..3 * 18)
                .map(|i| (((k * 31 + i * 7) % 13) as f32 - 6.0) * 0.05)
                .collect();
            let s = env.step(&a).unwrap();
            assert!(
                s.obs
                    .actor
                    .iter()
                    .chain(&s.obs.critic)
                    .all(|x| x.is_finite())
            );
            assert_eq!(s.obs.actor.len(), 3 * 77);
            assert_eq!(s.obs.critic.len(), 3 * 230);
            rewards.extend(s.rewards);
            obs = s.obs;
        }
        (obs, rewards)
    };
    let a = run(&cfg);
    let b = run(&cfg);
    assert_eq!(a, b, "same seed, same rollout");
    // A NaN action row is rejected, reported, and that env steps as with action 0 (nominal).
    let mut env = LocoManip::new(cfg.clone(), 3).unwrap();
    env.reset(1).unwrap();
    let mut bad: Vec<f32> = (0..54).map(|k| 0.1 * ((k % 7) as f32 - 3.0)).collect();
    let mut held = bad.clone();
    held[18..36].iter_mut().for_each(|a| *a = 0.0);
    bad[20] = f32::NAN;
    let s = env.step(&bad).unwrap();
    assert_eq!(s.invalid_actions, vec![(1, "action 2 = NaN".to_string())]);
    assert!(s.diverged.is_empty());
    let mut reference = LocoManip::new(cfg.clone(), 3).unwrap();
    reference.reset(1).unwrap();
    let r = reference.step(&held).unwrap();
    assert!(r.invalid_actions.is_empty());
    assert_eq!(s.obs, r.obs, "the rejected row acts as action 0");
    assert_eq!(s.rewards, r.rewards);
    let e = env.step(&[0.0; 10]).unwrap_err().to_string();
    assert!(e.contains("actions"), "{e}");
    assert_eq!(env.spec().reward_streams, vec!["total".to_string()]);
    let mut split = cfg.clone();
    split.rewards.split_streams = true;
    let env = LocoManip::new(split, 2).unwrap();
    assert_eq!(
        env.spec().reward_streams,
        vec!["legs".to_string(), "arm".to_string()]
    );
}

/// `delay_arm`: the arm's entries leave `delay` steps late (action 0 first), the legs' at once;
/// a longer queue left by a smaller delay is cut to it.
#[test]
fn arm_delay_applies_the_arm_part_late_and_the_legs_at_once() {
    use std::collections::VecDeque;
    let arm = [2, 3];
    let mut pending = VecDeque::new();
    let a = |t: Real| vec![t, 10.0 + t, 20.0 + t, 30.0 + t];
    let applied: Vec<Vec<Real>> = (0..4)
        .map(|t| pfg::task::delay_arm(&a(t as Real), &arm, &mut pending, 2))
        .collect();
    assert_eq!(applied[0], vec![0.0, 10.0, 0.0, 0.0]);
    assert_eq!(applied[1], vec![1.0, 11.0, 0.0, 0.0]);
    assert_eq!(applied[2], vec![2.0, 12.0, 20.0, 30.0]);
    assert_eq!(applied[3], vec![3.0, 13.0, 21.0, 31.0]);
    // Delay 1 from a queue of two: the most recent pending entry (t = 3) comes out next.
    assert_eq!(
        pfg::task::delay_arm(&a(4.0), &arm, &mut pending, 1),
        vec![4.0, 14.0, 23.0, 33.0]
    );
    assert_eq!(pending.len(), 1);
    assert_eq!(pfg::task::delay_arm(&a(5.0), &arm, &mut pending, 0), a(5.0));
}

/// With `env.arm_action_delay = 2` the arm joints' PD targets in the simulator come from the
/// action of two steps before (the nominal pose for the first two), the legs' from this step's.
#[test]
fn arm_action_delay_moves_the_arm_targets_back_by_its_steps() {
    let mut cfg = common::quiet_task_cfg();
    cfg.sim.num_envs = 1;
    cfg.arm_action_delay = 2;
    let mut env = LocoManip::new(cfg.clone(), 1).unwrap();
    env.reset(3).unwrap();
    let robot = SimRobot::aliengo_z1();
    let arm = robot.arm_joint_indices();
    let action = |t: usize| -> Vec<f32> {
        (0..18)
            .map(|i| 0.02 * ((t * 5 + i * 3) % 11) as f32 - 0.1)
            .collect()
    };
    let q0 = env.q_nominal().to_vec();
    for t in 0..6 {
        let s = env.step(&action(t)).unwrap();
        assert!(!s.terminated[0] && !s.truncated[0]);
        let targets = env.sim().world(0).targets();
        for j in 0..18 {
            let (scale, a) = if arm.contains(&j) {
                let late = if t >= 2 {
                    action(t - 2)[j] as Real
                } else {
                    0.0
                };
                (cfg.arm_action_scale, late)
            } else {
                (cfg.action_scale, action(t)[j] as Real)
            };
            let want = q0[j] + scale * a;
            assert!(
                (targets[j] - want).abs() < 1e-12,
                "step {t}, joint {j}: target {} against {want}",
                targets[j]
            );
        }
    }
}

/// A divergence is reported in the step (env, reason), ends the episode, and is counted in the
/// rollout the runner logs, without printing.
#[test]
fn divergences_are_reported_in_the_step_and_counted_in_the_rollout() {
    let mut cfg = quiet_cfg();
    cfg.sim.num_envs = 2;
    // Any joint moving faster than 1 mm/s counts as an explosion: the first steps diverge.
    cfg.sim.sim.explosion.max_joint_speed = 1e-3;
    let mut env = LocoManip::new(cfg.clone(), 2).unwrap();
    env.reset(3).unwrap();
    let s = env.step(&[0.5f32; 2 * 18]).unwrap();
    assert!(!s.diverged.is_empty(), "no divergence reported");
    for (i, reason) in &s.diverged {
        assert!(s.terminated[*i], "diverged env {i} not terminated");
        assert!(reason.contains("joint"), "{reason}");
    }
    let mut env = LocoManip::new(cfg, 2).unwrap();
    let mut obs = env.reset(3).unwrap();
    let ppo_cfg = pfg::rl::PpoConfig {
        steps_per_env: 4,
        ..Default::default()
    };
    let pol = pfg::rl::PolicyConfig {
        actor_hidden: vec![8],
        critic_hidden: vec![8],
        ..Default::default()
    };
    let mut ppo = pfg::rl::Ppo::new(ppo_cfg, &pol, env.spec(), 1).unwrap();
    let r = pfg::rl::collect_rollout(&mut ppo, &mut env, &mut obs).unwrap();
    assert!(r.diverged > 0 && r.diverged <= 8, "{} diverged", r.diverged);
}

#[test]
fn ik_status_is_feasible_at_the_start_and_the_first_target_is_the_current_pose() {
    let mut env = LocoManip::new(quiet_cfg(), 2).unwrap();
    let obs = env.reset(0).unwrap();
    let (target, feasible) = env.ee_target(0);
    let r = env.sim().readout(0);
    // T_ref(0) = T_init = the EE pose itself, which the arm reaches by definition.
    assert!((target.translation.vector - r.ee_pose.translation.vector).norm() < 1e-9);
    assert!(feasible);
    let k = pfg::task::observations::item_range(&CRITIC_ITEMS, "ik_status").unwrap();
    assert_eq!(obs.critic[k.start], 1.0);
    // The actor sees the command and the target in the body frame.
    let c = pfg::task::observations::item_range(&ACTOR_ITEMS, "command").unwrap();
    let cmd = env.command(0);
    assert!((obs.actor[c.start] as Real - cmd.vx).abs() < 1e-6);
}

#[test]
fn custom_reward_term_is_weighted_and_logged() {
    let mut cfg = quiet_cfg();
    cfg.episode_length_s = 0.1; // 5 steps: episodes end inside the test
    let mut env = LocoManip::new(cfg, 2).unwrap();
    env.add_reward_term("trunk_height", 2.0, pfg::task::Stream::Legs, |c| {
        c.readout.trunk_pose.translation.z
    })
    .unwrap();
    assert!(
        env.add_reward_term("slip", 1.0, pfg::task::Stream::Legs, |_| 0.0)
            .is_err()
    );
    env.reset(0).unwrap();
    let mut logged = None;
    for _ in 0..5 {
        let s = env.step(&[0.0; 36]).unwrap();
        if let Some((_, v)) = s.episode_terms.iter().find(|(n, _)| n == "trunk_height") {
            logged = Some(*v);
        }
    }
    // Five steps of 2 × ~0.36 m.
    let v = logged.expect("the custom term is logged when the episodes end") as Real;
    assert!((3.0..4.5).contains(&v), "{v}");
}

#[test]
fn only_positive_clips_the_step_reward_but_not_the_term_logs() {
    let run = |only_positive: bool| {
        let mut cfg = quiet_cfg();
        cfg.episode_length_s = 0.1; // 5 steps
        cfg.rewards.only_positive = only_positive;
        let mut env = LocoManip::new(cfg, 2).unwrap();
        // A penalty far larger than every positive term together.
        env.add_reward_term("big_penalty", -100.0, pfg::task::Stream::Legs, |_| 1.0)
            .unwrap();
        env.reset(0).unwrap();
        let (mut rewards, mut logged) = (Vec::new(), None);
        for _ in 0..5 {
            let s = env.step(&[0.0; 36]).unwrap();
            rewards.extend(s.rewards.iter().map(|&r| r as Real));
            if let Some((_, v)) = s.episode_terms.iter().find(|(n, _)| n == "big_penalty") {
                logged = Some(*v as Real);
            }
        }
        (rewards, logged.expect("episodes end inside the test"))
    };
    let (raw, raw_log) = run(false);
    let (clipped, clipped_log) = run(true);
    assert!(raw.iter().all(|&r| r < -90.0), "{raw:?}");
    assert!(clipped.iter().all(|&r| r == 0.0), "{clipped:?}");
    // Five steps of −100 each, logged as they are.
    assert!((raw_log + 500.0).abs() < 1e-6 && (clipped_log + 500.0).abs() < 1e-6);
}

#[test]
fn percentile_by_nearest_rank() {
    let v: Vec<Real> = (1..=10).map(|x| x as Real).collect();
    assert_eq!(pfg::task::eval::percentile(&v, 60.0), 6.0);
    let mut w = v.clone();
    w.push(Real::INFINITY);
    assert_eq!(pfg::task::eval::percentile(&w, 100.0), Real::INFINITY);
}

#[test]
fn runner_checkpoints_and_resumes_the_task() {
    use pfg::rl::{PolicyConfig, PpoConfig, Runner, RunnerConfig};
    let dir = std::env::temp_dir().join(format!("pfg-task-run-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let ppo = PpoConfig {
        steps_per_env: 4,
        epochs: 1,
        minibatches: 1,
        ..PpoConfig::default()
    };
    let policy = PolicyConfig {
        actor_hidden: vec![16],
        critic_hidden: vec![16],
        ..PolicyConfig::default()
    };
    let runner_cfg = RunnerConfig {
        dir: dir.clone(),
        checkpoint_every: 1,
        seed: 3,
        progress: false,
    };
    let env = LocoManip::new(LocoManipConfig::default(), 2).unwrap();
    let mut runner = Runner::new(env, ppo, policy, runner_cfg).unwrap();
    runner.train(2).unwrap();
    let saved_q = runner.env().sim().readout(1).q.clone();
    let saved_cmd = runner.env().command(1);
    let env = LocoManip::new(LocoManipConfig::default(), 2).unwrap();
    let mut resumed = Runner::resume(&dir, env).unwrap();
    // The worlds are rebuilt in their saved states, with the same commands.
    let q = resumed.env().sim().readout(1).q.clone();
    let dq = q
        .iter()
        .zip(&saved_q)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, Real::max);
    assert!(dq < 1e-5, "joint state after resume differs by {dq}");
    assert_eq!(resumed.env().command(1), saved_cmd);
    resumed.train(1).unwrap();
    assert_eq!(resumed.history().len(), 3);
    // The trained learner loads for evaluation without an env of the same size.
    let spec = LocoManip::new(LocoManipConfig::default(), 5)
        .unwrap()
        .spec()
        .clone();
    let saved = pfg::rl::load_run(&dir, &spec).unwrap();
    assert_eq!(saved.iteration, 3);
    let e = pfg::rl::load_run(&dir.join("missing"), &spec)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("checkpoint.json"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn actor_latency_delays_the_sensors_by_the_configured_steps() {
    let mut cfg = quiet_cfg();
    cfg.latency_steps = [1, 1];
    let mut env = LocoManip::new(cfg, 2).unwrap();
    env.reset(0).unwrap();
    let jp = pfg::task::observations::item_range(&ACTOR_ITEMS, "joint_pos").unwrap();
    let q_nom = env.q_nominal().to_vec();
    let mut prev: Vec<Vec<Real>> = (0..2).map(|i| env.sim().readout(i).q.clone()).collect();
    let mut checked_beside_a_reset = 0;
    for k in 0..150 {
        // Env 0 thrashes (bang-bang targets) and falls; env 1 moves its joints smoothly.
        let mut a = vec![0.0f32; 36];
        for (j, x) in a.iter_mut().enumerate() {
            *x = if j < 18 {
                if k % 4 < 2 { 10.0 } else { -10.0 }
            } else {
                0.8 * (0.4 * k as f32 + j as f32).sin()
            };
        }
        let s = env.step(&a).unwrap();
        let ended = |i: usize| s.terminated[i] || s.truncated[i];
        if !ended(1) {
            // One step of latency: env 1's actor sees its previous step's joints, also on the
            // steps where env 0 was reset.
            let seen = &s.obs.actor[77 + jp.start..77 + jp.end];
            for (j, v) in seen.iter().enumerate() {
                let want = prev[1][j] - q_nom[j];
                assert!(
                    (*v as Real - want).abs() < 1e-5,
                    "step {k} joint {j}: {v} vs {want}"
                );
            }
            if ended(0) {
                checked_beside_a_reset += 1;
            }
        }
        for (i, p) in prev.iter_mut().enumerate() {
            *p = env.sim().readout(i).q.clone();
        }
    }
    assert!(
        checked_beside_a_reset > 0,
        "env 0 never fell: the test did not exercise a reset"
    );
}

#[test]
fn pose_eval_start_errors_are_measured_like_the_final_ones() {
    use pfg::rl::{DeployedPolicy, PolicyConfig, Ppo, PpoConfig};
    use pfg::task::{EvalOptions, EvalReport, evaluate_pose_tracking};
    let mut env = LocoManip::new(LocoManipConfig::default(), 4).unwrap();
    let policy = PolicyConfig {
        actor_hidden: vec![8],
        critic_hidden: vec![8],
        ..PolicyConfig::default()
    };
    let ppo = Ppo::new(PpoConfig::default(), &policy, env.spec(), 1).unwrap();
    let mut deployed = DeployedPolicy::new(&ppo, 4, env.spec().actor_obs);
    // One control step in all: the EE cannot move far, so the final errors must equal the
    // start errors up to that step's motion. A frame mix-up between the two measurements
    // (world vs {Proj}, trunk at start vs at end) would show as a large difference.
    let options = EvalOptions {
        targets: 6,
        commands: 0,
        target_duration_s: 0.02,
        target_hold_s: 0.0,
        ..EvalOptions::default()
    };
    let pose = evaluate_pose_tracking(&mut env, &mut deployed, &options).unwrap();
    assert_eq!(pose.samples.len(), 6);
    for s in &pose.samples {
        assert!(s.start_position_error > 0.01, "{s:?}");
        assert!(
            (s.position_error - s.start_position_error).abs() < 0.05,
            "{s:?}"
        );
        assert!(
            (s.rotation_error - s.start_rotation_error).abs() < 0.3,
            "{s:?}"
        );
    }
    let closer = pose
        .samples
        .iter()
        .filter(|s| s.position_error < s.start_position_error)
        .count() as Real
        / 6.0;
    assert_eq!(pose.position_closer_fraction, closer);
    let v = pfg::task::eval::VelocityTracking {
        commands: 0,
        lvte_mean: 0.0,
        lvte_std: 0.0,
        avte_mean: 0.0,
        avte_std: 0.0,
        velocity_reward: 0.0,
        falls: 0,
    };
    let mut report = EvalReport {
        name: "probe".into(),
        iterations: 0,
        env_steps: 0,
        eval_envs: 4,
        pose,
        velocity: v,
        options,
    };
    let table = EvalReport::markdown_table(std::slice::from_ref(&report));
    assert!(
        table.contains("(at start)") && table.contains("closer"),
        "{table}"
    );
    // A fallen target's infinite errors survive the JSON round trip (as "inf"), as do a
    // NaN and −∞; a file of the older format, with `null` there, reads as infinite.
    report.pose.samples[0].position_error = Real::INFINITY;
    report.pose.samples[0].rotation_error = Real::INFINITY;
    report.pose.position_p60 = Real::INFINITY;
    report.velocity.lvte_std = Real::NEG_INFINITY;
    report.velocity.avte_mean = Real::NAN;
    let json = serde_json::to_string(&report).unwrap();
    assert!(json.contains("\"position_p60\":\"inf\"") && json.contains("\"-inf\""));
    let back: EvalReport = serde_json::from_str(&json).unwrap();
    assert!(back.velocity.avte_mean.is_nan());
    report.velocity.avte_mean = 0.0;
    let mut back = back;
    back.velocity.avte_mean = 0.0;
    assert_eq!(back, report);
    let old = json.replace("\"position_p60\":\"inf\"", "\"position_p60\":null");
    let back: EvalReport = serde_json::from_str(&old).unwrap();
    assert_eq!(back.pose.position_p60, Real::INFINITY);
    let e = serde_json::from_str::<EvalReport>(&json.replace("\"inf\"", "\"lots\""))
        .unwrap_err()
        .to_string();
    assert!(e.contains("lots"), "{e}");
}

#[test]
fn stage_times_cover_the_steps_and_restart_when_taken() {
    let mut env = LocoManip::new(quiet_cfg(), 2).unwrap();
    env.reset(0).unwrap();
    env.take_stage_times();
    let t0 = std::time::Instant::now();
    for _ in 0..5 {
        env.step(&[0.0; 36]).unwrap();
    }
    let wall = t0.elapsed().as_secs_f64();
    let s = env.take_stage_times();
    assert_eq!(s.steps, 5);
    for v in [
        s.actuation,
        s.simulation,
        s.planner_fs,
        s.soft,
        s.rewards,
        s.resets,
        s.observations,
    ] {
        assert!(v >= 0.0);
    }
    // The stages partition each step: their sum is the steps' wall time less the loop.
    assert!(
        s.total() <= wall && s.total() > 0.5 * wall,
        "{} of {wall}",
        s.total()
    );
    assert!(s.simulation > 0.0);
    assert_eq!(env.take_stage_times().steps, 0);
}

#[test]
fn stage_times_count_the_soft_term_and_resets_of_steps_only() {
    let mut cfg = quiet_cfg();
    cfg.soft_feasibility.reward = pfg::task::SoftReward::Plain;
    cfg.episode_length_s = 2.0 * cfg.sim.sim.control_dt(); // every env ends every 2 steps
    let mut env = LocoManip::new(cfg, 2).unwrap();
    env.reset(0).unwrap();
    assert_eq!(
        env.take_stage_times(),
        Default::default(),
        "reset() is not a step"
    );
    for _ in 0..6 {
        env.step(&[0.0; 36]).unwrap();
    }
    let s = env.take_stage_times();
    assert_eq!(s.steps, 6);
    assert!(s.soft > 0.0, "the soft minimiser ran every step");
    assert!(s.resets > 0.0 && s.planner_fs > 0.0);
    for v in [s.planner_fs, s.soft, s.resets, s.rewards, s.observations] {
        assert!(v >= 0.0, "{s:?}");
    }
}

#[test]
fn terminations_are_falls_and_time_outs() {
    use pfg::task::TerminationOptions;
    use pfg::task::terminations::{fell, timed_out};
    let (r, _) = standing_readout();
    let t = TerminationOptions::default();
    assert!(!fell(&r, &t), "a standing robot has not fallen");
    let mut tilted = r.clone();
    tilted.roll = t.max_roll + 0.01;
    assert!(fell(&tilted, &t));
    let mut pitched = r.clone();
    pitched.pitch = -(t.max_pitch + 0.01);
    assert!(fell(&pitched, &t));
    let mut low = r.clone();
    low.trunk_pose.translation.z = t.min_height - 0.01;
    assert!(fell(&low, &t));
    let mut touching = r.clone();
    touching.collisions.trunk_ground = 1;
    assert!(fell(&touching, &t));
    let lenient = TerminationOptions {
        trunk_contact: false,
        ..t.clone()
    };
    assert!(!fell(&touching, &lenient));
    assert!(timed_out(false, 1000, 1000));
    assert!(!timed_out(false, 999, 1000));
    assert!(
        !timed_out(true, 1000, 1000),
        "a fall is terminal, not a time-out"
    );
    assert!(!timed_out(false, 10_000, 0), "0: no episode limit");
}

#[test]
fn reward_set_weights_splits_and_clips_streams() {
    use pfg::task::RewardSet;
    use pfg::task::rewards::Term;
    use std::sync::Arc;
    let (r, robot) = standing_readout();
    let arm = robot.arm_joint_indices();
    let params = RewardParams::default();
    let q_arm: Vec<Real> = arm.iter().map(|&j| r.q[j]).collect();
    let cmd = VelocityCommand::default();
    let target = r.ee_pose;
    let c = feasible_context(&r, &robot, &cmd, &target, &q_arm, &arm, &params);
    let term = |name: &str, weight: Real, stream: Stream, v: Real| Term {
        name: name.into(),
        weight,
        stream,
        f: Arc::new(move |_: &RewardContext| v),
    };
    let terms = || {
        vec![
            term("walk", 2.0, Stream::Legs, 1.5),
            term("reach", 0.5, Stream::Arm, 4.0),
            term("penalty", -1.0, Stream::Legs, 5.0),
            term("broken", 1.0, Stream::Arm, Real::NAN),
        ]
    };
    let mut sums = vec![0.0; 4];
    let unsplit = RewardSet::new(terms(), false, false).unwrap();
    // 2·1.5 + 0.5·4 − 5 + 0 (a non-finite value counts 0).
    assert_eq!(unsplit.evaluate(&c, &mut sums), [0.0, 0.0]);
    assert_eq!(sums, vec![3.0, 2.0, -5.0, 0.0]);
    let split = RewardSet::new(terms(), true, false).unwrap();
    assert_eq!(split.evaluate(&c, &mut sums), [-2.0, 2.0]);
    assert_eq!(sums, vec![6.0, 4.0, -10.0, 0.0]);
    let clipped = RewardSet::new(terms(), true, true).unwrap();
    assert_eq!(clipped.evaluate(&c, &mut sums), [0.0, 2.0]);
    let mut twice = terms();
    twice.push(term("walk", 1.0, Stream::Legs, 0.0));
    let err = RewardSet::new(twice, false, false)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("walk"), "{err}");
}

/// A world that diverges is reset inside the step; its step scores 0 in every stream (no term
/// is evaluated on the reset state, which the step did not reach) and terminates.
#[test]
fn a_diverged_world_scores_nothing_on_its_reset_state() {
    let mut cfg = quiet_cfg();
    cfg.sim.num_envs = 2;
    cfg.rewards.split_streams = true;
    cfg.sim.sim.explosion.max_joint_speed = 1e-3;
    let mut env = LocoManip::new(cfg, 2).unwrap();
    env.reset(3).unwrap();
    let s = env.step(&[0.5f32; 2 * 18]).unwrap();
    assert!(!s.diverged.is_empty(), "no divergence reported");
    let streams = s.rewards.len() / 2;
    assert_eq!(streams, 2);
    for (i, _) in &s.diverged {
        assert!(s.terminated[*i] && !s.truncated[*i]);
        let r = &s.rewards[i * streams..(i + 1) * streams];
        assert_eq!(r, [0.0, 0.0], "env {i}'s rewards on its reset state");
    }
    // The same step without the explosion threshold scores the standing robot's tracking terms.
    let mut env = LocoManip::new(quiet_cfg(), 2).unwrap();
    env.reset(3).unwrap();
    let s = env.step(&[0.5f32; 2 * 18]).unwrap();
    assert!(s.diverged.is_empty());
    assert!(s.rewards.iter().all(|r| *r != 0.0), "{:?}", s.rewards);
}

/// Under joint offsets the arm's PD targets stay within its joint limits: an action at the clip
/// (±10, i.e. ±5 rad at the arm's scale 0.5) lands on the limit, not past it; the legs keep
/// `q_nom + 0.25 · a`.
#[test]
fn arm_targets_are_clamped_to_the_joint_limits_under_joint_offsets() {
    let mut cfg = quiet_cfg();
    cfg.sim.num_envs = 1;
    assert_eq!(cfg.arm_action, pfg::task::ArmAction::JointOffset);
    let robot = SimRobot::aliengo_z1();
    let arm = robot.arm_joint_indices();
    for sign in [1.0f32, -1.0] {
        let mut env = LocoManip::new(cfg.clone(), 1).unwrap();
        env.reset(3).unwrap();
        let q0 = env.q_nominal().to_vec();
        env.step(&[10.0 * sign; 18]).unwrap();
        let targets = env.sim().world(0).targets();
        let mut on_a_limit = 0;
        for j in 0..18 {
            let lim = &robot.joints[j].limits;
            if arm.contains(&j) {
                let want = (q0[j] + cfg.arm_action_scale * 10.0 * sign as Real)
                    .clamp(lim.lower, lim.upper);
                assert!(
                    (targets[j] - want).abs() < 1e-12,
                    "arm joint {j}: target {} against {want} (limits {}, {})",
                    targets[j],
                    lim.lower,
                    lim.upper
                );
                assert!(targets[j] >= lim.lower && targets[j] <= lim.upper);
                if targets[j] == lim.lower || targets[j] == lim.upper {
                    on_a_limit += 1;
                }
            } else {
                let want = q0[j] + cfg.action_scale * 10.0 * sign as Real;
                assert!((targets[j] - want).abs() < 1e-12, "leg joint {j}");
            }
        }
        assert!(
            on_a_limit >= 4,
            "{on_a_limit} arm joints on a limit at ±5 rad offsets"
        );
    }
}

/// The gated rule: the level grows by `step` only when enough episodes ended, their mean
/// per-step velocity-tracking reward reached the threshold and the start is passed; it is
/// capped at 1 and never falls.
#[test]
fn gated_command_level_follows_legged_gyms_rule() {
    use pfg::task::{GateTally, GatedCommandCurriculum, gated_level};
    let g = GatedCommandCurriculum {
        enabled: true,
        threshold: 0.8,
        step: 0.25,
        min_episodes: 4,
        start_iteration: 10,
        ..Default::default()
    };
    let tally = |mean: f64, episodes: usize| GateTally {
        sum: mean * episodes as f64,
        episodes,
    };
    assert_eq!(
        gated_level(&g, 0.0, tally(0.9, 8), 9),
        0.0,
        "before the start"
    );
    assert_eq!(gated_level(&g, 0.0, tally(0.9, 8), 10), 0.25);
    assert_eq!(
        gated_level(&g, 0.5, tally(0.8, 4), 11),
        0.75,
        "the threshold itself passes"
    );
    assert_eq!(
        gated_level(&g, 0.5, tally(0.79, 40), 11),
        0.5,
        "below the threshold"
    );
    assert_eq!(
        gated_level(&g, 0.5, tally(1.0, 3), 11),
        0.5,
        "too few episodes"
    );
    assert_eq!(
        gated_level(&g, 0.5, GateTally::default(), 11),
        0.5,
        "none ended"
    );
    assert_eq!(
        gated_level(&g, 0.9, tally(0.95, 8), 12),
        1.0,
        "capped at the final ranges"
    );
    // The ranges at a level: each end linear between the base and the final ranges.
    let o = pfg::task::CommandOptions {
        gated: g,
        ..Default::default()
    };
    let r = pfg::task::gated_ranges(&o, 0.5);
    assert!((r.vx[0] + 1.15).abs() < 1e-12 && (r.vx[1] - 1.15).abs() < 1e-12);
    assert!((r.vy[0] + 0.9).abs() < 1e-12 && (r.wz[1] - 1.15).abs() < 1e-12);
    assert_eq!(pfg::task::gated_ranges(&o, 0.0).vy, o.vy);
}

/// In the env: episodes that end (time-outs every 4 steps) feed the gate; with a threshold
/// every episode passes, each reported iteration widens the ranges by a step, the level is
/// logged as `command_level`, a repeated report of the same iteration changes nothing, and a
/// restored state continues the level.
#[test]
fn gated_command_curriculum_widens_on_ended_episodes_and_resumes() {
    use pfg::task::GatedCommandCurriculum;
    let mut cfg = quiet_cfg();
    cfg.episode_length_s = 0.08;
    cfg.commands.gated = GatedCommandCurriculum {
        enabled: true,
        threshold: 1e-9,
        step: 0.5,
        min_episodes: 2,
        ..Default::default()
    };
    let base = pfg::task::CommandOptions::default();
    let mut env = LocoManip::new(cfg.clone(), 2).unwrap();
    env.reset(2).unwrap();
    env.set_training_progress(0);
    assert_eq!(env.command_ranges().vx, base.vx);
    let zeros = vec![0.0f32; 2 * 18];
    let mut logged = Vec::new();
    for _ in 0..4 {
        let s = env.step(&zeros).unwrap();
        logged.extend(
            s.episode_terms
                .iter()
                .filter(|(n, _)| n == "command_level")
                .map(|(_, v)| *v),
        );
    }
    assert_eq!(logged, [0.0], "one time-out of both envs, at level 0");
    env.set_training_progress(1);
    let half = env.command_ranges();
    assert!((half.vx[1] - 1.15).abs() < 1e-12, "{half:?}");
    env.set_training_progress(1);
    assert_eq!(env.command_ranges(), half, "the same iteration again");
    env.set_training_progress(2);
    assert_eq!(
        env.command_ranges(),
        half,
        "no episode ended in iteration 1"
    );
    let snap = env.save_state().unwrap();
    let mut again = LocoManip::new(cfg.clone(), 2).unwrap();
    again.reset(9).unwrap();
    again.load_state(&snap).unwrap();
    for _ in 0..4 {
        again.step(&zeros).unwrap();
    }
    again.set_training_progress(3);
    assert_eq!(
        again.command_ranges().vx,
        [-1.3, 1.3],
        "the restored level went on"
    );
    // Ten passes of 0.1 reach the final ranges exactly.
    let g = GatedCommandCurriculum {
        enabled: true,
        threshold: 0.5,
        step: 0.1,
        min_episodes: 1,
        ..Default::default()
    };
    let pass = pfg::task::GateTally {
        sum: 1.0,
        episodes: 1,
    };
    let level = (0..10).fold(0.0, |l, k| pfg::task::gated_level(&g, l, pass, k));
    assert_eq!(level, 1.0);
    // The env refuses a gate beside the schedule, and a gate without the term it reads.
    let mut both = cfg.clone();
    both.commands.curriculum.enabled = true;
    let e = LocoManip::new(both, 1).err().unwrap().to_string();
    assert!(
        e.contains("env.commands.gated") && e.contains("curriculum"),
        "{e}"
    );
    let mut blind = cfg.clone();
    blind.rewards.weights.insert("linear_velocity".into(), 0.0);
    let e = LocoManip::new(blind, 1).err().unwrap().to_string();
    assert!(e.contains("linear_velocity"), "{e}");
    // Without the gate nothing is logged as command_level.
    let mut plain = LocoManip::new(quiet_cfg(), 1).unwrap();
    plain.reset(2).unwrap();
    let s = plain.step(&zeros[..18]).unwrap();
    assert!(s.episode_terms.iter().all(|(n, _)| n != "command_level"));
}
