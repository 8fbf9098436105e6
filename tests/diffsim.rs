//! Differentiable kinematics on candle tensors against the nalgebra kinematics: values to 1e-9
//! in f64, gradients against the analytic Jacobian and central differences, the SE(3) log on
//! tensors including θ = 0 and θ near π.

mod common;

use candle_core::{DType, Device, Tensor, Var};
use pfg::diffsim::{FkOp, TensorChain, lie, poses_from_tensor, poses_to_tensor};
use pfg::kinematics::{Chain, robots, se3};
use pfg::math::{Pose, Real, Twist, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn chains() -> Vec<Chain> {
    let mut v = vec![
        robots::z1_chain(),
        robots::aliengo_z1_arm_chain(),
        robots::leg_chain(robots::Leg::RL),
    ];
    // A chain with general axes and a prismatic joint.
    let d = Vec3::new(0.3, -0.4, 0.866).normalize();
    let screws = vec![
        se3::twist(&d, &(-d.cross(&Vec3::new(0.1, 0.2, 0.0)))),
        se3::twist(&Vec3::zeros(), &Vec3::new(0.0, 0.6, 0.8)),
        se3::twist(&Vec3::x(), &Vec3::zeros()),
    ];
    let homes = vec![
        se3::exp(&Twist::new(0.2, 0.1, -0.3, 0.1, 0.2, 0.0)),
        Pose::translation(0.0, 0.3, 0.1),
        Pose::translation(0.4, 0.0, 0.0),
    ];
    let lim = pfg::kinematics::Limits {
        lower: -1.5,
        upper: 1.5,
    };
    v.push(
        Chain::from_screws(
            "general",
            screws,
            homes,
            Pose::translation(0.5, 0.1, 0.2),
            vec![lim; 3],
        )
        .unwrap(),
    );
    v
}

fn random_q(c: &Chain, b: usize, seed: u64) -> Vec<Real> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..b).flat_map(|_| c.sample_uniform(&mut rng)).collect()
}

#[test]
fn tensor_fk_matches_kinematics_in_f64_and_f32() {
    let dev = Device::Cpu;
    for c in chains() {
        let n = c.dof();
        let b = 257;
        let qv = random_q(&c, b, 1);
        let q = Tensor::from_vec(qv.clone(), (b, n), &dev).unwrap();
        let tc = TensorChain::new(&c, &dev, DType::F64).unwrap();
        let poses = poses_from_tensor(&tc.forward(&q).unwrap()).unwrap();
        let frames = tc.joint_frames(&q).unwrap();
        assert_eq!(frames.dims(), &[b, n + 1, 4, 4]);
        let frames = poses_from_tensor(&frames.reshape((b * (n + 1), 4, 4)).unwrap()).unwrap();
        let op = poses_from_tensor(&FkOp::new(c.clone()).forward(&q).unwrap()).unwrap();
        let tc32 = TensorChain::new(&c, &dev, DType::F32).unwrap();
        let p32 =
            poses_from_tensor(&tc32.forward(&q.to_dtype(DType::F32).unwrap()).unwrap()).unwrap();
        for k in 0..b {
            let qk = &qv[k * n..(k + 1) * n];
            let want = c.forward(qk).unwrap();
            assert!(
                common::pose_diff(&poses[k], &want) < 1e-9,
                "{}: tensor path",
                c.model_name()
            );
            assert!(
                common::pose_diff(&op[k], &want) < 1e-12,
                "{}: custom op",
                c.model_name()
            );
            assert!(
                common::pose_diff(&p32[k], &want) < 2e-5,
                "{}: f32 {:e}",
                c.model_name(),
                common::pose_diff(&p32[k], &want)
            );
            let want_frames = c.joint_frames(qk).unwrap();
            for (i, wf) in want_frames.iter().enumerate() {
                assert!(common::pose_diff(&frames[k * (n + 1) + i], wf) < 1e-9);
            }
        }
    }
}

/// `∂/∂q Σ G ∘ T(q)` from autograd, for a tensor-valued FK implementation.
fn autograd(
    f: &dyn Fn(&Tensor) -> Tensor,
    q: &[Real],
    g: &[Real],
    b: usize,
    n: usize,
) -> Vec<Real> {
    let dev = Device::Cpu;
    let qv = Var::from_tensor(&Tensor::from_vec(q.to_vec(), (b, n), &dev).unwrap()).unwrap();
    let gt = Tensor::from_vec(g.to_vec(), (b, 4, 4), &dev).unwrap();
    let loss = (f(qv.as_tensor()) * gt).unwrap().sum_all().unwrap();
    let grads = loss.backward().unwrap();
    grads
        .get(qv.as_tensor())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap()
}

#[test]
fn gradients_match_the_analytic_jacobian_and_finite_differences() {
    for c in chains() {
        let n = c.dof();
        let b = 40;
        let q = random_q(&c, b, 2);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let g: Vec<Real> = (0..b * 16).map(|_| rng.random_range(-1.0..1.0)).collect();
        let tc = TensorChain::new(&c, &Device::Cpu, DType::F64).unwrap();
        let op = FkOp::new(c.clone());
        let g_tensor = autograd(&|q| tc.forward(q).unwrap(), &q, &g, b, n);
        let g_op = autograd(&|q| op.forward(q).unwrap(), &q, &g, b, n);
        for k in 0..b {
            let qk = &q[k * n..(k + 1) * n];
            let gm = pfg::math::Mat4::from_row_slice(&g[16 * k..16 * (k + 1)]);
            let t = c.forward(qk).unwrap().to_homogeneous();
            let js = c.space_jacobian(qk).unwrap();
            for i in 0..n {
                // Analytic: ∂T/∂q_i = [S_i] T.
                let analytic =
                    (gm.component_mul(&(se3::hat(&js.column(i).into_owned()) * t))).sum();
                // Central difference of Σ G∘T.
                let h = 1e-6;
                let mut qp = qk.to_vec();
                let mut qm = qk.to_vec();
                qp[i] += h;
                qm[i] -= h;
                let fd = (gm.component_mul(
                    &(c.forward(&qp).unwrap().to_homogeneous()
                        - c.forward(&qm).unwrap().to_homogeneous()),
                ))
                .sum()
                    / (2.0 * h);
                for (name, got) in [
                    ("tensor", g_tensor[k * n + i]),
                    ("custom op", g_op[k * n + i]),
                ] {
                    assert!(
                        (got - analytic).abs() < 1e-9 * (1.0 + analytic.abs()),
                        "{} {name}: {got} vs analytic {analytic}",
                        c.model_name()
                    );
                    assert!(
                        (got - fd).abs() < 1e-6 * (1.0 + fd.abs()),
                        "{} {name}: {got} vs fd {fd}",
                        c.model_name()
                    );
                }
            }
        }
    }
}

#[test]
fn gradients_at_zero_configuration_are_the_screws_applied_to_the_home_pose() {
    // At q = 0 the tip pose is the home pose M and ∂T/∂q_i = [S_i] M, so the gradient of
    // Σ G ∘ T is Σ G ∘ ([S_i] M).
    let c = robots::z1_chain();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let g: Vec<Real> = (0..16).map(|_| rng.random_range(-1.0..1.0)).collect();
    let gm = pfg::math::Mat4::from_row_slice(&g);
    let tc = TensorChain::new(&c, &Device::Cpu, DType::F64).unwrap();
    let op = FkOp::new(c.clone());
    let g_tensor = autograd(&|q| tc.forward(q).unwrap(), &[0.0; 6], &g, 1, 6);
    let g_op = autograd(&|q| op.forward(q).unwrap(), &[0.0; 6], &g, 1, 6);
    let m = c.forward(&[0.0; 6]).unwrap().to_homogeneous();
    let q0 = Tensor::zeros((1, 6), DType::F64, &Device::Cpu).unwrap();
    let t0 = poses_from_tensor(&tc.forward(&q0).unwrap()).unwrap()[0];
    assert!((t0.to_homogeneous() - m).amax() < 1e-15);
    for i in 0..6 {
        let want = gm.component_mul(&(se3::hat(&c.screws()[i]) * m)).sum();
        for (name, got) in [("tensor", g_tensor[i]), ("custom op", g_op[i])] {
            assert!(
                (got - want).abs() < 1e-12,
                "joint {i} {name}: {got} vs [S_i] M {want}"
            );
        }
    }
}

fn poses_near(kind: usize, rng: &mut ChaCha8Rng) -> Pose {
    let axis = Vec3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    )
    .normalize();
    let theta = match kind {
        0 => rng.random_range(0.0..1e-3),
        1 => rng.random_range(1e-3..3.0),
        2 => std::f64::consts::PI - rng.random_range(0.0..0.3),
        _ => rng.random_range(0.0..std::f64::consts::PI),
    };
    se3::exp(&se3::twist(
        &(axis * theta),
        &Vec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ),
    ))
}

#[test]
fn tensor_se3_log_matches_kinematics_everywhere() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut poses: Vec<Pose> = (0..2000).map(|k| poses_near(k % 4, &mut rng)).collect();
    poses.push(Pose::identity());
    poses.push(se3::exp(&Twist::new(
        std::f64::consts::PI,
        0.0,
        0.0,
        0.1,
        0.2,
        0.3,
    )));
    let t = poses_to_tensor(&poses, &Device::Cpu, DType::F64).unwrap();
    let logs: Vec<Real> = lie::se3_log(&t)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    for (k, p) in poses.iter().enumerate() {
        let want = se3::log(p);
        let got = Twist::from_row_slice(&logs[6 * k..6 * k + 6]);
        // At exactly π, ±ω describe the same rotation: compare through exp.
        let ok = (got - want).amax() < 1e-9 || common::pose_diff(&se3::exp(&got), p) < 1e-9;
        assert!(ok, "pose {k}: tensor {got:?} vs {want:?}");
    }
    // f32 agrees to single precision.
    let l32: Vec<f32> = lie::se3_log(&t.to_dtype(DType::F32).unwrap())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    for (a, b) in l32.iter().zip(&logs).take(6 * 1500) {
        assert!((*a as f64 - b).abs() < 2e-4 * (1.0 + b.abs()), "{a} vs {b}");
    }
}

/// `L(x) = Σ k ∘ (T_a ⊖ T_b(x))` with `T_b(x) = T_0 · exp(x)`: autograd gradient against central
/// differences at zero error (x with `T_b = T_a`, where the log's θ = 0 branch is taken) and at
/// random `T_a`, rotations near π included (relative angles up to π − 0.06 with this seed).
#[test]
fn tensor_ominus_gradient_matches_fd_at_zero_error_and_elsewhere() {
    let dev = Device::Cpu;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let weights: Vec<Real> = (0..6).map(|_| rng.random_range(-1.0..1.0)).collect();
    let wt = Tensor::from_vec(weights.clone(), (1, 6), &dev).unwrap();
    let loss_of = |a: &Pose, b_param: &Tensor| -> Tensor {
        let ta = poses_to_tensor(&[*a], &dev, DType::F64).unwrap();
        // T_b = exp(hat(x)) built with tensor ops: rotation from the 6-D map of a perturbed frame,
        // translation from x directly — a smooth parameterisation of poses.
        let r = lie::rotation_from_6d(&b_param.narrow(1, 0, 6).unwrap()).unwrap();
        let tb = lie::pose_from_parts(&r, &b_param.narrow(1, 6, 3).unwrap()).unwrap();
        lie::ominus(&ta, &tb)
            .unwrap()
            .broadcast_mul(&wt)
            .unwrap()
            .sum_all()
            .unwrap()
    };
    for case in 0..30 {
        let x0: Vec<Real> = (0..9).map(|_| rng.random_range(-1.0..1.0)).collect();
        let x = Var::from_tensor(&Tensor::from_vec(x0.clone(), (1, 9), &dev).unwrap()).unwrap();
        // Case 0..10: a = b exactly (zero error); else a random pose.
        let tb_value = {
            let r = lie::rotation_from_6d(&x.as_tensor().narrow(1, 0, 6).unwrap()).unwrap();
            poses_from_tensor(
                &lie::pose_from_parts(&r, &x.as_tensor().narrow(1, 6, 3).unwrap()).unwrap(),
            )
            .unwrap()[0]
        };
        let a = if case < 10 {
            tb_value
        } else {
            poses_near(case % 4, &mut rng)
        };
        let loss = loss_of(&a, x.as_tensor());
        if case < 10 {
            let l: Real = loss.to_scalar().unwrap();
            assert!(l.abs() < 1e-12, "case {case}: T_a ⊖ T_a weighs {l}");
        }
        let grad: Vec<Real> = loss
            .backward()
            .unwrap()
            .get(x.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        for i in 0..9 {
            let h = 1e-6;
            let mut xp = x0.clone();
            let mut xm = x0.clone();
            xp[i] += h;
            xm[i] -= h;
            let fp: Real = loss_of(&a, &Tensor::from_vec(xp, (1, 9), &dev).unwrap())
                .to_scalar()
                .unwrap();
            let fm: Real = loss_of(&a, &Tensor::from_vec(xm, (1, 9), &dev).unwrap())
                .to_scalar()
                .unwrap();
            let fd = (fp - fm) / (2.0 * h);
            assert!(
                (grad[i] - fd).abs() < 1e-5 * (1.0 + fd.abs()),
                "case {case} coord {i}: autograd {} vs fd {fd}",
                grad[i]
            );
        }
    }
}

#[test]
fn wrong_shapes_and_dtypes_are_errors() {
    let c = robots::z1_chain();
    let tc = TensorChain::new(&c, &Device::Cpu, DType::F64).unwrap();
    let q = Tensor::zeros((4, 5), DType::F64, &Device::Cpu).unwrap();
    let e = tc.forward(&q).unwrap_err();
    assert!(e.to_string().contains("(B, 6)"), "{e}");
    let q32 = Tensor::zeros((4, 6), DType::F32, &Device::Cpu).unwrap();
    assert!(tc.forward(&q32).unwrap_err().to_string().contains("dtype"));
    assert!(FkOp::new(c.clone()).forward(&q).is_err());
    assert!(TensorChain::new(&c, &Device::Cpu, DType::U8).is_err());
}
