//! One control step of the loco-manipulation task (`LocoManip::step`: simulator, planner, FS,
//! rewards, observations) at 128 envs: the paper's configuration; the same with the `F_soft`
//! reward and both `soft_lean` items (`soft_terms`: the same actions give the same motion, so
//! the difference is the soft term's own cost); and with the IK-prior arm actions as well
//! (`soft_all`: the arm then moves differently, so the simulator's share changes too).
//!
//! `cargo bench --bench task`; `RAYON_NUM_THREADS` sets the thread count.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use pfg::rl::VecEnv;
use pfg::task::{ArmAction, LocoManip, LocoManipConfig, SoftReward};
use std::time::Duration;

fn bench(c: &mut Criterion) {
    let n = 128;
    let mut terms = LocoManipConfig::default();
    terms.soft_feasibility.reward = SoftReward::Plain;
    terms.soft_feasibility.critic_lean = true;
    terms.soft_feasibility.actor_lean = true;
    let mut soft = terms.clone();
    soft.arm_action = ArmAction::IkResidual;
    let mut group = c.benchmark_group("task_step");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(5))
        .throughput(Throughput::Elements(n as u64));
    for (name, cfg) in [
        ("paper", LocoManipConfig::default()),
        ("soft_terms", terms),
        ("soft_all", soft),
    ] {
        let mut env = match LocoManip::new(cfg, n) {
            Ok(e) => e,
            Err(e) => panic!("building the task failed: {e}"),
        };
        if let Err(e) = env.reset(1) {
            panic!("reset failed: {e}");
        }
        let mut k = 0usize;
        group.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
            b.iter(|| {
                k += 1;
                let a: Vec<f32> = (0..n * 18)
                    .map(|i| ((((k * 31 + i * 7) % 13) as f32) - 6.0) * 0.05)
                    .collect();
                env.step(&a).map(|s| s.rewards.len()).unwrap_or(0)
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().without_plots();
    targets = bench
}
criterion_main!(benches);
