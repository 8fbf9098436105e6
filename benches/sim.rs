//! Control steps per second of the batched rapier simulator (built-in Aliengo + Z1, the default
//! settings: two 10 ms steps per 50 Hz control step with the implicit PD; domain randomization
//! and perturbations on, every joint driven by a slow sinusoid around the stance). One
//! criterion iteration = one batched control step of N worlds; the throughput column is
//! control steps/s (N per iteration). `sim_control_step_reference` runs the same workload at
//! the earlier settings (`SimOptions::reference()`: explicit PD, 5 ms × 4) for the ratio, and
//! `sim_control_step_legs` with each leg in its own multibody (`Articulation::Legs`).
//! The MuJoCo peer of this workload is `benches/peers/mujoco_sim.py`.
//!
//! `cargo bench --bench sim`; `RAYON_NUM_THREADS` sets the thread count (2 on the CI machine).

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use pfg::sim::checks::sinusoid_targets;
use pfg::sim::{Articulation, BatchSim, BatchSimOptions, SimOptions, SimRobot};
use std::time::Duration;

fn bench_batch(c: &mut Criterion, name: &str, sim_options: SimOptions, sizes: &[usize]) {
    let mut group = c.benchmark_group(name);
    group
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    for &n in sizes {
        let options = BatchSimOptions {
            num_envs: n,
            seed: 1,
            sim: sim_options.clone(),
            ..Default::default()
        };
        let mut sim = match BatchSim::new(SimRobot::aliengo_z1(), options) {
            Ok(s) => s,
            Err(e) => panic!("building the batch failed: {e}"),
        };
        group.throughput(Throughput::Elements(n as u64));
        let mut k = 0;
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                let t = sinusoid_targets(&sim, k);
                k += 1;
                sim.step(&t).map(|r| r.diverged.len()).unwrap_or(usize::MAX)
            })
        });
    }
    group.finish();
}

fn sim_benches(c: &mut Criterion) {
    bench_batch(
        c,
        "sim_control_step",
        SimOptions::default(),
        &[1, 64, 256, 1024],
    );
    // Each leg its own multibody (`Articulation::Legs`), the rest as the defaults.
    bench_batch(
        c,
        "sim_control_step_legs",
        SimOptions {
            articulation: Articulation::Legs,
            ..SimOptions::default()
        },
        &[1, 256],
    );
    // The settings before the implicit drive, for the speed-up measured in the same run.
    bench_batch(
        c,
        "sim_control_step_reference",
        SimOptions::reference(),
        &[1, 256],
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default().without_plots();
    targets = sim_benches
}
criterion_main!(benches);
