//! One control step of the loco-manipulation task (`LocoManip::step`: simulator, planner, FS,
//! rewards, observations) at 128 envs, the paper's configuration against the same with every
//! soft-feasibility option on (`F_soft` reward, the `soft_lean` items, IK-prior arm actions):
//! the cost of putting the soft term on the training path.
//!
//! `cargo bench --bench task`; `RAYON_NUM_THREADS` sets the thread count.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use pfg::rl::VecEnv;
use pfg::task::{ArmAction, LocoManip, LocoManipConfig, SoftReward};
use std::time::Duration;

fn bench(c: &mut Criterion) {
    let n = 128;
    let mut soft = LocoManipConfig::default();
    soft.soft_feasibility.reward = SoftReward::Plain;
    soft.soft_feasibility.critic_lean = true;
    soft.soft_feasibility.actor_lean = true;
    soft.arm_action = ArmAction::IkResidual;
    let mut group = c.benchmark_group("task_step");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(5))
        .throughput(Throughput::Elements(n as u64));
    for (name, cfg) in [("paper", LocoManipConfig::default()), ("soft_all", soft)] {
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
