//! Kinematics benchmarks on the built-in Z1 (identical FK to the vendor URDF, see tests).
//!
//! `cargo bench --bench kinematics`. Groups:
//! - `fk`, `fk_body_jacobian`: one call;
//! - `ik_warm`: Algorithm 1 (paper options) from `q + U(-0.05, 0.05)`, per solve;
//! - `ik_cold_home`: Algorithm 1 from `Z1_HOME`, per solve;
//! - `ik_rtb_protocol_*`: the peer protocol (≤ 30 iterations, stop at |e| ≤ 1e-3), per solve;
//! - `ik_batch_2048_warm`: 2048 warm solves through `solve_batch` on the rayon pool.
//!
//! Per-solve groups time a pass over 512 different problems and report it per element.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use pfg::kinematics::{FkTargets, IkOptions, ik, robots};
use pfg::math::{Pose, Real, Twist};
use std::hint::black_box;

fn problems(n: usize, seed: u64) -> (Vec<Pose>, Vec<Real>) {
    let p = FkTargets::sample(&robots::z1_chain(), n, 0.05, seed);
    (p.targets, p.warm)
}

fn kinematics(c: &mut Criterion) {
    let arm = robots::z1_chain();
    let q = [0.3, 1.2, -1.0, 0.2, -0.4, 0.5];
    c.bench_function("fk", |b| {
        b.iter(|| black_box(arm.forward_unchecked(black_box(&q))))
    });
    let mut cols = [Twist::zeros(); 6];
    c.bench_function("fk_body_jacobian", |b| {
        b.iter(|| black_box(arm.forward_body_jacobian_into(black_box(&q), &mut cols)))
    });

    const P: usize = 512;
    let (targets, warm) = problems(P, 1);
    let home = FkTargets::repeated(&robots::Z1_HOME, P);
    let paper = IkOptions::default();
    let rtb = IkOptions {
        max_iterations: 30,
        tolerance: 0.5e-6,
        ..Default::default()
    };
    let mut g = c.benchmark_group("ik");
    g.throughput(Throughput::Elements(P as u64));
    let mut out = [0.0; 6];
    for (name, seeds, opts) in [
        ("ik_warm", &warm, &paper),
        ("ik_cold_home", &home, &paper),
        ("ik_rtb_protocol_warm", &warm, &rtb),
        ("ik_rtb_protocol_cold_home", &home, &rtb),
    ] {
        g.bench_function(name, |b| {
            b.iter(|| {
                for k in 0..P {
                    let s = &seeds[k * 6..k * 6 + 6];
                    black_box(ik::solve_into(&arm, &targets[k], s, s, opts, &mut out).unwrap());
                }
            })
        });
    }
    g.finish();

    let (targets, warm) = problems(2048, 2);
    let mut out = vec![0.0; warm.len()];
    c.bench_function("ik_batch_2048_warm", |b| {
        b.iter(|| {
            black_box(ik::solve_batch(&arm, &targets, &warm, &warm, &paper, &mut out).unwrap())
        })
    });
}

criterion_group! {
    name = benches;
    // Plots off: the crate's plotters build renders text through ab_glyph fonts it registers itself.
    config = Criterion::default().without_plots();
    targets = kinematics
}
criterion_main!(benches);
