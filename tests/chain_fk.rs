//! Forward kinematics and Jacobians of PoE chains: published Z1 poses, finite differences,
//! consistency between the entry points, singular configurations and input errors.

mod common;

use pfg::Error;
use pfg::kinematics::{Chain, IkOptions, Limits, robots, se3};
use pfg::math::{Pose, Real, Twist, Vec3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Central difference of the tip pose along joint `i`, returned as the spatial twist
/// `vee(Ṫ T⁻¹)` and the body twist `vee(T⁻¹ Ṫ)`.
fn fd_columns(chain: &Chain, q: &[Real], i: usize, h: Real) -> (Twist, Twist) {
    let mut qp = q.to_vec();
    let mut qm = q.to_vec();
    qp[i] += h;
    qm[i] -= h;
    let tp = chain.forward(&qp).unwrap().to_homogeneous();
    let tm = chain.forward(&qm).unwrap().to_homogeneous();
    let t = chain.forward(q).unwrap().to_homogeneous();
    let dt = (tp - tm) / (2.0 * h);
    let tinv = t.try_inverse().unwrap();
    (se3::vee(&(dt * tinv)), se3::vee(&(tinv * dt)))
}

fn check_jacobians(chain: &Chain, q: &[Real]) {
    let js = chain.space_jacobian(q).unwrap();
    let jb = chain.body_jacobian(q).unwrap();
    for i in 0..chain.dof() {
        let (s, b) = fd_columns(chain, q, i, 1e-6);
        let es = (js.column(i) - s).amax();
        let eb = (jb.column(i) - b).amax();
        assert!(
            es <= 1e-6 && eb <= 1e-6,
            "joint {i} at q {q:?}: space err {es:e}, body err {eb:e}"
        );
    }
}

#[test]
fn z1_published_poses() {
    // Facts from the vendor description: flange at (-0.0128, 0, 0.1605) at q = 0 and at
    // (0.0889, 0, 0.2910) at the Menagerie home configuration (rounded to 0.1 mm there).
    let arm = robots::z1_chain();
    assert_eq!(arm.dof(), 6);
    assert_eq!(
        arm.joint_names(),
        ["joint1", "joint2", "joint3", "joint4", "joint5", "joint6"]
    );
    let t0 = arm.forward(&[0.0; 6]).unwrap();
    assert!((t0.translation.vector - Vec3::new(-0.0128, 0.0, 0.1605)).norm() < 1e-12);
    let th = arm.forward(&robots::Z1_HOME).unwrap();
    assert!(
        (th.translation.vector - Vec3::new(0.0889, 0.0, 0.2910)).norm() < 1e-4,
        "{}",
        th.translation.vector
    );
}

#[test]
fn jacobians_match_central_differences_on_random_q() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let arm = robots::z1_chain();
    for _ in 0..200 {
        let q = arm.sample_uniform(&mut rng);
        check_jacobians(&arm, &q);
    }
    for leg in robots::LEGS {
        let c = robots::leg_chain(leg);
        for _ in 0..50 {
            check_jacobians(&c, &c.sample_uniform(&mut rng));
        }
    }
}

#[test]
fn prismatic_chain_jacobian_and_fk() {
    // A Cartesian xy-stage with a revolute wrist: FK known in closed form.
    let screws = vec![
        se3::twist(&Vec3::zeros(), &Vec3::x()),
        se3::twist(&Vec3::zeros(), &Vec3::y()),
        se3::twist(&Vec3::z(), &(-Vec3::z().cross(&Vec3::zeros()))),
    ];
    let home = Pose::translation(0.5, 0.0, 0.0);
    let lim = Limits {
        lower: -1.0,
        upper: 1.0,
    };
    let c = Chain::from_screws(
        "stage",
        screws,
        vec![Pose::identity(); 3],
        home,
        vec![lim; 3],
    )
    .unwrap();
    let t = c
        .forward(&[0.2, -0.3, std::f64::consts::FRAC_PI_2])
        .unwrap();
    assert!((t.translation.vector - Vec3::new(0.2, 0.2, 0.0)).norm() < 1e-12);
    check_jacobians(&c, &[0.2, -0.3, 0.4]);
}

#[test]
fn joint_frames_end_with_the_tip_and_match_sub_chains() {
    let model = robots::z1();
    let arm = robots::z1_chain();
    let q = [0.4, 1.1, -0.9, 0.3, -0.6, 1.2];
    let frames = arm.joint_frames(&q).unwrap();
    assert_eq!(frames.len(), 7);
    assert!(common::pose_diff(&frames[6], &arm.forward(&q).unwrap()) < 1e-15);
    for k in 1..=6 {
        let sub = Chain::from_model(&model, "link00", &format!("link0{k}")).unwrap();
        let t = sub.forward(&q[..k]).unwrap();
        assert!(common::pose_diff(&frames[k - 1], &t) < 1e-12, "frame {k}");
    }
}

/// `E = ½ eᵀe` with `e = target ⊖ FK(q)` (unit weights, as the default IK) and the position
/// distance, recomputed from the forward kinematics.
fn ik_cost(chain: &Chain, target: &Pose, q: &[Real]) -> (Real, Real) {
    let reached = chain.forward(q).unwrap();
    let e = se3::ominus(target, &reached);
    (
        0.5 * e.norm_squared(),
        (target.translation.vector - reached.translation.vector).norm(),
    )
}

#[test]
fn singular_configurations_give_exact_fk_jacobians_and_ik() {
    let arm = robots::z1_chain();
    // Stretched arm (joint3 at its bound opening the elbow fully), aligned wrist (joint5 = 0
    // puts joint4 and joint6 in one plane), and the folded rest pose on two limits.
    let cases: [[Real; 6]; 4] = [
        [0.0, 1.5, -2.8797932657906435 + 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [1.0, 1.2, -1.2, 0.0, 0.0, 0.0],
        [0.0, std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0, 0.0],
    ];
    let mut solved: Vec<bool> = Vec::new();
    for q in cases {
        // FK equals the literal product of exponentials; both Jacobians equal central
        // differences of it.
        let t = arm.forward(&q).unwrap();
        assert!(common::pose_diff(&t, &arm.forward_poe(&q).unwrap()) < 1e-12);
        check_jacobians(&arm, &q);
        // IK to a target 1 cm along the tip's x from the singular start. With the default
        // tolerance (E ≤ 10⁻³) the start already meets it: E = ½ · 0.01² and q is returned.
        let target = arm.forward(&q).unwrap() * Pose::translation(0.01, 0.0, 0.0);
        let sol = pfg::kinematics::ik::solve(&arm, &target, &q, &q, &Default::default()).unwrap();
        assert!(
            sol.success() && sol.report.iterations == 0,
            "{:?}",
            sol.report
        );
        assert_eq!(sol.q, q.to_vec());
        assert!(
            (sol.report.cost - 0.5 * 0.01 * 0.01).abs() < 1e-12,
            "{:?}",
            sol.report
        );
        assert!((sol.report.position_error - 0.01).abs() < 1e-12);
        // With a tight tolerance the solver has to move through the singularity: the reported
        // cost is that of FK(q) at the returned joints, and success says whether it is within
        // the tolerance (on failure q is q_real, the start, whose cost is ½ · 0.01²).
        let tight = IkOptions {
            tolerance: 1e-10,
            max_iterations: 100,
            ..Default::default()
        };
        let sol = pfg::kinematics::ik::solve(&arm, &target, &q, &q, &tight).unwrap();
        let (cost, position) = ik_cost(&arm, &target, &sol.q);
        assert_eq!(
            sol.success(),
            cost <= tight.tolerance,
            "q {q:?}: {:?}",
            sol.report
        );
        solved.push(sol.success());
        if sol.success() {
            assert!(sol.report.iterations > 0);
            assert!(
                (sol.report.cost - cost).abs() < 1e-15,
                "{:?} vs {cost:e}",
                sol.report
            );
            assert!((sol.report.position_error - position).abs() < 1e-12);
        } else {
            assert_eq!(sol.q, q.to_vec());
            assert!((cost - 0.5 * 0.01 * 0.01).abs() < 1e-12);
        }
    }
    // The three starts with a joint on a limit (whose Jacobian column the paper's IK zeroes)
    // cannot make the 1 cm move to 10⁻¹⁰; the one inside the limits does.
    assert_eq!(solved, [false, false, true, false]);
}

#[test]
fn wrong_inputs_are_errors_not_panics() {
    let arm = robots::z1_chain();
    match arm.forward(&[0.0; 5]) {
        Err(Error::Shape { what, .. }) => assert!(what.contains("link00->link06"), "{what}"),
        other => panic!("expected a shape error, got {other:?}"),
    }
    match arm.body_jacobian(&[0.0, 0.0, f64::NAN, 0.0, 0.0, 0.0]) {
        Err(Error::NonFinite { what, .. }) => assert!(what.contains("joint3"), "{what}"),
        other => panic!("expected a non-finite error, got {other:?}"),
    }
    let bad = Chain::from_screws(
        "bad",
        vec![Twist::new(0.0, 0.0, 2.0, 0.0, 0.0, 0.0)],
        vec![Pose::identity()],
        Pose::identity(),
        vec![Limits::UNBOUNDED],
    );
    assert!(matches!(bad, Err(Error::InvalidArgument { .. })));
    let short = Chain::from_screws(
        "short",
        vec![Twist::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0)],
        vec![],
        Pose::identity(),
        vec![Limits::UNBOUNDED],
    );
    assert!(matches!(short, Err(Error::Shape { .. })));
}

#[test]
fn chain_serde_round_trip_keeps_fk() {
    let arm = robots::z1_chain();
    let json = serde_json::to_string(&arm).unwrap();
    let back: Chain = serde_json::from_str(&json).unwrap();
    let q = [0.1, 0.9, -1.3, 0.4, 0.2, -0.8];
    assert!(common::pose_diff(&arm.forward(&q).unwrap(), &back.forward(&q).unwrap()) == 0.0);
}

#[test]
fn builtin_masses_match_published_totals() {
    // Aliengo 24.937 kg; Aliengo + Z1 with gripper 30.158 kg; Z1 without gripper 4.41872 kg.
    assert!((robots::aliengo().total_mass() - 24.937).abs() < 1e-9);
    assert!((robots::aliengo_z1().total_mass() - 30.158).abs() < 5e-4);
    assert!((robots::z1().total_mass() - 4.41872).abs() < 1e-5);
    // The chain keeps the moving bodies: everything but link00.
    let arm = robots::z1_chain();
    assert!((arm.moving_mass() - (4.41872 - 0.47247481)).abs() < 1e-5);
    // Fixed children are merged: the calf body carries calf + foot.
    let leg = robots::leg_chain(robots::Leg::FR);
    let calf = leg.joints()[2].body.as_ref().unwrap();
    assert!((calf.mass - (0.207 + 0.06)).abs() < 1e-12);
}

/// The local-frame kernel equals the literal space-form product on every kind of axis:
/// coordinate axes (built-in robots), general axes (rotated origins), prismatic joints, and
/// chains given directly as screws with `M_i ≠` the joint frames.
#[test]
fn kernel_equals_literal_poe_product() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut chains = vec![robots::z1_chain(), robots::aliengo_z1_arm_chain()];
    chains.extend(robots::LEGS.map(robots::leg_chain));
    // Random screws through random points, random link poses.
    for _ in 0..20 {
        use rand::Rng;
        let n = rng.random_range(1..8);
        let mut screws = Vec::new();
        let mut homes = Vec::new();
        let mut limits = Vec::new();
        for _ in 0..n {
            let d = Vec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
            .normalize();
            let p = Vec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            screws.push(if rng.random_bool(0.2) {
                se3::twist(&Vec3::zeros(), &d)
            } else {
                se3::twist(&d, &(-d.cross(&p)))
            });
            homes.push(se3::exp(&Twist::new(
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                p.x,
                p.y,
                p.z,
            )));
            limits.push(Limits {
                lower: -2.0,
                upper: 2.0,
            });
        }
        let m = se3::exp(&Twist::new(0.3, -0.2, 0.1, 0.5, 0.5, 0.5));
        chains.push(Chain::from_screws("random", screws, homes, m, limits).unwrap());
    }
    for c in &chains {
        for _ in 0..100 {
            let q = c.sample_uniform(&mut rng);
            let fast = c.forward(&q).unwrap();
            let poe = c.forward_poe(&q).unwrap();
            assert!(
                common::pose_diff(&fast, &poe) < 1e-12,
                "{}: {:e}",
                c.model_name(),
                common::pose_diff(&fast, &poe)
            );
            // T_i(q) = e^{[S_1]q_1} ⋯ e^{[S_i]q_i} M_i
            let frames = c.joint_frames(&q).unwrap();
            let mut t = Pose::identity();
            for i in 0..c.dof() {
                t *= se3::exp_unit_screw(&c.screws()[i], q[i]);
                assert!(common::pose_diff(&frames[i], &(t * c.joint_home_poses()[i])) < 1e-12);
            }
            check_jacobians(c, &q);
        }
    }
}
