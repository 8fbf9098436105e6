//! The Algorithm-1 IK: success on FK-generated targets (warm and cold), the fast step against
//! the literal n×n formula, determinism of the batch, the failure contract and option errors.

mod common;

use common::percentile;
use pfg::Error;
use pfg::kinematics::{ArmFeasibility, Chain, FkTargets, IkOptions, LimitColumns, ik, robots, se3};
use pfg::math::{Pose, Real, Twist};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const N_TARGETS: usize = 5000;

/// `N` targets from FK of `q` uniform in the limits, warm starts `q + U(-0.05, 0.05)`.
fn problems(arm: &Chain, seed: u64) -> (Vec<Pose>, Vec<Real>, Vec<Real>) {
    let p = FkTargets::sample(arm, N_TARGETS, 0.05, seed);
    (p.targets, p.q_true, p.warm)
}

fn summary(name: &str, reports: &[ik::IkReport]) -> f64 {
    let ok: Vec<_> = reports.iter().filter(|r| r.success).collect();
    let rate = ok.len() as f64 / reports.len() as f64;
    let pe: Vec<f64> = ok.iter().map(|r| r.position_error).collect();
    let re: Vec<f64> = ok.iter().map(|r| r.rotation_error).collect();
    let it: f64 = ok.iter().map(|r| r.iterations as f64).sum::<f64>() / ok.len().max(1) as f64;
    println!(
        "{name}: success {:.2}% ({}/{}), p60 position error {:.2e} m, p60 rotation error {:.2e} rad, mean steps {it:.2}",
        100.0 * rate,
        ok.len(),
        reports.len(),
        if pe.is_empty() {
            f64::NAN
        } else {
            percentile(&pe, 60.0)
        },
        if re.is_empty() {
            f64::NAN
        } else {
            percentile(&re, 60.0)
        },
    );
    rate
}

#[test]
fn warm_started_ik_solves_99_percent_of_5000_fk_targets() {
    let arm = robots::z1_chain();
    let (targets, _, warm) = problems(&arm, 42);
    let mut out = vec![0.0; warm.len()];
    let reports = ik::solve_batch(
        &arm,
        &targets,
        &warm,
        &warm,
        &IkOptions::default(),
        &mut out,
    )
    .unwrap();
    let rate = summary("warm (q + 0.05 rad), paper options", &reports);
    assert!(rate >= 0.99, "warm success {rate}");
    // Every successful solution lies in Θ_arm and reproduces the reported error.
    for (k, r) in reports.iter().enumerate().filter(|(_, r)| r.success) {
        let q = &out[k * 6..(k + 1) * 6];
        assert!(arm.within_limits(q));
        let t = arm.forward(q).unwrap();
        let e = se3::ominus(&targets[k], &t);
        assert!((0.5 * e.norm_squared() - r.cost).abs() < 1e-12);
        assert!(r.cost <= 1e-3);
    }
}

#[test]
fn cold_ik_from_home_is_reported() {
    let arm = robots::z1_chain();
    let (targets, _, _) = problems(&arm, 43);
    let home = FkTargets::repeated(&robots::Z1_HOME, targets.len());
    let mut out = vec![0.0; home.len()];
    for (name, opts) in [
        ("cold from Z1_HOME, paper options", IkOptions::default()),
        (
            "cold from Z1_HOME, 30 iterations, ZeroIfOutward",
            IkOptions {
                max_iterations: 30,
                limit_columns: LimitColumns::ZeroIfOutward,
                ..Default::default()
            },
        ),
    ] {
        let reports = ik::solve_batch(&arm, &targets, &home, &home, &opts, &mut out).unwrap();
        let rate = summary(name, &reports);
        // The reported rate is the fraction of solves whose returned q, checked here by FK,
        // meets the tolerance: a success returns a q within the limits reaching the target
        // (cost recomputed), a failure returns q_real (Z1_HOME, Algorithm 1 line 16) after all
        // iterations, and home itself is off the tolerance there (else 0 steps would succeed).
        let mut verified = 0usize;
        for (k, r) in reports.iter().enumerate() {
            let q = &out[k * 6..(k + 1) * 6];
            let cost = 0.5 * se3::ominus(&targets[k], &arm.forward(q).unwrap()).norm_squared();
            if r.success {
                assert!(arm.within_limits(q), "{name}: solve {k} left the limits");
                assert!(
                    (cost - r.cost).abs() < 1e-12,
                    "{name}: solve {k}: {cost} vs {r:?}"
                );
                assert!(cost <= opts.tolerance, "{name}: solve {k}: {r:?}");
                verified += 1;
            } else {
                assert_eq!(q, robots::Z1_HOME.as_slice(), "{name}: failed solve {k}");
                assert_eq!(r.iterations, opts.max_iterations, "{name}: {r:?}");
                assert!(
                    r.cost > opts.tolerance && cost > opts.tolerance,
                    "{name}: {r:?}"
                );
            }
        }
        assert_eq!(verified as f64 / reports.len() as f64, rate);
        // Cold solves from one pose cannot reach the whole workspace in the iteration budget:
        // clearly below the warm-start figure (>= 0.99 above), and a real fraction succeeds.
        assert!(rate > 0.05 && rate < 0.9, "{name}: {rate}");
    }
}

#[test]
fn fast_step_equals_the_literal_n_by_n_formula() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let weights = [0.5, 0.5, 0.5, 2.0, 2.0, 0.0];
    let mut chains = vec![robots::z1_chain()];
    chains.extend(robots::LEGS.map(robots::leg_chain)); // n = 3 < 6
    for arm in &chains {
        for _ in 0..200 {
            let q0 = arm.sample_uniform(&mut rng);
            let target = arm.forward(&arm.sample_uniform(&mut rng)).unwrap();
            let mut j = arm.body_jacobian(&q0).unwrap();
            if rng.random_bool(0.3) {
                j.column_mut(rng.random_range(0..arm.dof())).fill(0.0); // a zeroed limit column
            }
            let e: Twist = se3::ominus(&target, &arm.forward(&q0).unwrap());
            let fast = ik::dls_step(&j, &e, &weights, 2e-3).unwrap();
            let reference = ik::reference_step(&j, &e, &weights, 2e-3);
            for (a, b) in fast.iter().zip(&reference) {
                assert!(
                    (a - b).abs() < 1e-9 * (1.0 + b.abs()),
                    "fast {a} vs n×n {b}"
                );
            }
        }
    }
}

#[test]
fn one_solver_iteration_is_q_plus_the_step() {
    let arm = robots::z1_chain();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let opts = IkOptions {
        limit_columns: LimitColumns::Keep,
        clamp_to_limits: false,
        ..Default::default()
    };
    let mut checked = 0;
    while checked < 50 {
        let q0 = arm.sample_uniform(&mut rng);
        let target = arm.forward(&arm.sample_uniform(&mut rng)).unwrap();
        let e = se3::ominus(&target, &arm.forward(&q0).unwrap());
        let dq = ik::dls_step(
            &arm.body_jacobian(&q0).unwrap(),
            &e,
            &opts.weights,
            opts.delta,
        )
        .unwrap();
        let q1: Vec<Real> = q0.iter().zip(&dq).map(|(a, b)| a + b).collect();
        let cost0 = 0.5 * e.norm_squared();
        let cost1 = 0.5 * se3::ominus(&target, &arm.forward(&q1).unwrap()).norm_squared();
        if cost1 >= cost0 {
            continue;
        }
        // A tolerance between the two costs makes the solver accept exactly its first update.
        let o = IkOptions {
            tolerance: cost1 * (1.0 + 1e-9),
            ..opts.clone()
        };
        let sol = ik::solve(&arm, &target, &q0, &q0, &o).unwrap();
        assert!(sol.success() && sol.report.iterations == 1);
        for (a, b) in sol.q.iter().zip(&q1) {
            assert!((a - b).abs() < 1e-12);
        }
        checked += 1;
    }
}

#[test]
fn batch_is_deterministic_and_independent_of_thread_count() {
    let arm = robots::z1_chain();
    let (targets, _, warm) = problems(&arm, 44);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let mut out = vec![0.0; warm.len()];
        let reports = pool.install(|| {
            ik::solve_batch(
                &arm,
                &targets,
                &warm,
                &warm,
                &IkOptions::default(),
                &mut out,
            )
            .unwrap()
        });
        (out, reports)
    };
    let (a, ra) = run(1);
    let (b, rb) = run(2);
    assert_eq!(a, b);
    assert_eq!(ra, rb);
    // And equal to the single-problem entry point.
    for k in (0..N_TARGETS).step_by(97) {
        let s = ik::solve(
            &arm,
            &targets[k],
            &warm[k * 6..k * 6 + 6],
            &warm[k * 6..k * 6 + 6],
            &IkOptions::default(),
        )
        .unwrap();
        assert_eq!(s.q, a[k * 6..k * 6 + 6]);
        assert_eq!(s.report, ra[k]);
    }
}

#[test]
fn failure_returns_q_real_and_the_last_error() {
    let arm = robots::z1_chain();
    let far = Pose::translation(3.0, 0.0, 0.0); // beyond the 0.7 m reach
    let warm = robots::Z1_HOME;
    let real = [0.1, 0.2, -0.3, 0.4, -0.5, 0.6];
    let sol = ik::solve(&arm, &far, &warm, &real, &IkOptions::default()).unwrap();
    assert!(!sol.success());
    assert_eq!(sol.q, real);
    assert_eq!(sol.report.iterations, 10);
    assert!(sol.report.position_error > 2.0);
}

#[test]
fn warm_start_at_the_solution_takes_zero_steps() {
    let arm = robots::z1_chain();
    let q = [0.3, 1.0, -1.1, 0.2, 0.1, -0.4];
    let sol = ik::solve(
        &arm,
        &arm.forward(&q).unwrap(),
        &q,
        &q,
        &IkOptions::default(),
    )
    .unwrap();
    assert!(sol.success());
    assert_eq!(sol.report.iterations, 0);
    assert_eq!(sol.q, q);
}

#[test]
fn paper_mode_keeps_a_joint_on_its_limit() {
    // With the paper's column zeroing, a joint that starts on a bound stays there, so a target
    // needing joint2 = 0.8 cannot be met from joint2 = 0 (its lower bound).
    let arm = robots::z1_chain();
    let start = [0.0, 0.0, -1.0, 0.0, 0.0, 0.0];
    let target = arm.forward(&[0.3, 0.8, -1.2, 0.2, 0.1, 0.0]).unwrap();
    let mut out = [0.0; 6];
    let paper = IkOptions {
        max_iterations: 30,
        ..Default::default()
    };
    let r = ik::solve_into(&arm, &target, &start, &start, &paper, &mut out).unwrap();
    assert!(!r.success, "{r:?}");
    let outward = IkOptions {
        limit_columns: LimitColumns::ZeroIfOutward,
        max_iterations: 30,
        ..Default::default()
    };
    let r2 = ik::solve_into(&arm, &target, &start, &start, &outward, &mut out).unwrap();
    assert!(
        r2.success,
        "ZeroIfOutward lets joint2 leave its bound: {r2:?}"
    );
    assert!(out[1] > 0.1);
}

#[test]
fn bad_options_and_shapes_are_errors() {
    let arm = robots::z1_chain();
    let t = Pose::identity();
    let q = [0.0; 6];
    for (opts, field) in [
        (
            IkOptions {
                tolerance: 0.0,
                ..Default::default()
            },
            "tolerance",
        ),
        (
            IkOptions {
                delta: -1.0,
                ..Default::default()
            },
            "delta",
        ),
        (
            IkOptions {
                weights: [0.0; 6],
                ..Default::default()
            },
            "weights",
        ),
        (
            IkOptions {
                weights: [1.0, 1.0, f64::NAN, 1.0, 1.0, 1.0],
                ..Default::default()
            },
            "weights",
        ),
    ] {
        let e = ik::solve(&arm, &t, &q, &q, &opts).unwrap_err();
        assert!(
            matches!(&e, Error::InvalidArgument { what, .. } if what.ends_with(field)),
            "{e}"
        );
    }
    let e = ik::solve(&arm, &t, &q[..5], &q, &IkOptions::default()).unwrap_err();
    assert!(matches!(e, Error::Shape { .. }), "{e}");
    let mut out = vec![0.0; 12];
    let e = ik::solve_batch(
        &arm,
        &[t, t],
        &[0.0; 12],
        &[0.0; 11],
        &IkOptions::default(),
        &mut out,
    )
    .unwrap_err();
    assert!(e.to_string().contains("q_real"), "{e}");
    let e = ik::solve(
        &arm,
        &Pose::translation(f64::NAN, 0.0, 0.0),
        &q,
        &q,
        &IkOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(e, Error::NonFinite { .. }), "{e}");
    // Unknown fields in a serialized options block are rejected by name.
    let e = serde_json::from_str::<IkOptions>(r#"{"max_iterations": 5, "tolerence": 0.1}"#)
        .unwrap_err();
    assert!(e.to_string().contains("tolerence"), "{e}");
}

#[test]
fn feasibility_moves_the_world_target_into_the_arm_base() {
    let fs = ArmFeasibility::aliengo_z1();
    let arm = fs.chain().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut trunks = Vec::new();
    let mut targets = Vec::new();
    let mut q_prev = Vec::new();
    for _ in 0..200 {
        // A trunk somewhere in the world, tilted, and a target reachable from it.
        let trunk = se3::exp(&Twist::new(
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.3..0.3),
            rng.random_range(-3.0..3.0),
            rng.random_range(-5.0..5.0),
            rng.random_range(-5.0..5.0),
            0.4,
        ));
        let q = arm.sample_uniform(&mut rng);
        let target = trunk * fs.mount() * arm.forward(&q).unwrap();
        let one = fs.check(&trunk, &target, &q, &q).unwrap();
        assert!(
            one.feasible && one.report.iterations == 0,
            "{:?}",
            one.report
        );
        let mut w: Vec<Real> = q
            .iter()
            .map(|v| v + rng.random_range(-0.03..0.03))
            .collect();
        arm.clamp_to_limits(&mut w);
        trunks.push(trunk);
        targets.push(target);
        q_prev.extend(w);
    }
    // Batched: the warm-start buffer is overwritten with q_ideal.
    let real = q_prev.clone();
    let reports = fs
        .check_batch(&trunks, &targets, &mut q_prev, &real)
        .unwrap();
    let rate = reports.iter().filter(|r| r.success).count() as f64 / reports.len() as f64;
    assert!(rate > 0.97, "{rate}");
    for (k, r) in reports.iter().enumerate() {
        let q = &q_prev[k * 6..k * 6 + 6];
        if r.success {
            let reached = trunks[k] * fs.mount() * arm.forward(q).unwrap();
            assert!((reached.translation.vector - targets[k].translation.vector).norm() < 0.05);
        } else {
            assert_eq!(q, &real[k * 6..k * 6 + 6]);
        }
    }
    // A target 3 m above the trunk is infeasible whatever the arm does.
    let trunk = Pose::translation(0.0, 0.0, 0.4);
    let high = Pose::translation(0.0, 0.0, 3.4);
    let r = fs
        .check(&trunk, &high, &robots::Z1_HOME, &robots::Z1_HOME)
        .unwrap();
    assert!(!r.feasible && r.q_ideal == robots::Z1_HOME);
}

#[test]
fn zero_dof_chains_report_their_fixed_pose_error() {
    let model = robots::z1();
    let fixed = Chain::from_model(&model, "link00", "link00").unwrap();
    assert_eq!(fixed.dof(), 0);
    let targets = [Pose::identity(), Pose::translation(0.3, 0.0, 0.0)];
    for reports in [
        ik::solve_batch(&fixed, &targets, &[], &[], &IkOptions::default(), &mut []).unwrap(),
        ik::minimize_batch(&fixed, &targets, &[], &IkOptions::default(), &mut []).unwrap(),
    ] {
        assert!(reports[0].success && reports[0].cost == 0.0);
        assert!(
            !reports[1].success && (reports[1].position_error - 0.3).abs() < 1e-12,
            "{:?}",
            reports[1]
        );
    }
}
