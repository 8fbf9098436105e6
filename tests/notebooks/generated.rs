// @generated from notebooks/*.ipynb by tests/notebooks/convert.rs: do not edit.
// Regenerate after changing a notebook:
//     PFG_BLESS_NOTEBOOKS=1 cargo test --release --test notebook_codegen

#[rustfmt::skip]
#[allow(unused, clippy::all)]
pub mod nb_01_kinematics_ik {
pub fn run() -> Result<(), Box<dyn std::error::Error>> {
// cell 1

// cell 2
use pfg::kinematics::{ik, robots, Chain, FkTargets, IkOptions, IkReport};
let arm: Chain = robots::z1_chain();
let q: [f64; 6] = [0.2, 1.0, -0.9, 0.3, -0.2, 0.4];
let t: pfg::math::Pose = arm.forward(&q).unwrap();
println!("EE position {:.4?} m", t.translation.vector.as_slice());
let j: pfg::math::Jacobian = arm.space_jacobian(&q).unwrap();
println!("space Jacobian (rows ω, v):{:.3}", j);
// cell 3
fn rate(r: &[IkReport]) -> f64 {
    r.iter().filter(|x| x.success).count() as f64 / r.len() as f64
}
let set: FkTargets = FkTargets::sample(&arm, 2000, 0.05, 7);
let opts: IkOptions = IkOptions::default();
let mut q_out: Vec<f64> = vec![0.0; set.warm.len()];
let warm: Vec<IkReport> = ik::solve_batch(&arm, &set.targets, &set.warm, &set.warm, &opts, &mut q_out).unwrap();
let home: Vec<f64> = FkTargets::repeated(&robots::Z1_HOME, set.len());
let cold: Vec<IkReport> = ik::solve_batch(&arm, &set.targets, &home, &home, &opts, &mut q_out).unwrap();
println!("success: warm {:.1} %, cold {:.1} %", 100.0 * rate(&warm), 100.0 * rate(&cold));
// cell 4
{
    let pts: Vec<(f64, f64, f64)> = set.targets.iter().zip(&warm)
        .map(|(t, r)| (t.translation.x, t.translation.z, r.iterations as f64)).collect();
    let path = std::path::PathBuf::from("z1_workspace.png");
    pfg::plot::scatter_map(&path, "Z1 workspace: warm IK iterations (blue 1 -> red 10)", "x [m]", "z [m]", &pts, 10.0).unwrap();
    pfg::plot::show_png(&path).unwrap();
}
Ok(())
}
}

#[test]
fn nb_01_kinematics_ik_runs() {
    super::run_notebook("01_kinematics_ik", nb_01_kinematics_ik::run);
}

#[rustfmt::skip]
#[allow(unused, clippy::all)]
pub mod nb_02_soft_feasibility {
pub fn run() -> Result<(), Box<dyn std::error::Error>> {
// cell 1

// cell 2
use candle_core::{DType, Device, Tensor, Var};
use pfg::diffsim::{lie, poses_to_tensor, SoftFeasibility};
use pfg::kinematics::ArmFeasibility;
use pfg::math::{Pose, Rot3};
let target: Pose = Pose::from_parts(nalgebra::Translation3::new(0.75, 0.0, 0.05), Rot3::from_euler_angles(0.0, std::f64::consts::FRAC_PI_2, 0.0));
let sf: SoftFeasibility = SoftFeasibility::aliengo_z1();
let fs: ArmFeasibility = ArmFeasibility::aliengo_z1();
let seed: [f64; 6] = [0.0, 1.6, -1.0, -0.6, 0.0, 0.0];
// cell 3
// F_soft and d log F_soft / d(h, pitch) for a batch of trunk heights and pitches.
fn f_and_grad(sf: &SoftFeasibility, target: &Pose, hp: &[(f64, f64)], warm: &mut [f64]) -> (Vec<f64>, Vec<(f64, f64)>) {
    let dev = Device::Cpu;
    let b = hp.len();
    let h = Var::from_tensor(&Tensor::from_vec(hp.iter().map(|x| x.0).collect::<Vec<_>>(), (b, 1), &dev).unwrap()).unwrap();
    let p = Var::from_tensor(&Tensor::from_vec(hp.iter().map(|x| x.1).collect::<Vec<_>>(), (b, 1), &dev).unwrap()).unwrap();
    let z = Tensor::zeros((b, 1), DType::F64, &dev).unwrap();
    let trunk = lie::pose_from_xyz_rpy(&Tensor::cat(&[&z, &z, h.as_tensor()], 1).unwrap(), &Tensor::cat(&[&z, p.as_tensor(), &z], 1).unwrap()).unwrap();
    let tgt = poses_to_tensor(&vec![*target; b], &dev, DType::F64).unwrap();
    let f = sf.evaluate(&trunk, &tgt, warm).unwrap();
    let g = f.log().unwrap().sum_all().unwrap().backward().unwrap();
    let gh: Vec<f64> = g.get(h.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
    let gp: Vec<f64> = g.get(p.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
    (f.to_vec1().unwrap(), gh.into_iter().zip(gp).collect())
}
// cell 4
{
    let grid: Vec<(f64, f64)> = (0..30).flat_map(|i| (0..30).map(move |j| (0.20 + 0.30 * (i as f64 + 0.5) / 30.0, -0.2 + 1.0 * (j as f64 + 0.5) / 30.0))).collect();
    let mut warm: Vec<f64> = grid.iter().flat_map(|_| seed).collect();
    let fmap: Vec<f64> = f_and_grad(&sf, &target, &grid, &mut warm).0;
    let pts: Vec<(f64, f64, f64)> = grid.iter().zip(&fmap).map(|((h, p), f)| (*p, *h, 1.0 - f)).collect();
    let path = std::path::PathBuf::from("f_soft_map.png");
    pfg::plot::scatter_map(&path, "1 - F_soft over trunk pitch (x) and height (y): blue = feasible", "pitch [rad]", "height [m]", &pts, 1.0).unwrap();
    pfg::plot::show_png(&path).unwrap();
}
// cell 5
// Gradient ascent on log F_soft from the nominal stance until FS = 1.
{
let (mut h, mut p) = (0.42, 0.0);
let mut w = seed.to_vec();
for step in 0..200 {
    let (f, g) = f_and_grad(&sf, &target, &[(h, p)], &mut w);
    let trunk = pfg::math::pose_from_xyz_rpy([0.0, 0.0, h], [0.0, p, 0.0]);
    if fs.check(&trunk, &target, &w, &w).unwrap().feasible {
        println!("FS = 1 after {step} steps: height {h:.3} m, pitch {p:.3} rad, F_soft {:.3}", f[0]);
        break;
    }
    let (gh, gp) = g[0];
    let n = (gh * gh / 1e-4 + gp * gp / 4e-4).sqrt().max(1e-12);
    h = (h + 0.01 * (gh / 1e-2) / n).clamp(0.2, 0.5);
    p = (p + 0.02 * (gp / 2e-2) / n).clamp(-0.2, 0.8);
}
}
Ok(())
}
}

#[test]
fn nb_02_soft_feasibility_runs() {
    super::run_notebook("02_soft_feasibility", nb_02_soft_feasibility::run);
}

#[rustfmt::skip]
#[allow(unused, clippy::all)]
pub mod nb_03_command_planner {
pub fn run() -> Result<(), Box<dyn std::error::Error>> {
// cell 1

// cell 2
use pfg::kinematics::{robots, ArmFeasibility};
use pfg::task::planner::{cubic_scaling, sample_end_pose, EeTrajectory, PlannerOptions};
use rand::SeedableRng;
let fs: ArmFeasibility = ArmFeasibility::aliengo_z1();
let body: pfg::math::Vec3 = pfg::math::Vec3::new(0.0, 0.0, 0.40);
let init: pfg::math::Pose = pfg::math::Pose::translation(0.0, 0.0, 0.40) * fs.mount() * fs.chain().forward(&robots::Z1_HOME).unwrap();
let trajectories: Vec<EeTrajectory> = {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    (0..4).map(|_| EeTrajectory::new(init, sample_end_pose(&mut rng, &body, &PlannerOptions::default()), 3.0)).collect()
};
println!("s(t) at 0, 1, 1.5, 2, 3 s: {:?}", [0.0, 1.0, 1.5, 2.0, 3.0].map(|t| cubic_scaling(t, 3.0).0));
// cell 3
{
    let series: Vec<(String, Vec<(f64, f64)>)> = trajectories.iter().enumerate().map(|(k, tr)| {
        (format!("trajectory {k}"), (0..=100).map(|i| { let p = tr.pose(0.03 * i as f64).translation.vector; (p.x, p.z) }).collect())
    }).collect();
    let refs: Vec<(&str, Vec<(f64, f64)>)> = series.iter().map(|(n, s)| (n.as_str(), s.clone())).collect();
    let path = std::path::PathBuf::from("planner_paths.png");
    pfg::plot::line_plot(&path, "EE reference paths in {Proj} (x-z)", "x [m]", "z [m]", &refs, None).unwrap();
    pfg::plot::show_png(&path).unwrap();
}
// cell 4
// Speed profiles: zero at both ends, peak in the middle.
{
    let speeds: Vec<(String, Vec<(f64, f64)>)> = trajectories.iter().enumerate().map(|(k, tr)| {
        (format!("trajectory {k}"), (0..=100).map(|i| { let t = 0.03 * i as f64; (t, tr.proj_twist(t).fixed_rows::<3>(3).norm()) }).collect())
    }).collect();
    let refs: Vec<(&str, Vec<(f64, f64)>)> = speeds.iter().map(|(n, s)| (n.as_str(), s.clone())).collect();
    let path = std::path::PathBuf::from("planner_speeds.png");
    pfg::plot::line_plot(&path, "planned EE linear speed", "t [s]", "speed [m/s]", &refs, None).unwrap();
    pfg::plot::show_png(&path).unwrap();
}
Ok(())
}
}

#[test]
fn nb_03_command_planner_runs() {
    super::run_notebook("03_command_planner", nb_03_command_planner::run);
}

#[rustfmt::skip]
#[allow(unused, clippy::all)]
pub mod nb_04_custom_reward {
pub fn run() -> Result<(), Box<dyn std::error::Error>> {
// cell 1

// cell 2
use pfg::rl::{PolicyConfig, PpoConfig, Runner, RunnerConfig, VecEnv};
use pfg::task::{LocoManip, LocoManipConfig, Stream};
fn run(name: &str, extra: bool) -> Vec<pfg::rl::IterationRecord> {
    let mut env = LocoManip::new(LocoManipConfig::default(), 16).unwrap();
    if extra {
        // Reward a trunk height near 0.36 m: exp(-|z - 0.36| / 0.05), weight 0.2, on the legs stream.
        env.add_reward_term("trunk_height", 0.2, Stream::Legs, |c| (-(c.readout.trunk_pose.translation.z - 0.36).abs() / 0.05).exp()).unwrap();
    }
    let ppo = PpoConfig { steps_per_env: 24, epochs: 2, minibatches: 2, ..PpoConfig::default() };
    let policy = PolicyConfig { actor_hidden: vec![64, 64], critic_hidden: vec![64, 64], ..PolicyConfig::default() };
    let cfg = RunnerConfig { dir: std::env::temp_dir().join(format!("pfg-nb-{name}")), checkpoint_every: 0, seed: 1, progress: false };
    let mut runner = Runner::new(env, ppo, policy, cfg).unwrap();
    runner.train(8).unwrap();
    runner.history().to_vec()
}
let base: Vec<pfg::rl::IterationRecord> = run("default", false);
let shaped: Vec<pfg::rl::IterationRecord> = run("trunk_height", true);
// cell 3
{
    let last = |h: &[pfg::rl::IterationRecord], key: &str| h.iter().rev().find_map(|r| r.episode_terms.iter().find(|(n, _)| n == key).map(|(_, v)| *v));
    for key in ["linear_velocity", "pose_tracking", "trunk_height", "ik_solution_rate"] {
        println!("{key:>20}: default {:?}  with trunk_height {:?}", last(&base, key), last(&shaped, key));
    }
    let curve = |h: &[pfg::rl::IterationRecord]| h.iter().filter_map(|r| r.mean_return[0].map(|v| (r.env_steps as f64, v))).collect::<Vec<_>>();
    let path = std::path::PathBuf::from("custom_reward.png");
    pfg::plot::line_plot(&path, "mean episode return", "env steps", "return", &[("default", curve(&base)), ("+ trunk_height", curve(&shaped))], None).unwrap();
    pfg::plot::show_png(&path).unwrap();
}
Ok(())
}
}

#[test]
fn nb_04_custom_reward_runs() {
    super::run_notebook("04_custom_reward", nb_04_custom_reward::run);
}

#[rustfmt::skip]
#[allow(unused, clippy::all)]
pub mod nb_05_training_logs {
pub fn run() -> Result<(), Box<dyn std::error::Error>> {
// cell 1

// cell 2
use pfg::rl::{PolicyConfig, PpoConfig, Runner, RunnerConfig, VecEnv};
use pfg::task::{LocoManip, LocoManipConfig};
let dir: std::path::PathBuf = std::env::temp_dir().join("pfg-nb-logs");
{
    let _ = std::fs::remove_dir_all(&dir);
    let env = LocoManip::new(LocoManipConfig::default(), 16).unwrap();
    let ppo = PpoConfig { steps_per_env: 24, epochs: 2, minibatches: 2, ..PpoConfig::default() };
    let policy = PolicyConfig { actor_hidden: vec![64, 64], critic_hidden: vec![64, 64], ..PolicyConfig::default() };
    let mut runner = Runner::new(env, ppo, policy, RunnerConfig { dir: dir.clone(), checkpoint_every: 4, seed: 2, progress: false }).unwrap();
    runner.train(8).unwrap();
    for f in std::fs::read_dir(&dir).unwrap() { println!("{}", f.unwrap().path().display()); }
}
// cell 3
{
let log = std::fs::read_to_string(dir.join("log.csv")).unwrap();
let header: Vec<&str> = log.lines().next().unwrap().split(',').collect();
println!("log.csv columns: {header:?}");
let terms = std::fs::read_to_string(dir.join("terms.csv")).unwrap();
let names: Vec<String> = terms.lines().next().unwrap().split(',').map(String::from).collect();
let rows: Vec<Vec<f64>> = terms.lines().skip(1).map(|l| l.split(',').map(|x| x.parse().unwrap_or(f64::NAN)).collect()).collect();
let series: Vec<(String, Vec<(f64, f64)>)> = names.iter().enumerate().skip(1)
    .filter(|(_, n)| !n.contains("rate") && !n.contains("tracking_reward"))
    .map(|(k, n)| (n.clone(), rows.iter().map(|r| (r[0], r[k])).collect())).collect();
let refs: Vec<(&str, Vec<(f64, f64)>)> = series.iter().map(|(n, s)| (n.as_str(), s.clone())).collect();
let path = std::path::PathBuf::from("reward_terms.png");
pfg::plot::line_plot(&path, "per-term reward sums per episode", "iteration", "weighted sum", &refs, None).unwrap();
pfg::plot::show_png(&path).unwrap();
}
// cell 4
// The checkpoint as a deployable policy (normaliser included), then the paper's metrics on a small sample,
// on the evaluation's task settings (no time-outs, no command resampling inside a round).
{
let eval_config = pfg::task::eval::eval_env_config(&LocoManipConfig::default());
let mut env = LocoManip::new(eval_config, 16).unwrap();
let saved = pfg::rl::load_run(&dir, env.spec()).unwrap();
let mut policy = pfg::rl::DeployedPolicy::new(&saved.ppo, 16, env.spec().actor_obs);
let options = pfg::task::EvalOptions { targets: 32, commands: 16, ..Default::default() };
let report = pfg::task::EvalReport::measure("notebook run", &mut env, &mut policy, &saved, &options).unwrap();
println!("{}", pfg::task::EvalReport::markdown_table(&[report]));
}
Ok(())
}
}

#[test]
fn nb_05_training_logs_runs() {
    super::run_notebook("05_training_logs", nb_05_training_logs::run);
}
