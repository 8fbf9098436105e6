//! `pfg`: train and inspect policies from the command line.
//!
//! ```text
//! pfg train --config configs/pendulum.toml [--set ppo.learning_rate=3e-4 ...] [--resume]
//! pfg config                      # print the default configuration as TOML
//! pfg eval --run runs/aac_pfg [--targets 5000 --commands 1000]   # the paper's metrics
//! pfg play --run runs/aac_pfg [--command 0.5,0,0]                # watch the tracking errors
//! pfg ablate --configs configs/aac.toml,configs/aac_pfg.toml,configs/roa.toml,configs/roa_am.toml
//! pfg ablate --configs configs/aac_pfg.toml --method 'ik: configs/aac_pfg.toml; env.arm_action="ik_residual"' --seeds 1,2,3
//! ```

use clap::{Parser, Subcommand};
use pfg::config::{TaskName, TrainConfig};
use pfg::rl::VecEnv;
use pfg::rl::envs::Pendulum;
use pfg::workflow;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "pfg",
    about = "Physics-feasibility-guided RL for legged manipulators"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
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
    },
    /// Print the default configuration as TOML (or, with --ranges, every numeric field's range).
    Config {
        /// Print the allowed range of every numeric field instead (the check `train` runs).
        #[arg(long)]
        ranges: bool,
    },
    /// The main job on the built-in robot, small: train AAC+PFG on the Aliengo + Z1 for a short
    /// budget (configs/aac_pfg.toml with fewer envs and iterations), then print the eval table.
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

fn run(cli: Cli) -> pfg::Result<()> {
    match cli.command {
        Command::Config { ranges: false } => {
            print!("{}", TrainConfig::default().to_toml()?);
            Ok(())
        }
        Command::Config { ranges: true } => {
            // The defaults, and every optional section switched on, so each range is listed.
            let mut all = TrainConfig::default();
            all.ppo.advantage_mixing = Some(Default::default());
            all.ppo.roa = Some(Default::default());
            all.policy.init_std_per_action = vec![all.policy.init_std; 1];
            all.ppo.entropy_coef_per_action = vec![all.ppo.entropy_coef; 1];
            print!(
                "{}",
                pfg::ranges::range_table(&[TrainConfig::default(), all])
            );
            Ok(())
        }
        Command::Quickstart {
            iterations,
            num_envs,
            dir,
            targets,
            commands,
            documented,
        } => quickstart(iterations, num_envs, &dir, targets, commands, &documented),
        Command::Eval {
            run,
            targets,
            commands,
            seed,
            protocol,
            num_envs,
            out,
            name,
            overwrite,
            redraw_figures,
        } => {
            let options = pfg::task::EvalOptions {
                targets,
                commands,
                seed,
                protocol,
                ..Default::default()
            };
            let name = name.unwrap_or_else(|| {
                run.file_name()
                    .and_then(|s| s.to_str())
                    .unwrap_or("run")
                    .to_string()
            });
            let output = workflow::EvalOutput {
                out: out.unwrap_or_else(|| run.clone()),
                overwrite,
                redraw_figures,
            };
            let (evaluated, files) =
                workflow::evaluate_into(&run, &name, &options, num_envs, &output)?;
            eprintln!(
                "evaluated {name} ({} protocol) in {:.0} s",
                protocol.name(),
                evaluated.seconds
            );
            print_report(&files);
            Ok(())
        }
        Command::Play {
            run,
            seconds,
            num_envs,
            command,
            gif,
            frames,
            fps,
            seed,
            onnx,
        } => play(
            &run,
            &workflow::PlayOptions {
                seconds,
                num_envs,
                command: velocity_command(command)?,
                seed,
                onnx,
            },
            &workflow::Recording { gif, frames, fps },
            true,
        ),
        Command::Ablate {
            configs,
            methods,
            seeds,
            iterations,
            num_envs,
            out,
            targets,
            commands,
            overrides,
        } => {
            let options = pfg::task::EvalOptions {
                targets,
                commands,
                ..Default::default()
            };
            let mut all: Vec<workflow::MethodSpec> = configs
                .iter()
                .map(|c| workflow::MethodSpec::from_config(c))
                .collect();
            all.extend(methods);
            let plan = workflow::AblationPlan {
                methods: all,
                seeds,
                iterations,
                num_envs,
                out,
                overrides,
            };
            let files = workflow::ablate(&plan, &options, |p| match p {
                workflow::AblationProgress::Training { run, from } => println!(
                    "== {} seed {}: {} iterations × {} envs{}",
                    run.method,
                    run.seed,
                    run.iterations,
                    run.num_envs,
                    if from > 0 {
                        format!(" (resumed at {from})")
                    } else {
                        String::new()
                    }
                ),
                workflow::AblationProgress::Trained(run) => println!(
                    "== {} seed {}: trained already ({})",
                    run.method,
                    run.seed,
                    run.dir.display()
                ),
                workflow::AblationProgress::Evaluated {
                    run,
                    seconds,
                    reused,
                } => {
                    if reused {
                        eprintln!(
                            "{} seed {}: evaluation on file reused",
                            run.method, run.seed
                        )
                    } else {
                        eprintln!(
                            "evaluated {} seed {} in {seconds:.0} s",
                            run.method, run.seed
                        )
                    }
                }
            })?;
            if !files.summary_table.is_empty() {
                print!("{}", files.summary_table);
            }
            print_report(&files.report);
            if let Some((md, js)) = &files.summary {
                println!("wrote {} and {}", md.display(), js.display());
            }
            Ok(())
        }
        Command::Export {
            run,
            onnx,
            f32_normalizer,
        } => {
            let options = pfg::rl::onnx::OnnxOptions {
                normalizer: if f32_normalizer {
                    pfg::rl::onnx::NormalizerPrecision::F32
                } else {
                    pfg::rl::onnx::NormalizerPrecision::F64
                },
            };
            let e = workflow::export_run(&run, &onnx, &options)?;
            println!("wrote {}: {}", onnx.display(), e.summary);
            if let Some((mode, path)) = &e.action_map {
                println!(
                    "action map ({mode:?}: the outputs are {}) in the file's metadata and {}",
                    match mode {
                        pfg::task::ArmAction::JointOffset =>
                            "joint offsets around the nominal pose",
                        pfg::task::ArmAction::IkResidual =>
                            "leg offsets and arm residuals on the IK prior (computed beside the network)",
                    },
                    path.display()
                );
            }
            Ok(())
        }
        Command::Train {
            config,
            overrides,
            resume,
        } => {
            let requested = match &config {
                Some(p) => TrainConfig::load(p, &overrides)?,
                None => TrainConfig::from_toml_str("", "<defaults>", &overrides)?,
            };
            // A resumed run continues with its own config.toml (the one it trained with); the
            // command line may change only what does not touch the networks, learner or env.
            let cfg = if resume {
                let path = requested.runner.dir.join("config.toml");
                let saved = TrainConfig::load(&path, &[])?;
                TrainConfig::for_resume(&saved, &requested)?
            } else {
                requested
            };
            workflow::save_config(&cfg)?;
            match cfg.task.name {
                TaskName::Pendulum => train(Pendulum::new(cfg.task.num_envs), &cfg, resume),
                TaskName::LocoManip => train(
                    pfg::task::LocoManip::new(cfg.env.clone(), cfg.task.num_envs)?,
                    &cfg,
                    resume,
                ),
            }
        }
    }
}

/// `pfg quickstart`: a short AAC+PFG run, its evaluation next to the committed AAC+PFG
/// policy's on the same targets and commands, a GIF of each, and the next commands to run.
fn quickstart(
    iterations: usize,
    num_envs: usize,
    dir: &std::path::Path,
    targets: usize,
    commands: usize,
    documented: &std::path::Path,
) -> pfg::Result<()> {
    let sets = vec![
        format!("task.iterations={iterations}"),
        format!("task.num_envs={num_envs}"),
        format!("runner.dir=\"{}\"", dir.display()),
        "runner.checkpoint_every=20".to_string(),
    ];
    let cfg = TrainConfig::from_toml_str(AAC_PFG, "configs/aac_pfg.toml", &sets)?;
    workflow::save_config(&cfg)?;
    println!(
        "training AAC+PFG on the built-in Aliengo + Z1: {iterations} iterations × {num_envs} envs × {} steps \
         ({:.1} % of the committed AAC+PFG run's samples; it learns to stand and step, not yet to reach)",
        cfg.ppo.steps_per_env,
        100.0 * (iterations * num_envs) as f64 / (2000.0 * 128.0)
    );
    train(
        pfg::task::LocoManip::new(cfg.env.clone(), num_envs)?,
        &cfg,
        false,
    )?;
    let options = pfg::task::EvalOptions {
        targets,
        commands,
        ..Default::default()
    };
    println!(
        "evaluating on {targets} targets and {commands} commands (`pfg eval` runs the paper's 5000/1000)"
    );
    let mine = evaluate(
        dir,
        &format!("AAC+PFG quickstart ({iterations} it)"),
        &options,
        num_envs,
        true,
    )?;
    mine.workspace_map(&dir.join("workspace_map.png"), 0.3)?;
    let mut reports = vec![mine];
    let committed = documented.join("checkpoint.json").exists();
    if committed {
        reports.push(evaluate(
            documented,
            &format!("AAC+PFG, 6.1 M samples ({})", documented.display()),
            &options,
            num_envs,
            false,
        )?);
    } else {
        println!(
            "(no committed run at {}: run from the repository root to compare with it)",
            documented.display()
        );
    }
    print_report(&workflow::write_report(dir, &reports)?);
    let gif = dir.join("policy.gif");
    play(
        dir,
        &workflow::PlayOptions {
            seconds: 4.0,
            num_envs: 1,
            command: Some(pfg::task::VelocityCommand {
                vx: 0.5,
                vy: 0.0,
                wz: 0.0,
            }),
            seed: None,
            onnx: None,
        },
        &workflow::Recording {
            gif: Some(gif.clone()),
            frames: None,
            fps: 12.5,
        },
        false,
    )?;
    println!();
    println!("watch:   {}  (this run)", gif.display());
    if committed {
        println!(
            "         {}  (the committed AAC+PFG policy)",
            documented.join("policy.gif").display()
        );
    }
    println!(
        "next:    cargo run --release -- train --config configs/aac_pfg.toml --set task.iterations=2000 --set runner.dir=runs/final"
    );
    println!(
        "         (the paper's method at the committed run's budget: 2000 iterations × 128 envs, \
         48 min here), then `cargo run --release -- eval --run runs/final`"
    );
    println!(
        "         cargo run --release -- train --config configs/unified_symmetric.toml  (the documented \
         run: AAC+PFG with the library's extensions and mirror symmetry, 3400 iterations, 68 min \
         here, results/unified)"
    );
    Ok(())
}

/// The shipped AAC+PFG configuration (the quickstart's base).
const AAC_PFG: &str = include_str!("../configs/aac_pfg.toml");

/// `--command vx,vy,wz` as a velocity command.
fn velocity_command(c: Option<Vec<f64>>) -> pfg::Result<Option<pfg::task::VelocityCommand>> {
    match c {
        None => Ok(None),
        Some(c) if c.len() == 3 => Ok(Some(pfg::task::VelocityCommand {
            vx: c[0],
            vy: c[1],
            wz: c[2],
        })),
        Some(c) => Err(pfg::Error::len_mismatch("--command vx,vy,wz", 3, c.len())),
    }
}

/// Evaluates a run folder, telling how long it took.
fn evaluate(
    run: &std::path::Path,
    name: &str,
    options: &pfg::task::EvalOptions,
    num_envs: usize,
    curves: bool,
) -> pfg::Result<pfg::task::EvalReport> {
    let e = workflow::evaluate_run(run, name, options, num_envs, curves)?;
    eprintln!("evaluated {name} in {:.0} s", e.seconds);
    Ok(e.report)
}

/// Prints a written report's table and files.
fn print_report(files: &workflow::ReportFiles) {
    print!("{}", files.table);
    println!(
        "wrote {} and {}",
        files.json.display(),
        files.markdown.display()
    );
}

/// `pfg play`: the tracking table as it goes, then what was recorded.
fn play(
    run: &std::path::Path,
    options: &workflow::PlayOptions,
    recording: &workflow::Recording,
    table: bool,
) -> pfg::Result<()> {
    if table {
        println!(
            "policy of {}; env 0 every 0.5 s, errors averaged over all envs",
            run.display()
        );
        println!(
            "   t [s]   cmd vx   vy    wz  |  v_x   v_y   w_z  |  mean LVTE  AVTE  EE pos err  FS  falls"
        );
    }
    let summary = workflow::play(run, options, recording, |row| {
        if !table {
            return;
        }
        println!(
            "{:8.2}  {:6.2} {:5.2} {:5.2} | {:5.2} {:5.2} {:5.2} |  {:9.3} {:5.3} {:10.3} {:3} {:5}",
            row.time,
            row.command.vx,
            row.command.vy,
            row.command.wz,
            row.velocity[0],
            row.velocity[1],
            row.velocity[2],
            row.linear_error,
            row.angular_error,
            row.ee_error,
            row.feasible,
            row.falls
        );
    })?;
    if table {
        println!(
            "({} iterations, {} env steps of training; {} falls in {:.1} s)",
            summary.iteration,
            summary.env_steps,
            summary.falls,
            summary.steps as f64 * summary.control_dt
        );
    }
    if let Some(path) = &recording.gif {
        println!(
            "wrote {} ({} frames, {:.1} s of env 0 at {} × {}, {:.1} fps: a frame every {} control steps)",
            path.display(),
            summary.gif_frames,
            summary.steps as f64 * summary.control_dt,
            summary.frame_size.0,
            summary.frame_size.1,
            1.0 / (summary.frame_every as f64 * summary.control_dt),
            summary.frame_every
        );
    }
    if let Some(dir) = &recording.frames {
        println!(
            "wrote {} PNG frames to {}",
            summary.png_frames,
            dir.display()
        );
    }
    Ok(())
}

/// `pfg train`: trains, then prints the final returns and where the files are.
fn train<E: VecEnv>(env: E, cfg: &TrainConfig, resume: bool) -> pfg::Result<()> {
    // A resumed run trains `task.iterations` more.
    let runner = workflow::train(env, cfg, resume)?;
    for (s, name) in runner.env().spec().reward_streams.iter().enumerate() {
        if let Some((steps, r)) = runner.return_curve(s).last() {
            println!(
                "final mean episode return ({name}) {r:.2} after {steps:.0} environment steps"
            );
        }
    }
    println!(
        "log {}, checkpoint {}, curve {}",
        cfg.runner.dir.join("log.csv").display(),
        cfg.runner.dir.join("checkpoint.json").display(),
        cfg.runner.dir.join("learning_curve.png").display()
    );
    Ok(())
}

fn main() {
    // SAFETY: first thing in main, before any other thread exists.
    unsafe { pfg::use_cpu_process_settings() }
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
