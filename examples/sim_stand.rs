//! The rapier simulator on the built-in Aliengo + Z1: stand, then move the arm.
//!
//! ```text
//! cargo run --release --example sim_stand [-- --stand 3 --arm 5 --out runs/sim_stand.png]
//! ```
//!
//! Holds the nominal stance for `--stand` seconds, then drives the six arm joints through
//! sinusoids around the Z1 home pose for `--arm` seconds (0.4–0.8 rad amplitude, 0.3–0.7 Hz). Prints
//! trunk height, the foot normal forces against m·g, the EE position (kinematics vs rapier's
//! link) and the simulation speed; writes a PNG of trunk height and foot forces over time.

mod common;

use pfg::math::Real;
use pfg::sim::{
    BatchSim, BatchSimOptions, PerturbationOptions, RandomizationOptions, ResetNoise, SimRobot,
};

/// Command-line options (`--help` lists them).
#[derive(clap::Parser)]
struct Args {
    /// Seconds standing.
    #[arg(long, default_value_t = 3.0)]
    stand: Real,
    /// Seconds of arm motion.
    #[arg(long, default_value_t = 5.0)]
    arm: Real,
    /// The figure.
    #[arg(long, default_value = "runs/sim_stand.png")]
    out: std::path::PathBuf,
}

fn run() -> pfg::Result<()> {
    let args = <Args as clap::Parser>::parse();
    let stand: Real = args.stand;
    let arm_s: Real = args.arm;
    let out: std::path::PathBuf = args.out.clone();
    let options = BatchSimOptions {
        num_envs: 1,
        randomization: RandomizationOptions::disabled(),
        perturbation: PerturbationOptions::disabled(),
        reset_noise: ResetNoise::none(),
        ..Default::default()
    };
    let mut sim = BatchSim::new(SimRobot::aliengo_z1(), options)?;
    let robot = sim.robot().clone();
    let cdt = sim.options().sim.control_dt();
    let mg = robot.total_mass * sim.options().sim.gravity;
    let q0 = sim.nominal_state().q.clone();
    let arm = robot.arm_joint_indices();
    println!(
        "{}: {} bodies, {} actuated joints, {:.3} kg (m·g = {:.1} N); dt {} s × {} substeps",
        robot.name,
        robot.bodies.len(),
        robot.dof(),
        robot.total_mass,
        mg,
        sim.options().sim.dt,
        sim.options().sim.decimation
    );
    let steps = ((stand + arm_s) / cdt).round() as usize;
    let mut height = Vec::with_capacity(steps);
    let mut forces: Vec<Vec<(f64, f64)>> = vec![Vec::new(); robot.feet.len()];
    let mut total = Vec::with_capacity(steps);
    let started = std::time::Instant::now();
    let mut worst_ee: Real = 0.0;
    println!("   t [s]  phase  trunk z [m]  Σ F_foot [N]  (FR FL RR RL)           EE x y z [m]");
    for k in 0..steps {
        let t = (k + 1) as Real * cdt;
        let mut q = q0.clone();
        if t > stand {
            let s = t - stand;
            for (i, &j) in arm.iter().enumerate() {
                let amp = 0.4 + 0.08 * i as Real;
                let f = 0.3 + 0.08 * i as Real;
                q[j] += amp * (std::f64::consts::TAU * f * s).sin();
            }
        }
        let report = sim.step(&q)?;
        for (i, d) in &report.diverged {
            eprintln!("env {i} diverged and was reset: {d}");
        }
        let r = sim.readout(0);
        let z = r.trunk_pose.translation.z;
        height.push((t, z));
        let f: Vec<Real> = r.feet.iter().map(|f| f.normal_force).collect();
        for (series, fi) in forces.iter_mut().zip(&f) {
            series.push((t, *fi));
        }
        total.push((t, f.iter().sum::<Real>()));
        let rapier = sim.world(0).ee_pose_rapier();
        worst_ee = worst_ee.max((rapier.translation.vector - r.ee_pose.translation.vector).norm());
        if (k + 1) % 25 == 0 {
            let p = r.ee_pose.translation.vector;
            println!(
                "{t:8.2}  {:5}  {z:11.4}  {:12.1}  ({:5.1} {:5.1} {:5.1} {:5.1})  {:6.3} {:6.3} {:6.3}",
                if t > stand { "arm" } else { "stand" },
                f.iter().sum::<Real>(),
                f[0],
                f[1],
                f[2],
                f[3],
                p.x,
                p.y,
                p.z
            );
        }
    }
    let wall = started.elapsed().as_secs_f64();
    println!(
        "simulated {:.1} s in {:.2} s wall: {:.0} control steps/s, {:.0} substeps/s (one world, one thread)",
        steps as Real * cdt,
        wall,
        steps as Real / wall,
        (steps * sim.options().sim.decimation) as Real / wall
    );
    println!("largest |EE position (kinematics) − EE position (rapier link)| = {worst_ee:.2e} m");
    common::ensure_parent(&out)?;
    let h_path = out.with_file_name(format!(
        "{}_height.png",
        out.file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("sim_stand")
    ));
    pfg::plot::line_plot(
        &h_path,
        "Trunk height (stand, then arm motion)",
        "time [s]",
        "trunk z [m]",
        &[("trunk z", height)],
        None,
    )?;
    let names = ["FR", "FL", "RR", "RL"];
    let mut series: Vec<(&str, Vec<(f64, f64)>)> = forces
        .into_iter()
        .enumerate()
        .map(|(i, s)| (names.get(i).copied().unwrap_or("foot"), s))
        .collect();
    series.push(("sum", total));
    pfg::plot::line_plot(
        &out,
        "Foot normal forces (dashed: m·g)",
        "time [s]",
        "force [N]",
        &series,
        Some(mg),
    )?;
    println!("wrote {} and {}", out.display(), h_path.display());
    Ok(())
}

fn main() {
    common::main_with(run);
}
