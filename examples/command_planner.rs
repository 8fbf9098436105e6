//! The command planner (the paper's Fig. 4): four EE reference trajectories in the {Proj} frame.
//!
//! ```text
//! cargo run --release --example command_planner [-- --seed 4 --out runs/command_planner.png]
//! ```
//!
//! Starts at the Aliengo + Z1 home EE pose in {Proj}, samples four targets (position uniform in
//! the 1.0 m ball around the body origin, orientation uniform on SO(3)) and interpolates each with
//! the cubic time scaling on SE(3). Prints each trajectory's start, end, peak linear speed and the
//! end velocities (zero by construction), and writes the paths projected on the x–z plane.

mod common;

use pfg::kinematics::{ArmFeasibility, robots};
use pfg::task::planner::{EeTrajectory, PlannerOptions, sample_end_pose};
use rand::SeedableRng;

/// Command-line options (`--help` lists them).
#[derive(clap::Parser)]
struct Args {
    /// The sampling seed.
    #[arg(long, default_value_t = 4)]
    seed: u64,
    /// The figure.
    #[arg(long, default_value = "runs/command_planner.png")]
    out: std::path::PathBuf,
}

fn run() -> pfg::Result<()> {
    let args = <Args as clap::Parser>::parse();
    let seed: u64 = args.seed;
    let out: std::path::PathBuf = args.out.clone();
    let fs = ArmFeasibility::aliengo_z1();
    // The nominal trunk 0.40 m above the ground: body origin at (0, 0, 0.40) in {Proj}.
    let body = pfg::math::Vec3::new(0.0, 0.0, 0.40);
    let trunk = pfg::math::Pose::translation(body.x, body.y, body.z);
    let init = trunk * fs.mount() * fs.chain().forward(&robots::Z1_HOME)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let options = PlannerOptions::default();
    let duration = 3.0;
    let mut series = Vec::new();
    println!(
        "T_init position in {{Proj}}: {:.3?}",
        init.translation.vector.as_slice()
    );
    for k in 0..4 {
        let end = sample_end_pose(&mut rng, &body, &options);
        let tr = EeTrajectory::new(init, end, duration);
        let mut path = Vec::new();
        let mut peak: f64 = 0.0;
        for i in 0..=150 {
            let t = duration * i as f64 / 150.0;
            let p = tr.pose(t).translation.vector;
            path.push((p.x, p.z));
            peak = peak.max(tr.proj_twist(t).fixed_rows::<3>(3).norm());
        }
        let e = tr.pose(duration).translation.vector;
        println!(
            "trajectory {k}: end ({:.3}, {:.3}, {:.3}) m (target {:.3?}), rotation angle {:.2} rad, peak speed {:.3} m/s, |twist| at t=0 and t_total: {:.1e}, {:.1e}",
            e.x,
            e.y,
            e.z,
            end.translation.vector.as_slice(),
            pfg::kinematics::so3::log(&(init.rotation.inverse() * end.rotation)).norm(),
            peak,
            tr.body_twist(0.0).norm(),
            tr.body_twist(duration).norm()
        );
        series.push((format!("trajectory {k}"), path));
    }
    common::ensure_parent(&out)?;
    let refs: Vec<(&str, Vec<(f64, f64)>)> = series
        .iter()
        .map(|(n, p)| (n.as_str(), p.clone()))
        .collect();
    pfg::plot::line_plot(
        &out,
        "EE reference trajectories in {Proj} (x-z projection), cubic SE(3) interpolation",
        "x [m]",
        "z [m]",
        &refs,
        None,
    )?;
    println!("wrote {}", out.display());
    Ok(())
}

fn main() {
    common::main_with(run);
}
