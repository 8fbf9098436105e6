//! Algorithm-1 IK on the built-in Z1, or on any URDF chain.
//!
//! ```text
//! cargo run --release --example ik_demo
//! cargo run --release --example ik_demo -- --urdf ../shared/robots/z1/z1.urdf --base link00 --tip link06 --show 5
//! ```
//!
//! Samples `--targets` configurations uniformly within the limits (fixed `--seed`), takes their FK
//! poses as targets, and solves them three ways: warm-started from the true configuration plus
//! U(-0.05, 0.05) rad, cold from the home configuration, and warm as one rayon batch. Prints the
//! first `--show` solves, then success rate, 60th-percentile errors and per-solve timings
//! (median of individually timed calls; each includes ~20 ns of timer overhead).

use clap::Parser;
use pfg::kinematics::{Chain, FkTargets, IkOptions, IkReport, RobotModel, ik, robots};
use pfg::math::Real;
use std::time::Instant;

#[derive(Parser)]
#[command(about = "Solve FK-generated targets with the paper's Algorithm-1 IK")]
struct Args {
    /// URDF file; without it the built-in Unitree Z1 is used.
    #[arg(long)]
    urdf: Option<std::path::PathBuf>,
    /// Base link of the chain (with --urdf).
    #[arg(long, default_value = "link00")]
    base: String,
    /// Tip link of the chain (with --urdf).
    #[arg(long, default_value = "link06")]
    tip: String,
    /// Number of targets.
    #[arg(long, default_value_t = 5000)]
    targets: usize,
    /// How many individual solves to print.
    #[arg(long, default_value_t = 8)]
    show: usize,
    /// Random seed.
    #[arg(long, default_value_t = 42)]
    seed: u64,
    /// Maximum iterations (the paper: 10).
    #[arg(long, default_value_t = 10)]
    max_iterations: usize,
    /// Success threshold on ½ eᵀ W e (the paper: 0.001).
    #[arg(long, default_value_t = 1e-3)]
    tolerance: Real,
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[(((p / 100.0) * v.len() as f64).ceil() as usize)
        .saturating_sub(1)
        .min(v.len() - 1)]
}

fn report(name: &str, reports: &[IkReport], times_ns: &mut [f64]) {
    let ok: Vec<&IkReport> = reports.iter().filter(|r| r.success).collect();
    let mut pe: Vec<f64> = ok.iter().map(|r| r.position_error).collect();
    let mut re: Vec<f64> = ok.iter().map(|r| r.rotation_error).collect();
    let mean_t = times_ns.iter().sum::<f64>() / times_ns.len().max(1) as f64;
    println!(
        "{name:<28} success {:6.2}%  p60 pos {:.2e} m  p60 rot {:.2e} rad  time/solve median {:.2} µs, mean {:.2} µs",
        100.0 * ok.len() as f64 / reports.len() as f64,
        percentile(&mut pe, 60.0),
        percentile(&mut re, 60.0),
        percentile(times_ns, 50.0) / 1e3,
        mean_t / 1e3,
    );
}

fn run(args: Args) -> pfg::Result<()> {
    let (arm, home): (Chain, Vec<Real>) = match &args.urdf {
        Some(path) => {
            let model = RobotModel::from_urdf_file(path)?;
            let c = Chain::from_model(&model, &args.base, &args.tip)?;
            let home = c.neutral();
            (c, home)
        }
        None => (robots::z1_chain(), robots::Z1_HOME.to_vec()),
    };
    let n = arm.dof();
    println!(
        "chain '{}': {} -> {}, {} joints",
        arm.model_name(),
        arm.base_link(),
        arm.tip_link(),
        n
    );
    for j in arm.joints() {
        println!(
            "  {:<16} {:?} [{:+.4}, {:+.4}] effort {} velocity {}",
            j.name, j.kind, j.limits.lower, j.limits.upper, j.effort, j.velocity
        );
    }
    let opts = IkOptions {
        max_iterations: args.max_iterations,
        tolerance: args.tolerance,
        ..Default::default()
    };
    let FkTargets { targets, warm, .. } = FkTargets::sample(&arm, args.targets, 0.05, args.seed);
    let cold = FkTargets::repeated(&home, args.targets);

    for (name, seeds) in [
        ("warm (q + U(±0.05) rad)", &warm),
        ("cold (from home)", &cold),
    ] {
        let mut out = vec![0.0; n];
        let mut reports = Vec::with_capacity(args.targets);
        let mut times = Vec::with_capacity(args.targets);
        for (k, t) in targets.iter().enumerate() {
            let s = &seeds[k * n..(k + 1) * n];
            let t0 = Instant::now();
            let r = ik::solve_into(&arm, t, s, s, &opts, &mut out)?;
            times.push(t0.elapsed().as_nanos() as f64);
            if k < args.show {
                println!(
                    "  [{name}] #{k}: success {} after {} steps, pos err {:.2e} m, rot err {:.2e} rad, q = {:.3?}",
                    r.success, r.iterations, r.position_error, r.rotation_error, out
                );
            }
            reports.push(r);
        }
        report(name, &reports, &mut times);
    }

    let mut out = vec![0.0; warm.len()];
    let mut batch_times = Vec::new();
    for _ in 0..20 {
        let t0 = Instant::now();
        ik::solve_batch(&arm, &targets, &warm, &warm, &opts, &mut out)?;
        batch_times.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    println!(
        "batch of {} warm solves on {} rayon threads: median {:.3} ms over 20 runs",
        args.targets,
        rayon::current_num_threads(),
        percentile(&mut batch_times, 50.0)
    );
    Ok(())
}

fn main() {
    if let Err(e) = run(Args::parse()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
