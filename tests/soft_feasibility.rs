//! The soft feasibility term: gradients w.r.t. trunk pose and target against central
//! differences, finiteness at zero error, and its ROC AUC against the binary FS.

mod common;

use candle_core::{DType, Device, Tensor, Var};
use pfg::diffsim::{SoftFeasibility, lie, poses_to_tensor};
use pfg::kinematics::{ArmFeasibility, robots, se3};
use pfg::math::{Pose, Real, Twist, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `F_soft` for a trunk at `(x, y, h)` with roll/pitch/yaw `rpy` and a world target pose given as
/// position `p` and a fixed orientation.
fn f_soft(
    sf: &SoftFeasibility,
    trunk: &[Real; 6],
    target_p: &[Real; 3],
    target_r: &Pose,
    warm: &mut [Real],
) -> (Real, Vec<Real>, Vec<Real>) {
    let dev = Device::Cpu;
    let tv = Var::from_tensor(
        &Tensor::new(&trunk[..], &dev)
            .unwrap()
            .reshape((1, 6))
            .unwrap(),
    )
    .unwrap();
    let pv = Var::from_tensor(
        &Tensor::new(&target_p[..], &dev)
            .unwrap()
            .reshape((1, 3))
            .unwrap(),
    )
    .unwrap();
    let trunk_t = lie::pose_from_xyz_rpy(
        &tv.as_tensor().narrow(1, 0, 3).unwrap(),
        &tv.as_tensor().narrow(1, 3, 3).unwrap(),
    )
    .unwrap();
    let rot = poses_to_tensor(&[*target_r], &dev, DType::F64)
        .unwrap()
        .narrow(1, 0, 3)
        .unwrap()
        .narrow(2, 0, 3)
        .unwrap();
    let target_t = lie::pose_from_parts(&rot, pv.as_tensor()).unwrap();
    let f = sf.evaluate(&trunk_t, &target_t, warm).unwrap();
    let value: Real = f.sum_all().unwrap().to_scalar().unwrap();
    let g = f.sum_all().unwrap().backward().unwrap();
    let gt = g
        .get(tv.as_tensor())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let gp = g
        .get(pv.as_tensor())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    (value, gt, gp)
}

#[test]
fn gradients_match_central_differences() {
    let sf = SoftFeasibility::aliengo_z1();
    let arm = sf.chain().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut checked = 0;
    for case in 0..24 {
        let trunk = [
            0.1,
            -0.2,
            rng.random_range(0.25..0.5),
            rng.random_range(-0.2..0.2),
            rng.random_range(-0.4..0.4),
            0.3,
        ];
        // A reachable pose moved off by 0 to 25 cm: inside and outside the reachable set.
        let q = arm.sample_uniform(&mut rng);
        let trunk_pose = pfg::math::pose_from_xyz_rpy(
            [trunk[0], trunk[1], trunk[2]],
            [trunk[3], trunk[4], trunk[5]],
        );
        let reach = trunk_pose * sf.mount() * arm.forward(&q).unwrap();
        let off = (case % 4) as Real * 0.08;
        let p = reach.translation.vector + Vec3::new(off, -0.5 * off, 0.3 * off);
        let target_r = Pose::from_parts(Default::default(), reach.rotation);
        let mut warm = q.clone();
        let (f0, gt, gp) = f_soft(&sf, &trunk, &[p.x, p.y, p.z], &target_r, &mut warm);
        assert!(f0 > 0.0 && f0 <= 1.0 && gt.iter().chain(&gp).all(|g| g.is_finite()));
        let q_star = warm.clone();
        let h = 1e-6;
        let fd = |i: usize| {
            let (mut tp, mut tm) = (trunk, trunk);
            let (mut pp, mut pm) = ([p.x, p.y, p.z], [p.x, p.y, p.z]);
            if i < 6 {
                tp[i] += h;
                tm[i] -= h;
            } else {
                pp[i - 6] += h;
                pm[i - 6] -= h;
            }
            let fp = f_soft(&sf, &tp, &pp, &target_r, &mut q_star.clone()).0;
            let fm = f_soft(&sf, &tm, &pm, &target_r, &mut q_star.clone()).0;
            (fp - fm) / (2.0 * h)
        };
        for i in 0..9 {
            let g = if i < 6 { gt[i] } else { gp[i - 6] };
            let d = fd(i);
            assert!(
                (g - d).abs() < 1e-5 + 1e-3 * d.abs(),
                "case {case} input {i}: autograd {g} vs fd {d} (F = {f0})"
            );
        }
        checked += 1;
    }
    assert_eq!(checked, 24);
}

#[test]
fn value_is_one_with_finite_gradient_at_zero_error() {
    let sf = SoftFeasibility::aliengo_z1();
    let q = [0.2, 1.2, -1.1, 0.3, 0.2, -0.4];
    let trunk = [0.0, 0.0, 0.4, 0.0, 0.1, 0.0];
    let tp = pfg::math::pose_from_xyz_rpy([0.0, 0.0, 0.4], [0.0, 0.1, 0.0]);
    let target = tp * sf.mount() * sf.chain().forward(&q).unwrap();
    let tr = Pose::from_parts(Default::default(), target.rotation);
    let v = target.translation.vector;
    let (f, gt, gp) = f_soft(&sf, &trunk, &[v.x, v.y, v.z], &tr, &mut q.to_vec());
    assert!((f - 1.0).abs() < 1e-9, "{f}");
    assert!(
        gt.iter()
            .chain(&gp)
            .all(|g| g.is_finite() && g.abs() < 1e-6),
        "{gt:?} {gp:?}"
    );
}

/// ROC AUC by the rank-sum (Mann–Whitney) statistic, ties counted half.
fn roc_auc(scores: &[Real], labels: &[bool]) -> Real {
    let mut idx: Vec<usize> = (0..scores.len()).collect();
    idx.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
    let mut ranks = vec![0.0; scores.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && scores[idx[j + 1]] == scores[idx[i]] {
            j += 1;
        }
        for k in i..=j {
            ranks[idx[k]] = (i + j) as Real / 2.0 + 1.0;
        }
        i = j + 1;
    }
    let pos = labels.iter().filter(|l| **l).count() as Real;
    let neg = labels.len() as Real - pos;
    let rank_sum: Real = ranks
        .iter()
        .zip(labels)
        .filter(|(_, l)| **l)
        .map(|(r, _)| r)
        .sum();
    (rank_sum - pos * (pos + 1.0) / 2.0) / (pos * neg)
}

/// 5000 (trunk, target) pairs: trunk height 0.25–0.55 m, roll/pitch ±0.4 rad, any yaw; half the
/// targets from the command planner's distribution (position uniform in the 1 m ball around the
/// trunk, orientation uniform on SO(3)), half reachable poses moved by 0–20 cm and 0–0.4 rad (the
/// boundary of the workspace).
#[test]
fn soft_term_separates_fs_with_auc_above_095() {
    let sf = SoftFeasibility::aliengo_z1();
    let fs = ArmFeasibility::aliengo_z1();
    let arm = sf.chain().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let n = 5000;
    let mut trunks = Vec::new();
    let mut targets = Vec::new();
    for k in 0..n {
        let trunk = pfg::math::pose_from_xyz_rpy(
            [
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(0.25..0.55),
            ],
            [
                rng.random_range(-0.4..0.4),
                rng.random_range(-0.4..0.4),
                rng.random_range(-3.1..3.1),
            ],
        );
        let target = if k % 2 == 0 {
            let dir = Vec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let p = dir.normalize() * rng.random::<Real>().cbrt();
            let rot = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                rng.random::<Real>() - 0.5,
                rng.random::<Real>() - 0.5,
                rng.random::<Real>() - 0.5,
                rng.random::<Real>() - 0.5,
            ));
            trunk * Pose::from_parts(nalgebra::Translation3::from(p), rot.to_rotation_matrix())
        } else {
            let q = arm.sample_uniform(&mut rng);
            let s = rng.random_range(0.0..1.0);
            let d = se3::exp(&Twist::new(
                rng.random_range(-0.4..0.4) * s,
                rng.random_range(-0.4..0.4) * s,
                rng.random_range(-0.4..0.4) * s,
                rng.random_range(-0.2..0.2) * s,
                rng.random_range(-0.2..0.2) * s,
                rng.random_range(-0.2..0.2) * s,
            ));
            trunk * sf.mount() * arm.forward(&q).unwrap() * d
        };
        trunks.push(trunk);
        targets.push(target);
    }
    // FS is an existence statement (eq. (1)); a single cold start misses reachable targets, so
    // both FS and F_soft search from the same 8 fixed starts (Z1_HOME and 7 drawn once):
    // FS = 1 if Algorithm 1 succeeds from any start, F_soft = its maximum over the starts.
    let mut starts = vec![robots::Z1_HOME.to_vec()];
    let mut srng = ChaCha8Rng::seed_from_u64(7);
    starts.extend((0..7).map(|_| arm.sample_uniform(&mut srng)));
    let dev = Device::Cpu;
    let trunk_t = poses_to_tensor(&trunks, &dev, DType::F64).unwrap();
    let target_t = poses_to_tensor(&targets, &dev, DType::F64).unwrap();
    let mut labels = vec![false; n];
    let mut scores: Vec<Real> = vec![0.0; n];
    for start in &starts {
        let seed: Vec<Real> = (0..n).flat_map(|_| start.iter().copied()).collect();
        let mut q_fs = seed.clone();
        for (l, r) in labels
            .iter_mut()
            .zip(fs.check_batch(&trunks, &targets, &mut q_fs, &seed).unwrap())
        {
            *l |= r.success;
        }
        let mut q_soft = seed.clone();
        let f: Vec<Real> = sf
            .evaluate(&trunk_t, &target_t, &mut q_soft)
            .unwrap()
            .to_vec1()
            .unwrap();
        for (s, v) in scores.iter_mut().zip(f) {
            *s = (*s).max(v);
        }
    }
    let auc = roc_auc(&scores, &labels);
    let pos = labels.iter().filter(|l| **l).count();
    println!("soft feasibility: ROC AUC {auc:.4} on {n} pairs ({pos} with FS = 1)");
    assert!(pos > 200 && pos < n - 200);
    assert!(auc >= 0.95, "AUC {auc}");
}

#[test]
fn custom_op_and_tensor_op_paths_agree() {
    let sf = SoftFeasibility::aliengo_z1();
    let arm = sf.chain().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let dev = Device::Cpu;
    let b = 64;
    let mut poses = Vec::new();
    let mut q_star = Vec::new();
    for _ in 0..b {
        let q = arm.sample_uniform(&mut rng);
        let off = se3::exp(&Twist::new(
            rng.random_range(-0.5..0.5),
            rng.random_range(-0.5..0.5),
            rng.random_range(-0.5..0.5),
            rng.random_range(-0.2..0.2),
            rng.random_range(-0.2..0.2),
            rng.random_range(-0.2..0.2),
        ));
        poses.push(arm.forward(&q).unwrap() * off);
        q_star.extend(q);
    }
    let xv = Var::from_tensor(&poses_to_tensor(&poses, &dev, DType::F64).unwrap()).unwrap();
    let a = sf.value_at(xv.as_tensor(), &q_star).unwrap();
    let t = sf.value_at_tensor_ops(xv.as_tensor(), &q_star).unwrap();
    let ga: Vec<Real> = common::grad_of(&a, &xv);
    let gt: Vec<Real> = common::grad_of(&t, &xv);
    let (av, tv): (Vec<Real>, Vec<Real>) = (a.to_vec1().unwrap(), t.to_vec1().unwrap());
    for (x, y) in av.iter().zip(&tv) {
        assert!((x - y).abs() < 1e-12, "{x} vs {y}");
    }
    // Matrix gradients differ off the tangent space; compare their action on tangent directions.
    for k in 0..b {
        for d in 0..6 {
            let mut delta = Twist::zeros();
            delta[d] = 1.0;
            let dx =
                (poses[k] * se3::exp(&(delta * 1e-7))).to_homogeneous() - poses[k].to_homogeneous();
            let dir = |g: &[Real]| {
                (0..16)
                    .map(|i| g[16 * k + i] * dx[(i / 4, i % 4)])
                    .sum::<Real>()
                    / 1e-7
            };
            assert!(
                (dir(&ga) - dir(&gt)).abs() < 1e-6 * (1.0 + dir(&gt).abs()),
                "pose {k} dir {d}: {} vs {}",
                dir(&ga),
                dir(&gt)
            );
        }
    }
}

/// A random trunk pose (height 0.25–0.5 m, roll ±0.2, pitch ±0.4, yaw 0.7), a uniform random arm
/// configuration and the world EE pose it reaches from that trunk.
fn random_reach(sf: &SoftFeasibility, rng: &mut ChaCha8Rng) -> (Pose, Vec<Real>, Pose) {
    let arm = sf.chain();
    let trunk = pfg::math::pose_from_xyz_rpy(
        [0.2, -0.1, rng.random_range(0.25..0.5)],
        [
            rng.random_range(-0.2..0.2),
            rng.random_range(-0.4..0.4),
            0.7,
        ],
    );
    let q = arm.sample_uniform(rng);
    let reach = trunk * sf.mount() * arm.forward(&q).unwrap();
    (trunk, q, reach)
}

#[test]
fn lean_direction_matches_finite_differences_and_candle_autograd() {
    // `evaluate_with_lean` (nalgebra, the training path) against central differences of F_soft
    // over body-frame trunk perturbations T → T·exp(±h eᵢ), and against candle's gradient of
    // `evaluate` projected onto the same six directions. The envelope-theorem gradient is exact
    // at a stationary minimiser; the finite differences are checked where q* lies inside the
    // joint limits (at an active bound the box-constrained LM iterate need not be stationary).
    let sf = SoftFeasibility::aliengo_z1();
    let arm = sf.chain().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let dev = Device::Cpu;
    let (mut inside, mut outside, mut fd_checked) = (0, 0, 0);
    for case in 0..24 {
        let (trunk, q, reach) = random_reach(&sf, &mut rng);
        let off = (case % 4) as Real * 0.08;
        let target = Pose::from_parts(
            (reach.translation.vector + Vec3::new(off, 0.4 * off, -0.6 * off)).into(),
            reach.rotation,
        );
        // Warm-started over a few calls, as every control step of training is: q* converges.
        let mut q_star = q.clone();
        for _ in 0..4 {
            sf.evaluate_with_lean(&[trunk], &[target], &mut q_star)
                .unwrap();
        }
        let p = sf
            .evaluate_with_lean(&[trunk], &[target], &mut q_star)
            .unwrap()[0];
        assert!(p.value > 0.0 && p.value <= 1.0);
        if p.rho2 < 1e-6 {
            inside += 1;
        } else {
            outside += 1;
        }
        let interior = arm
            .joints()
            .iter()
            .zip(&q_star)
            .all(|(j, q)| *q > j.limits.lower + 1e-6 && *q < j.limits.upper - 1e-6);
        let h = 1e-6;
        for i in (0..6).filter(|_| interior) {
            let mut d = Twist::zeros();
            d[i] = h;
            let at = |t: Pose| {
                let mut w = q_star.clone();
                sf.evaluate_with_lean(&[t], &[target], &mut w).unwrap()[0].value
            };
            let fd = (at(trunk * se3::exp(&d)) - at(trunk * se3::exp(&-d))) / (2.0 * h);
            let g = p.trunk_gradient[i];
            assert!(
                (g - fd).abs() < 1e-5 + 1e-3 * fd.abs(),
                "case {case} direction {i}: lean {g} vs fd {fd} (F = {})",
                p.value
            );
        }
        fd_checked += interior as usize;
        if !interior {
            continue;
        }
        // candle: d F / d A for the trunk matrix A, projected on A·hat(eᵢ).
        let tv = Var::from_tensor(&poses_to_tensor(&[trunk], &dev, DType::F64).unwrap()).unwrap();
        let gt = poses_to_tensor(&[target], &dev, DType::F64).unwrap();
        let f = sf
            .evaluate(tv.as_tensor(), &gt, &mut q_star.clone())
            .unwrap();
        let grads = f.sum_all().unwrap().backward().unwrap();
        let ga: Vec<Real> = grads
            .get(tv.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let ga = pfg::math::Mat4::from_row_slice(&ga);
        for i in 0..6 {
            let mut e = Twist::zeros();
            e[i] = 1.0;
            let dir = se3::to_matrix(&trunk) * se3::hat(&e);
            let g: Real = ga.component_mul(&dir).sum();
            assert!(
                (g - p.trunk_gradient[i]).abs() < 1e-9 + 1e-6 * g.abs(),
                "case {case} direction {i}: candle {g} vs lean {}",
                p.trunk_gradient[i]
            );
        }
    }
    assert!(
        inside > 0 && outside > 0,
        "{inside} inside, {outside} outside"
    );
    assert!(fd_checked >= 12, "only {fd_checked} interior minimisers");
}

/// The Fig. 3 scene's target: 0.75 m ahead, 5 cm above the ground, flange down.
fn fig3_target() -> Pose {
    Pose::from_parts(
        nalgebra::Translation3::new(0.75, 0.0, 0.05),
        pfg::math::Rot3::from_euler_angles(0.0, std::f64::consts::FRAC_PI_2, 0.0),
    )
}

#[test]
fn trunk_cost_gradient_matches_central_differences() {
    let sf = SoftFeasibility::aliengo_z1();
    let seed = [0.0, 1.6, -1.0, -0.6, 0.0, 0.0];
    let target = fig3_target();
    // Points outside the reachable set at moderate distance (cost ~0.5–1). Far outside it the
    // envelope gradient holds where the inner iterate is stationary and departs where it
    // stalls on a joint bound (see
    // `lean_gradient_matches_finite_differences_at_offsets_up_to_60_cm`).
    for v in [[0.38, 0.0, 0.2], [0.40, 0.05, 0.15], [0.36, -0.05, 0.25]] {
        let mut warm = seed.to_vec();
        // Converge the inner minimiser first, so the envelope gradient is exact.
        pfg::diffsim::trunk_cost(&sf, [0.0, 0.0], 0.1, v, &target, &mut warm).unwrap();
        let (c, g) = pfg::diffsim::trunk_cost(&sf, [0.0, 0.0], 0.1, v, &target, &mut warm).unwrap();
        assert!(c > 0.05 && c < 2.0, "v {v:?}: cost {c}");
        for k in 0..3 {
            let h = 1e-5;
            let (mut vp, mut vm) = (v, v);
            vp[k] += h;
            vm[k] -= h;
            let (cp, _) =
                pfg::diffsim::trunk_cost(&sf, [0.0, 0.0], 0.1, vp, &target, &mut warm.clone())
                    .unwrap();
            let (cm, _) =
                pfg::diffsim::trunk_cost(&sf, [0.0, 0.0], 0.1, vm, &target, &mut warm.clone())
                    .unwrap();
            let fd = (cp - cm) / (2.0 * h);
            assert!(
                (fd - g[k]).abs() <= 1e-4 * (1.0 + fd.abs()),
                "v {v:?} component {k}: autograd {} vs central difference {fd}",
                g[k]
            );
        }
    }
}

#[test]
fn lbfgs_trunk_search_makes_the_fig3_target_feasible() {
    let sf = SoftFeasibility::aliengo_z1();
    let fs = ArmFeasibility::aliengo_z1();
    let seed = [0.0, 1.6, -1.0, -0.6, 0.0, 0.0];
    let start = pfg::math::pose_from_xyz_rpy([0.0, 0.0, 0.42], [0.0, 0.0, 0.0]);
    let target = fig3_target();
    // Infeasible at the nominal stance.
    assert!(!fs.check(&start, &target, &seed, &seed).unwrap().feasible);
    let options = pfg::diffsim::TrunkSearchOptions::default();
    let s = pfg::diffsim::feasible_trunk_pose(&sf, &start, &target, &seed, &options).unwrap();
    let b = s.best;
    assert!(
        fs.check(&s.trunk, &target, &s.q_arm, &s.q_arm)
            .unwrap()
            .feasible
    );
    assert!(b.height > options.height[0] && b.height < options.height[1]);
    assert!(b.pitch > options.pitch[0] && b.pitch < options.pitch[1]);
    assert!(
        b.roll.abs() < 1e-6,
        "the scene is symmetric in roll: {}",
        b.roll
    );
    // The trunk leans forward and/or crouches toward the low target.
    assert!(b.pitch > 0.05 || b.height < 0.40, "{b:?}");
    // The path starts at the start pose and its cost never increases (line search).
    assert!((s.path[0].height - 0.42).abs() < 1e-3 && s.path[0].pitch.abs() < 1e-3);
    assert!(s.path.len() >= 2);
    for w in s.path.windows(2) {
        assert!(w[1].cost <= w[0].cost + 1e-9, "{:?} then {:?}", w[0], w[1]);
    }
    assert!(s.path.last().unwrap().cost < 0.2 * s.path[0].cost);
    // Bad input: a reversed bound and a wrong warm-start length are named errors.
    let bad = pfg::diffsim::TrunkSearchOptions {
        pitch: [0.5, -0.5],
        ..Default::default()
    };
    let e = pfg::diffsim::feasible_trunk_pose(&sf, &start, &target, &seed, &bad)
        .unwrap_err()
        .to_string();
    assert!(e.contains("pitch"), "{e}");
    let e = pfg::diffsim::feasible_trunk_pose(&sf, &start, &target, &seed[..3], &options)
        .unwrap_err()
        .to_string();
    assert!(e.contains("q_warm"), "{e}");
}

/// An argmin observer that keeps the decoded iterates.
struct Collect {
    options: pfg::diffsim::TrunkSearchOptions,
    seen: std::sync::Arc<std::sync::Mutex<Vec<[Real; 3]>>>,
}

impl argmin::core::observers::Observe<pfg::diffsim::TrunkSearchState> for Collect {
    fn observe_init(
        &mut self,
        _: &str,
        s: &pfg::diffsim::TrunkSearchState,
        _: &argmin::core::KV,
    ) -> Result<(), argmin::core::Error> {
        self.observe_iter(s, &argmin::core::KV::new())
    }
    fn observe_iter(
        &mut self,
        s: &pfg::diffsim::TrunkSearchState,
        _: &argmin::core::KV,
    ) -> Result<(), argmin::core::Error> {
        use argmin::core::State;
        if let Some(u) = s.get_param() {
            self.seen.lock().unwrap().push(self.options.decode(u));
        }
        Ok(())
    }
}

#[test]
fn a_user_observer_sees_every_iterate_of_the_path() {
    let sf = SoftFeasibility::aliengo_z1();
    let seed = [0.0, 1.6, -1.0, -0.6, 0.0, 0.0];
    let start = pfg::math::pose_from_xyz_rpy([0.1, -0.2, 0.40], [0.0, 0.05, 0.3]);
    let options = pfg::diffsim::TrunkSearchOptions::default();
    let seen = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let obs = Collect {
        options: options.clone(),
        seen: seen.clone(),
    };
    let s = pfg::diffsim::feasible_trunk_pose_observed(
        &sf,
        &start,
        &fig3_target(),
        &seed,
        &options,
        obs,
    )
    .unwrap();
    let seen = seen.lock().unwrap().clone();
    assert_eq!(seen.len(), s.path.len());
    for (v, p) in seen.iter().zip(&s.path) {
        assert!((v[0] - p.height).abs() < 1e-12 && (v[2] - p.pitch).abs() < 1e-12);
    }
    // The start decodes to the start pose (pulled 0.1 % inside the bounds at most).
    assert!((seen[0][0] - 0.40).abs() < 1e-3 && (seen[0][2] - 0.05).abs() < 2e-3);
    // x, y and yaw are held.
    let t = s.trunk.translation.vector;
    assert!((t.x - 0.1).abs() < 1e-12 && (t.y + 0.2).abs() < 1e-12);
    assert!((s.trunk.rotation.euler_angles().2 - 0.3).abs() < 1e-9);
}

/// The stationarity residual of the inner minimiser's final iterate `q` for the target `x` in the
/// arm base: the largest `|gᵢ|`, `g = (J_l(e)⁻¹ J_b)ᵀ W e` (the descent direction of the
/// minimiser's step), over the joints that are not held on a bound by their own gradient (a
/// joint on its lower bound with `gᵢ ≤ 0`, or on its upper bound with `gᵢ ≥ 0`, is held).
fn stationarity_residual(sf: &SoftFeasibility, x: &Pose, q: &[Real]) -> Real {
    let arm = sf.chain();
    let e = se3::ominus(x, &arm.forward(q).unwrap());
    let jb = arm.body_jacobian(q).unwrap();
    let j = se3::left_jacobian_inverse(&e) * jb;
    let w = sf.options().weights;
    let we = Twist::from_iterator(e.iter().zip(w).map(|(e, w)| e * w));
    arm.joints()
        .iter()
        .zip(q)
        .enumerate()
        .map(|(i, (jt, qi))| {
            let g = j.column(i).dot(&we);
            let held = (*qi <= jt.limits.lower && g <= 0.0) || (*qi >= jt.limits.upper && g >= 0.0);
            if held { 0.0 } else { g.abs() }
        })
        .fold(0.0, Real::max)
}

/// The lean gradient against central differences of `F_soft` over body-frame trunk
/// perturbations, at target offsets from 0 to 0.6 m outside the reachable set (random
/// directions, 40 cases), the inner minimiser warm-started to convergence as in training.
///
/// Where the minimiser's final iterate is a stationary point of the box-constrained problem
/// ([`stationarity_residual`] ≤ 1e-8), the envelope theorem holds and the two agree to
/// `1e-9 + 1e-6·|fd|` at every offset, far field included. Where they disagree, the iterate is a
/// stall, not a minimiser: a joint on a bound whose gradient points inward is freed, the coupled
/// LM step pushes it outward, the clamp puts it back, and the joints off the bound stop with a
/// nonzero gradient. The envelope gradient then misses `∂f/∂q · dq*/dx`. Stalls need joints on
/// their bounds, which is why they appear away from the reachable set; the residual at the
/// iterate tells them apart, and every disagreement beyond `1e-4` relative is one.
#[test]
fn lean_gradient_matches_finite_differences_at_offsets_up_to_60_cm() {
    let sf = SoftFeasibility::aliengo_z1();
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let (mut stationary, mut far_stationary, mut stalls) = (0, 0, 0);
    for case in 0..40 {
        let (trunk, q, reach) = random_reach(&sf, &mut rng);
        let off = 0.6 * (case % 8) as Real / 7.0;
        let dir = Vec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        )
        .normalize();
        let target = Pose::from_parts(
            (reach.translation.vector + off * dir).into(),
            reach.rotation,
        );
        let mut q_star = q.clone();
        for _ in 0..20 {
            sf.evaluate_with_lean(&[trunk], &[target], &mut q_star)
                .unwrap();
        }
        let p = sf
            .evaluate_with_lean(&[trunk], &[target], &mut q_star.clone())
            .unwrap()[0];
        let x = (trunk * sf.mount()).inverse() * target;
        let residual = stationarity_residual(&sf, &x, &q_star);
        let h = 1e-6;
        let mut disagrees = false;
        for i in 0..6 {
            let mut d = Twist::zeros();
            d[i] = h;
            let at = |t: Pose| {
                let mut w = q_star.clone();
                sf.evaluate_with_lean(&[t], &[target], &mut w).unwrap()[0].value
            };
            let fd = (at(trunk * se3::exp(&d)) - at(trunk * se3::exp(&-d))) / (2.0 * h);
            let g = p.trunk_gradient[i];
            if residual <= 1e-8 {
                assert!(
                    (g - fd).abs() <= 1e-9 + 1e-6 * fd.abs(),
                    "case {case} (offset {off:.2} m, ρ² {:.4}) direction {i}: lean {g} vs fd {fd}",
                    p.rho2
                );
            }
            disagrees |= (g - fd).abs() > 1e-9 + 1e-4 * fd.abs();
        }
        if residual <= 1e-8 {
            stationary += 1;
            far_stationary += (off >= 0.4 && p.rho2 > 1e-3) as usize;
        } else if disagrees {
            stalls += 1;
        }
        assert!(
            !disagrees || residual > 1e-8,
            "case {case}: a disagreement beyond 1e-4 relative at a stationary iterate"
        );
    }
    println!("{stationary} of 40 stationary ({far_stationary} far), {stalls} stalls");
    assert!(
        stationary >= 28,
        "only {stationary} of 40 iterates stationary"
    );
    assert!(
        far_stationary >= 5,
        "only {far_stationary} checked far outside the reachable set"
    );
    assert!(stalls <= 8, "{stalls} stalled iterates");
}
