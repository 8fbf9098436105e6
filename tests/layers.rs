//! Physics-constrained output layers: the joint-limit head's guarantee and gradient, and the IK
//! layer's reach and implicit gradient against central differences.

mod common;

use candle_core::{DType, Device, Tensor, Var};
use pfg::diffsim::{IkLayer, JointLimitHead, lie, poses_from_tensor};
use pfg::kinematics::robots;
use pfg::math::Real;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn joint_limit_head_respects_limits_and_has_the_tanh_gradient() {
    let arm = robots::z1_chain();
    let dev = Device::Cpu;
    let head = JointLimitHead::new(&arm, &dev, DType::F64).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let x: Vec<Real> = (0..600).map(|_| rng.random_range(-30.0..30.0)).collect();
    let xv = Var::from_tensor(&Tensor::from_vec(x.clone(), (100, 6), &dev).unwrap()).unwrap();
    let q = head.forward(xv.as_tensor()).unwrap();
    let qv: Vec<Real> = q.flatten_all().unwrap().to_vec1().unwrap();
    for row in qv.chunks(6) {
        assert!(arm.within_limits(row), "{row:?}");
    }
    let g: Vec<Real> = common::grad_of(&q, &xv);
    for (k, (&xi, &gi)) in x.iter().zip(&g).enumerate() {
        let l = arm.joints()[k % 6].limits;
        let want = 0.5 * (l.upper - l.lower) * (1.0 - xi.tanh().powi(2));
        assert!((gi - want).abs() < 1e-12, "{gi} vs {want}");
    }
    // Continuous joints pass through.
    let leg = robots::leg_chain(robots::Leg::FL);
    let h = JointLimitHead::new(&leg, &dev, DType::F64).unwrap();
    let out: Vec<Real> = h
        .forward(&Tensor::new(&[[0.1f64, 5.0, -9.0]], &dev).unwrap())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    assert_eq!(out[1], 5.0);
    assert!(out[2] >= leg.joints()[2].limits.lower);
    assert!(
        h.forward(&Tensor::zeros((2, 4), DType::F64, &dev).unwrap())
            .is_err()
    );
}

/// Targets parameterised by `p (B, 9)`: a 6-D rotation and a translation.
fn targets_of(p: &Tensor) -> Tensor {
    let r = lie::rotation_from_6d(&p.narrow(1, 0, 6).unwrap()).unwrap();
    lie::pose_from_parts(&r, &p.narrow(1, 6, 3).unwrap()).unwrap()
}

#[test]
fn ik_layer_reaches_targets_and_its_gradient_matches_finite_differences() {
    let arm = robots::z1_chain();
    let layer = IkLayer::new(arm.clone(), 100);
    let dev = Device::Cpu;
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let b = 12;
    // Reachable targets: FK of random configurations away from the limits, as (6-D rotation, p).
    let mut params = Vec::new();
    let mut starts = Vec::new();
    for _ in 0..b {
        let mut q = arm.sample_uniform(&mut rng);
        for (qi, j) in q.iter_mut().zip(arm.joints()) {
            *qi = qi.clamp(j.limits.lower + 0.2, j.limits.upper - 0.2);
        }
        let t = arm.forward(&q).unwrap();
        let r = t.rotation.matrix();
        params.extend([
            r[(0, 0)],
            r[(1, 0)],
            r[(2, 0)],
            r[(0, 1)],
            r[(1, 1)],
            r[(2, 1)],
        ]);
        params.extend(t.translation.vector.iter().copied());
        starts.extend(q.iter().map(|v| v + rng.random_range(-0.05..0.05)));
    }
    let pv = Var::from_tensor(&Tensor::from_vec(params.clone(), (b, 9), &dev).unwrap()).unwrap();
    let x = targets_of(pv.as_tensor());
    let q = layer.forward(&x, &starts).unwrap();
    let qv: Vec<Real> = q.flatten_all().unwrap().to_vec1().unwrap();
    let xs = poses_from_tensor(&x).unwrap();
    for k in 0..b {
        let reached = arm.forward(&qv[k * 6..(k + 1) * 6]).unwrap();
        assert!((reached.translation.vector - xs[k].translation.vector).norm() < 1e-9);
    }
    let c: Vec<Real> = (0..b * 6).map(|_| rng.random_range(-1.0..1.0)).collect();
    let ct = Tensor::from_vec(c.clone(), (b, 6), &dev).unwrap();
    let loss_of = |p: &Tensor, start: &[Real]| {
        (layer.forward(&targets_of(p), start).unwrap() * &ct)
            .unwrap()
            .sum_all()
            .unwrap()
    };
    let grad: Vec<Real> = loss_of(pv.as_tensor(), &starts)
        .backward()
        .unwrap()
        .get(pv.as_tensor())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let h = 1e-6;
    for i in 0..b * 9 {
        let mut pp = params.clone();
        let mut pm = params.clone();
        pp[i] += h;
        pm[i] -= h;
        let fp: Real = loss_of(&Tensor::from_vec(pp, (b, 9), &dev).unwrap(), &qv)
            .to_scalar()
            .unwrap();
        let fm: Real = loss_of(&Tensor::from_vec(pm, (b, 9), &dev).unwrap(), &qv)
            .to_scalar()
            .unwrap();
        let fd = (fp - fm) / (2.0 * h);
        assert!(
            (grad[i] - fd).abs() < 1e-5 * (1.0 + fd.abs()),
            "param {i}: autograd {} vs fd {fd}",
            grad[i]
        );
    }
}
