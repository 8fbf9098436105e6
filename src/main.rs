//! `pfg`: train and inspect policies from the command line.
//!
//! ```text
//! pfg train --config configs/pendulum.toml [--set ppo.learning_rate=3e-4 ...] [--resume]
//! pfg config                      # print the default configuration as TOML
//! pfg eval --run runs/aac_pfg [--targets 5000 --commands 1000]   # the paper's metrics
//! pfg play --run runs/aac_pfg [--command 0.5,0,0]                # watch the tracking errors
//! pfg ablate --configs configs/aac.toml,configs/aac_pfg.toml,configs/roa.toml,configs/roa_am.toml
//! ```

use clap::{Parser, Subcommand};
use pfg::config::{TaskName, TrainConfig};
use pfg::rl::envs::Pendulum;
use pfg::rl::{Runner, VecEnv};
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
        /// Continue the run in the configured `runner.dir` from its checkpoint.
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
        /// The committed documented run to compare with (skipped if the folder is missing).
        #[arg(long, default_value = "results/aac_pfg")]
        documented: PathBuf,
    },
    /// Evaluate a trained loco-manipulation run (the paper's metrics): writes eval.json,
    /// eval.md and workspace_map.png into the run folder (or --out) and prints the table.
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
        /// Parallel envs for the evaluation.
        #[arg(long, default_value_t = 256)]
        num_envs: usize,
        /// Output folder (default: the run folder).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Name in the table (default: the run folder's name).
        #[arg(long)]
        name: Option<String>,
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
    /// Train and evaluate several configurations with the same budget and seed (the paper's
    /// ablation: AAC, AAC+PFG, ROA, ROA+AM); writes the Fig. 5 curves and the Table III table.
    Ablate {
        /// Configuration files, one per method (the file stem names the method).
        #[arg(long, value_delimiter = ',', required = true)]
        configs: Vec<PathBuf>,
        /// Training iterations of every method.
        #[arg(long)]
        iterations: Option<usize>,
        /// Parallel envs of every method (default: each config's).
        #[arg(long)]
        num_envs: Option<usize>,
        /// Output folder (runs go to <out>/<method>).
        #[arg(long, default_value = "runs/ablation")]
        out: PathBuf,
        /// Evaluation targets per method.
        #[arg(long, default_value_t = 1000)]
        targets: usize,
        /// Evaluation commands per method.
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
            num_envs,
            out,
            name,
        } => {
            let options = pfg::task::EvalOptions {
                targets,
                commands,
                ..Default::default()
            };
            let name = name.unwrap_or_else(|| {
                run.file_name()
                    .and_then(|s| s.to_str())
                    .unwrap_or("run")
                    .to_string()
            });
            let report = evaluate(&run, &name, &options, num_envs, true)?;
            write_single_report(&out.unwrap_or_else(|| run.clone()), report)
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
        } => play(
            &run,
            seconds,
            num_envs,
            command,
            &Recording {
                gif,
                frames,
                fps,
                table: true,
            },
            seed,
        ),
        Command::Ablate {
            configs,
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
            ablate(&configs, iterations, num_envs, &out, &options, &overrides)
        }
        Command::Export {
            run,
            onnx,
            f32_normalizer,
        } => {
            let cfg = TrainConfig::load(&run.join("config.toml"), &[])?;
            let spec = match cfg.task.name {
                TaskName::Pendulum => Pendulum::new(1).spec().clone(),
                TaskName::LocoManip => {
                    pfg::task::LocoManip::new(pfg::task::eval::eval_env_config(&cfg.env), 1)?
                        .spec()
                        .clone()
                }
            };
            let saved = pfg::rl::load_run(&run, &spec)?;
            let options = pfg::rl::onnx::OnnxOptions {
                normalizer: if f32_normalizer {
                    pfg::rl::onnx::NormalizerPrecision::F32
                } else {
                    pfg::rl::onnx::NormalizerPrecision::F64
                },
            };
            let s = pfg::rl::onnx::export_onnx_with(&saved.ppo, spec.actor_obs, &onnx, &options)?;
            println!("wrote {}: {s}", onnx.display());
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
            save_config(&cfg)?;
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

/// `pfg quickstart`: a short AAC+PFG run, its evaluation next to the committed documented
/// policy's on the same targets and commands, a GIF of each, and the next command to run.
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
    save_config(&cfg)?;
    println!(
        "training AAC+PFG on the built-in Aliengo + Z1: {iterations} iterations × {num_envs} envs × {} steps \
         ({:.1} % of the documented run's samples; it learns to stand and step, not yet to reach)",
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
            &format!("AAC+PFG documented ({})", documented.display()),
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
    write_report(dir, &reports)?;
    let gif = dir.join("policy.gif");
    play(
        dir,
        4.0,
        1,
        Some(vec![0.5, 0.0, 0.0]),
        &Recording {
            gif: Some(gif.clone()),
            frames: None,
            fps: 12.5,
            table: false,
        },
        None,
    )?;
    println!();
    println!("watch:   {}  (this run)", gif.display());
    if committed {
        println!(
            "         {}  (the documented policy)",
            documented.join("policy.gif").display()
        );
    }
    println!(
        "next:    cargo run --release -- train --config configs/aac_pfg.toml --set task.iterations=2000 --set runner.dir=runs/final"
    );
    println!(
        "         (the documented run: 2000 iterations × 128 envs, 48 min here), then \
         `cargo run --release -- eval --run runs/final`"
    );
    Ok(())
}

/// The shipped AAC+PFG configuration (the quickstart's base).
const AAC_PFG: &str = include_str!("../configs/aac_pfg.toml");

fn io<T>(path: &std::path::Path, r: std::io::Result<T>) -> pfg::Result<T> {
    r.map_err(|source| pfg::Error::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn run_config(run: &std::path::Path) -> pfg::Result<TrainConfig> {
    let cfg = TrainConfig::load(&run.join("config.toml"), &[])?;
    if cfg.task.name != TaskName::LocoManip {
        return Err(pfg::Error::InvalidArgument {
            what: run.join("config.toml").display().to_string(),
            message: "eval and play need a loco_manip run".into(),
        });
    }
    Ok(cfg)
}

/// Evaluates the run's policy; with `curves`, also writes `<run>/training_curves.png`.
fn evaluate(
    run: &std::path::Path,
    name: &str,
    options: &pfg::task::EvalOptions,
    num_envs: usize,
    curves: bool,
) -> pfg::Result<pfg::task::EvalReport> {
    let cfg = run_config(run)?;
    let mut env = pfg::task::LocoManip::new(pfg::task::eval::eval_env_config(&cfg.env), num_envs)?;
    let saved = pfg::rl::load_run(run, env.spec())?;
    if curves {
        write_task_curves(run, &saved.history)?;
    }
    let mut policy = pfg::rl::DeployedPolicy::new(&saved.ppo, num_envs, env.spec().actor_obs);
    let started = std::time::Instant::now();
    let pose = pfg::task::evaluate_pose_tracking(&mut env, &mut policy, options)?;
    let velocity = pfg::task::evaluate_velocity_tracking(&mut env, &mut policy, options)?;
    eprintln!(
        "evaluated {name} in {:.0} s",
        started.elapsed().as_secs_f64()
    );
    Ok(pfg::task::EvalReport {
        name: name.to_string(),
        iterations: saved.iteration,
        env_steps: saved.env_steps,
        pose,
        velocity,
        options: options.clone(),
    })
}

/// `(iteration, value)` of a logged per-episode diagnostic (`ik_solution_rate`, …).
fn term_curve(history: &[pfg::rl::IterationRecord], key: &str) -> Vec<(f64, f64)> {
    history
        .iter()
        .filter_map(|r| {
            r.episode_terms
                .iter()
                .find(|(n, _)| n == key)
                .map(|(_, v)| (r.iteration as f64, *v))
        })
        .collect()
}

/// `<run>/training_curves.png`: the IK solution rate and the velocity-tracking reward over
/// training (the two quantities of the paper's Fig. 5).
fn write_task_curves(
    run: &std::path::Path,
    history: &[pfg::rl::IterationRecord],
) -> pfg::Result<()> {
    pfg::plot::task_curves(
        &run.join("training_curves.png"),
        &format!(
            "{}: per-episode diagnostics, mean over each iteration's episodes",
            run.display()
        ),
        &term_curve(history, "ik_solution_rate"),
        &term_curve(history, "velocity_tracking_reward"),
    )
}

/// Creates the run folder and writes the configuration beside the run (`config.toml`).
fn save_config(cfg: &TrainConfig) -> pfg::Result<()> {
    io(&cfg.runner.dir, std::fs::create_dir_all(&cfg.runner.dir))?;
    let path = cfg.runner.dir.join("config.toml");
    io(&path, std::fs::write(&path, cfg.to_toml()?))
}

/// One run's report: the workspace map (errors 0 → 0.3 m), eval.json and eval.md in `out`.
fn write_single_report(out: &std::path::Path, report: pfg::task::EvalReport) -> pfg::Result<()> {
    io(out, std::fs::create_dir_all(out))?;
    report.workspace_map(&out.join("workspace_map.png"), 0.3)?;
    write_report(out, &[report])
}

fn write_report(out: &std::path::Path, reports: &[pfg::task::EvalReport]) -> pfg::Result<()> {
    io(out, std::fs::create_dir_all(out))?;
    let json = out.join("eval.json");
    let text = serde_json::to_string_pretty(reports).map_err(|e| pfg::Error::InvalidArgument {
        what: "eval report".into(),
        message: e.to_string(),
    })?;
    io(&json, std::fs::write(&json, text))?;
    let md = out.join("eval.md");
    let table = pfg::task::EvalReport::markdown_table(reports);
    io(&md, std::fs::write(&md, &table))?;
    print!("{table}");
    println!("wrote {} and {}", json.display(), md.display());
    Ok(())
}

/// What `play` records besides its printed table.
struct Recording {
    gif: Option<PathBuf>,
    frames: Option<PathBuf>,
    fps: f64,
    /// Print the tracking table while playing.
    table: bool,
}

fn play(
    run: &std::path::Path,
    seconds: f64,
    num_envs: usize,
    command: Option<Vec<f64>>,
    recording: &Recording,
    seed: Option<u64>,
) -> pfg::Result<()> {
    let cfg = run_config(run)?;
    if let Some(c) = &command {
        if c.len() != 3 {
            return Err(pfg::Error::len_mismatch("--command vx,vy,wz", 3, c.len()));
        }
    }
    if !(recording.fps > 0.0 && recording.fps <= 100.0) {
        return Err(pfg::Error::InvalidArgument {
            what: "--fps".into(),
            message: format!("{}: outside (0, 100]", recording.fps),
        });
    }
    if !(seconds > 0.0 && seconds.is_finite()) || num_envs == 0 {
        return Err(pfg::Error::InvalidArgument {
            what: "play".into(),
            message: format!("--seconds {seconds} and --num-envs {num_envs} must be > 0"),
        });
    }
    let mut env_cfg = cfg.env.clone();
    if command.is_some() {
        env_cfg.commands.resample_s = pfg::task::HOLD_FOREVER;
    }
    let mut env = pfg::task::LocoManip::new(env_cfg, num_envs)?;
    let saved = pfg::rl::load_run(run, env.spec())?;
    let mut policy = pfg::rl::DeployedPolicy::new(&saved.ppo, num_envs, env.spec().actor_obs);
    let mut obs = env.reset(seed.unwrap_or(cfg.runner.seed.wrapping_add(99)))?;
    let fixed = command.as_ref().map(|c| pfg::task::VelocityCommand {
        vx: c[0],
        vy: c[1],
        wz: c[2],
    });
    if let Some(cmd) = fixed {
        for i in 0..num_envs {
            env.set_command(i, cmd, pfg::task::HOLD_FOREVER);
        }
        obs = env.observations()?;
    }
    if recording.table {
        println!(
            "policy of {} ({} iterations, {} env steps); env 0 every 0.5 s, errors averaged over all envs",
            run.display(),
            saved.iteration,
            saved.env_steps
        );
        println!(
            "   t [s]   cmd vx   vy    wz  |  v_x   v_y   w_z  |  mean LVTE  AVTE  EE pos err  FS  falls"
        );
    }
    let cdt = env.sim().options().sim.control_dt();
    let steps = (seconds / cdt).round() as usize;
    let mut falls = 0;
    let every = ((1.0 / (recording.fps * cdt)).round() as usize).max(1);
    let view = pfg::render::View::default();
    let mut gif = match &recording.gif {
        Some(path) => Some(pfg::render::GifWriter::create(
            path,
            view.size,
            (1000.0 * every as f64 * cdt).round() as u32,
        )?),
        None => None,
    };
    if let Some(dir) = &recording.frames {
        io(dir, std::fs::create_dir_all(dir))?;
    }
    let mut frame_index = 0usize;
    let mut record = |env: &pfg::task::LocoManip, t: f64, falls: usize| -> pfg::Result<()> {
        if gif.is_none() && recording.frames.is_none() {
            return Ok(());
        }
        let mut scene = pfg::render::env_scene(env, 0);
        scene
            .hud
            .insert(0, format!("t = {t:5.2} s   falls {falls}"));
        let cam = pfg::render::follow_camera(env, 0, &view);
        if let Some(g) = gif.as_mut() {
            g.frame(&cam, &scene)?;
        }
        if let Some(dir) = &recording.frames {
            pfg::render::write_png(
                &dir.join(format!("frame_{frame_index:04}.png")),
                &cam,
                &scene,
            )?;
        }
        frame_index += 1;
        Ok(())
    };
    record(&env, 0.0, 0)?;
    for k in 0..steps {
        let a = policy.act(&obs.actor)?;
        let step = env.step(&a)?;
        let ended: Vec<usize> = (0..num_envs)
            .filter(|&i| step.terminated[i] || step.truncated[i])
            .collect();
        falls += (0..num_envs).filter(|&i| step.terminated[i]).count();
        policy.reset_envs(&ended);
        obs = step.obs;
        if let (Some(cmd), false) = (fixed, ended.is_empty()) {
            // A reset draws a new random command; keep the requested one.
            for &i in &ended {
                env.set_command(i, cmd, pfg::task::HOLD_FOREVER);
            }
            obs = env.observations()?;
        }
        if (k + 1) % every == 0 {
            record(&env, (k + 1) as f64 * cdt, falls)?;
        }
        if recording.table && (k + 1) % 25 == 0 {
            let (mut lv, mut av, mut ee, mut fs) = (0.0, 0.0, 0.0, 0);
            for i in 0..num_envs {
                let r = env.sim().readout(i);
                let (el, ea) = pfg::task::eval::velocity_errors(r, &env.command(i));
                lv += el;
                av += ea;
                let (t, f) = env.ee_target(i);
                ee += (t.translation.vector - r.ee_pose.translation.vector).norm();
                fs += usize::from(f);
            }
            let m = num_envs as f64;
            let r = env.sim().readout(0);
            let c = env.command(0);
            println!(
                "{:8.2}  {:6.2} {:5.2} {:5.2} | {:5.2} {:5.2} {:5.2} |  {:9.3} {:5.3} {:10.3} {:3} {:5}",
                (k + 1) as f64 * cdt,
                c.vx,
                c.vy,
                c.wz,
                r.trunk_lin_vel_body.x,
                r.trunk_lin_vel_body.y,
                r.trunk_ang_vel_body.z,
                lv / m,
                av / m,
                ee / m,
                fs,
                falls
            );
        }
    }
    if let (Some(g), Some(path)) = (gif, &recording.gif) {
        let n = g.finish()?;
        println!(
            "wrote {} ({n} frames, {:.1} s of env 0 at {} × {}, {:.1} fps: a frame every {every} control steps)",
            path.display(),
            steps as f64 * cdt,
            view.size.0,
            view.size.1,
            1.0 / (every as f64 * cdt)
        );
    }
    if let Some(dir) = &recording.frames {
        println!("wrote {frame_index} PNG frames to {}", dir.display());
    }
    Ok(())
}

fn ablate(
    configs: &[PathBuf],
    iterations: Option<usize>,
    num_envs: Option<usize>,
    out: &std::path::Path,
    options: &pfg::task::EvalOptions,
    overrides: &[String],
) -> pfg::Result<()> {
    let mut reports = Vec::new();
    let mut ik_curves = Vec::new();
    let mut vel_curves = Vec::new();
    for path in configs {
        let name = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("method")
            .to_string();
        let dir = out.join(&name);
        let mut sets = overrides.to_vec();
        sets.push(format!("runner.dir=\"{}\"", dir.display()));
        if let Some(i) = iterations {
            sets.push(format!("task.iterations={i}"));
        }
        if let Some(n) = num_envs {
            sets.push(format!("task.num_envs={n}"));
        }
        let cfg = TrainConfig::load(path, &sets)?;
        if cfg.task.name != TaskName::LocoManip {
            return Err(pfg::Error::InvalidArgument {
                what: path.display().to_string(),
                message: "the ablation compares loco_manip configurations".into(),
            });
        }
        save_config(&cfg)?;
        println!(
            "== {name}: {} iterations × {} envs",
            cfg.task.iterations, cfg.task.num_envs
        );
        let env = pfg::task::LocoManip::new(cfg.env.clone(), cfg.task.num_envs)?;
        let mut runner = Runner::new(env, cfg.ppo.clone(), cfg.policy.clone(), cfg.runner.clone())?;
        runner.train(cfg.task.iterations)?;
        ik_curves.push((
            name.clone(),
            term_curve(runner.history(), "ik_solution_rate"),
        ));
        vel_curves.push((
            name.clone(),
            term_curve(runner.history(), "velocity_tracking_reward"),
        ));
        reports.push(evaluate(&dir, &name, options, cfg.task.num_envs, true)?);
    }
    fn series(c: &[(String, Vec<(f64, f64)>)]) -> Vec<(&str, Vec<(f64, f64)>)> {
        c.iter().map(|(n, v)| (n.as_str(), v.clone())).collect()
    }
    pfg::plot::LinePlot {
        y_range: Some((0.0, 1.0)),
        ..pfg::plot::LinePlot::new(pfg::plot::IK_TITLE, "iteration", pfg::plot::IK_LABEL)
    }
    .write(&out.join("fig5_ik_solution_rate.png"), &series(&ik_curves))?;
    pfg::plot::LinePlot::new(pfg::plot::VEL_TITLE, "iteration", pfg::plot::VEL_LABEL).write(
        &out.join("fig5_velocity_tracking_reward.png"),
        &series(&vel_curves),
    )?;
    write_report(out, &reports)
}

fn train<E: VecEnv>(env: E, cfg: &TrainConfig, resume: bool) -> pfg::Result<()> {
    let mut runner = if resume {
        let mut r = Runner::resume(&cfg.runner.dir, env)?;
        r.set_reporting(cfg.runner.checkpoint_every, cfg.runner.progress);
        r
    } else {
        Runner::new(env, cfg.ppo.clone(), cfg.policy.clone(), cfg.runner.clone())?
    };
    // A resumed run trains `task.iterations` more.
    runner.train(cfg.task.iterations)?;
    for (s, name) in runner
        .env()
        .spec()
        .reward_streams
        .clone()
        .iter()
        .enumerate()
    {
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
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
