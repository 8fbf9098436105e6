//! The `pfg` command line: its commands and flags (clap derive).

use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "pfg",
    about = "Physics-feasibility-guided RL for legged manipulators"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Train a policy.
    Train {
        /// TOML configuration file (sections task, ppo, policy, runner; all optional).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Override a field, e.g. `--set ppo.gamma=0.95` (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// Continue the run in the configured `runner.dir` from its checkpoint, for
        /// `task.iterations` *more* iterations (a run stopped at 3000 with `task.iterations =
        /// 1000` ends at 4000). Only `task.iterations`, `runner.checkpoint_every` and
        /// `runner.progress` may differ from the run's saved `config.toml`.
        #[arg(long)]
        resume: bool,
        /// Start a new run in the configured `runner.dir` from the checkpoint in this run
        /// folder and train it to `task.iterations` in total, under the configuration given
        /// (`--config`, `--set`): `[env]` may differ from the source run's (reward weights and
        /// blends, curricula, command ranges), the learner, networks, task and seed may not.
        /// The folder gets the source's logs up to the branch point and `branch.json`.
        #[arg(long, value_name = "RUN", conflicts_with = "resume")]
        branch_from: Option<PathBuf>,
    },
    /// Print the default configuration as TOML (or, with --ranges, every numeric field's range).
    Config {
        /// Print the allowed range of every numeric field instead (the check `train` runs).
        #[arg(long)]
        ranges: bool,
    },
    /// The main job, small: train AAC+PFG on the built-in Aliengo + Z1 for a short budget
    /// (configs/aac_pfg.toml with fewer envs and iterations; --config for another
    /// configuration or robot), then print the eval table.
    Quickstart {
        /// Training iterations.
        #[arg(long, default_value_t = 60)]
        iterations: usize,
        /// Parallel envs.
        #[arg(long, default_value_t = 64)]
        num_envs: usize,
        /// Output folder.
        #[arg(long, default_value = "runs/quickstart")]
        dir: PathBuf,
        /// Target poses of the evaluation (the same set for the committed policy).
        #[arg(long, default_value_t = 256)]
        targets: usize,
        /// Velocity commands of the evaluation.
        #[arg(long, default_value_t = 64)]
        commands: usize,
        /// The committed AAC+PFG run to compare with, the paper's method at 6.1 M samples
        /// (skipped if the folder is missing).
        #[arg(long, default_value = "results/aac_pfg")]
        documented: PathBuf,
        /// Train this configuration instead of the shipped configs/aac_pfg.toml (e.g. one with
        /// a [robot] section); the options above set its size and folder.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Evaluate a trained loco-manipulation run (the paper's metrics) and print the table. The
    /// files are named by the protocol: eval.json, eval.md and workspace_map.png for the paper's
    /// (randomized, 5000 targets, 1000 commands, seed 2024), eval_<protocol>_<T>t_<C>c_seed<S>.*
    /// for any other, in the run folder (or --out). A report on file of another protocol,
    /// checkpoint or env count is not replaced without --overwrite; figures that exist are
    /// redrawn only with --redraw-figures.
    Eval {
        /// The run folder (its config.toml and checkpoint).
        #[arg(long)]
        run: PathBuf,
        /// Target poses (paper: 5000).
        #[arg(long, default_value_t = 5000)]
        targets: usize,
        /// Velocity commands (paper: 1000).
        #[arg(long, default_value_t = 1000)]
        commands: usize,
        /// Seed of the targets, the commands and the env.
        #[arg(long, default_value_t = 2024)]
        seed: u64,
        /// randomized: the training conditions (domain randomisation, pushes and wrenches,
        /// observation noise and latency); nominal: none of them.
        #[arg(long, default_value = "randomized")]
        protocol: pfg::task::EvalProtocol,
        /// Parallel envs for the evaluation.
        #[arg(long, default_value_t = 256)]
        num_envs: usize,
        /// Output folder (default: the run folder).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Name in the table (default: the run folder's name).
        #[arg(long)]
        name: Option<String>,
        /// Replace a report on file of another protocol, checkpoint or env count.
        #[arg(long)]
        overwrite: bool,
        /// Redraw training_curves.png and the workspace map where they exist.
        #[arg(long)]
        redraw_figures: bool,
    },
    /// Run a trained policy on a few envs and print its tracking errors as it goes.
    Play {
        /// The run folder.
        #[arg(long)]
        run: PathBuf,
        /// Seconds to simulate.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Parallel envs.
        #[arg(long, default_value_t = 4)]
        num_envs: usize,
        /// Fixed velocity command `vx,vy,wz` for every env (default: the task's random ones).
        #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
        command: Option<Vec<f64>>,
        /// Write an animated GIF of env 0 (follow camera, EE target frame, planned EE path,
        /// command arrow) to this file.
        #[arg(long)]
        gif: Option<PathBuf>,
        /// Also write every GIF frame as a PNG into this folder (frame_0000.png, …).
        #[arg(long)]
        frames: Option<PathBuf>,
        /// GIF frames per second of simulated time (played back in real time).
        #[arg(long, default_value_t = 12.5)]
        fps: f64,
        /// Seed of the env's commands, targets and resets (default: the run's seed + 99).
        #[arg(long)]
        seed: Option<u64>,
        /// Drive the simulator from this exported ONNX file (`pfg export`) through the deployed
        /// controller (the file's network and action map, the IK prior beside it).
        #[arg(long)]
        onnx: Option<PathBuf>,
    },
    /// Export a trained policy: `--onnx FILE` writes the deterministic actor with the
    /// observation normaliser (and the ROA history encoder) folded in (see `pfg::rl::onnx`).
    Export {
        /// The run folder (its config.toml and checkpoint).
        #[arg(long)]
        run: PathBuf,
        /// The ONNX file to write.
        #[arg(long)]
        onnx: PathBuf,
        /// Fold the normaliser in single precision (for runtimes without double support);
        /// default double, which reproduces the trained normaliser bit for bit.
        #[arg(long)]
        f32_normalizer: bool,
    },
    /// Train and evaluate several configurations with the same budget and seeds (the paper's
    /// ablation: AAC, AAC+PFG, ROA, ROA+AM); writes the Fig. 5 curves and the Table III table
    /// (with --seeds: mean ± std over the seeds and seed bands). Run again with the same
    /// arguments, it reuses the runs and evaluations already done.
    Ablate {
        /// Configuration files, one per method (the file stem names the method).
        #[arg(long, value_delimiter = ',')]
        configs: Vec<PathBuf>,
        /// A method as a configuration with overrides: `NAME: CONFIG.toml; KEY=VALUE; …`
        /// (repeatable; after the --configs methods), e.g.
        /// `--method 'ik: configs/aac_pfg.toml; env.arm_action="ik_residual"'`.
        #[arg(long = "method", value_name = "NAME: CONFIG; KEY=VALUE; …")]
        methods: Vec<pfg::workflow::MethodSpec>,
        /// Seeds, e.g. `1,2,3`: every method trains once per seed into <out>/<method>/seed<S>
        /// (default: once with each config's runner.seed, into <out>/<method>).
        #[arg(long, value_delimiter = ',')]
        seeds: Vec<u64>,
        /// Training iterations of every method.
        #[arg(long)]
        iterations: Option<usize>,
        /// Parallel envs of every method (default: each config's); the evaluation uses as many.
        #[arg(long)]
        num_envs: Option<usize>,
        /// Output folder.
        #[arg(long, default_value = "runs/ablation")]
        out: PathBuf,
        /// Evaluation targets per run (the paper: 5000).
        #[arg(long, default_value_t = 1000)]
        targets: usize,
        /// Evaluation commands per run (the paper: 1000).
        #[arg(long, default_value_t = 200)]
        commands: usize,
        /// Extra overrides applied to every configuration (`KEY=VALUE`, repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
    },
}
