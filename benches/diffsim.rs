//! Differentiable-kinematics benchmarks: 2048 configurations of the built-in Z1 (same FK as the
//! vendor URDF), forward + backward of a pose loss `Σ G ∘ T(q)`.
//!
//! `cargo bench --bench diffsim`. Groups: `tensor_fk_fwd_bwd_{f32,f64}` (candle ops and
//! autograd), `custom_op_fk_fwd_bwd_{f32,f64}` (nalgebra kernels behind a `CustomOp1`),
//! `soft_feasibility_2048` (value and gradient w.r.t. trunk pose and target).

use candle_core::{DType, Device, Tensor, Var};
use criterion::{Criterion, criterion_group, criterion_main};
use pfg::diffsim::{FkOp, TensorChain};
use pfg::kinematics::robots;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

const B: usize = 2048;

fn inputs(dtype: DType) -> (Var, Tensor) {
    let arm = robots::z1_chain();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let q: Vec<f64> = (0..B).flat_map(|_| arm.sample_uniform(&mut rng)).collect();
    let g: Vec<f64> = (0..B * 16).map(|_| rng.random_range(-1.0..1.0)).collect();
    let q = Tensor::from_vec(q, (B, 6), &Device::Cpu)
        .unwrap()
        .to_dtype(dtype)
        .unwrap();
    let g = Tensor::from_vec(g, (B, 4, 4), &Device::Cpu)
        .unwrap()
        .to_dtype(dtype)
        .unwrap();
    (Var::from_tensor(&q).unwrap(), g)
}

fn fk(c: &mut Criterion) {
    let arm = robots::z1_chain();
    for dtype in [DType::F32, DType::F64] {
        let (q, g) = inputs(dtype);
        let tc = TensorChain::new(&arm, &Device::Cpu, dtype).unwrap();
        c.bench_function(
            &format!("tensor_fk_fwd_bwd_{dtype:?}").to_lowercase(),
            |b| {
                b.iter(|| {
                    let loss = (tc.forward(q.as_tensor()).unwrap() * &g)
                        .unwrap()
                        .sum_all()
                        .unwrap();
                    black_box(loss.backward().unwrap());
                })
            },
        );
        let op = FkOp::new(arm.clone());
        c.bench_function(
            &format!("custom_op_fk_fwd_bwd_{dtype:?}").to_lowercase(),
            |b| {
                b.iter(|| {
                    let loss = (op.forward(q.as_tensor()).unwrap() * &g)
                        .unwrap()
                        .sum_all()
                        .unwrap();
                    black_box(loss.backward().unwrap());
                })
            },
        );
    }
}

/// F_soft of 2048 (trunk, target) pairs, value and gradient w.r.t. the trunk pose parameters and
/// the targets, warm-started from the previous call's solutions (the per-step reward use).
fn soft(c: &mut Criterion) {
    use pfg::diffsim::{SoftFeasibility, lie, poses_to_tensor};
    let sf = SoftFeasibility::aliengo_z1();
    let arm = sf.chain().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut xyz = Vec::new();
    let mut rpy = Vec::new();
    let mut targets = Vec::new();
    let mut warm = Vec::new();
    for _ in 0..B {
        let (p, r) = (
            [0.0, 0.0, rng.random_range(0.3..0.45)],
            [0.0, rng.random_range(-0.3..0.3), 0.0],
        );
        let q = arm.sample_uniform(&mut rng);
        let trunk = pfg::math::pose_from_xyz_rpy(p, r);
        targets.push(
            trunk
                * sf.mount()
                * arm.forward(&q).unwrap()
                * pfg::math::Pose::translation(0.02, 0.0, 0.0),
        );
        xyz.extend(p);
        rpy.extend(r);
        warm.extend(q);
    }
    let dev = Device::Cpu;
    let xyz = Var::from_tensor(&Tensor::from_vec(xyz, (B, 3), &dev).unwrap()).unwrap();
    let rpy = Var::from_tensor(&Tensor::from_vec(rpy, (B, 3), &dev).unwrap()).unwrap();
    let target_t = Var::from_tensor(&poses_to_tensor(&targets, &dev, DType::F64).unwrap()).unwrap();
    c.bench_function("soft_feasibility_2048", |b| {
        b.iter(|| {
            let trunk = lie::pose_from_xyz_rpy(xyz.as_tensor(), rpy.as_tensor()).unwrap();
            let f = sf
                .evaluate(&trunk, target_t.as_tensor(), &mut warm)
                .unwrap();
            black_box(f.sum_all().unwrap().backward().unwrap());
        })
    });
}

criterion_group! {
    name = benches;
    // Plots off: the crate's plotters build renders text through ab_glyph fonts it registers itself.
    config = Criterion::default().without_plots();
    targets = fk, soft
}
criterion_main!(benches);
