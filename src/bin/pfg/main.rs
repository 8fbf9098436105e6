//! `pfg`: train and inspect policies from the command line. This binary parses and prints;
//! the work is the library's (`pfg::workflow`).
//!
//! ```text
//! pfg train --config configs/pendulum.toml [--set ppo.learning_rate=3e-4 ...] [--resume]
//! pfg config                      # print the default configuration as TOML
//! pfg eval --run runs/aac_pfg [--targets 5000 --commands 1000]   # the paper's metrics
//! pfg play --run runs/aac_pfg [--command 0.5,0,0]                # watch the tracking errors
//! pfg ablate --configs configs/aac.toml,configs/aac_pfg.toml,configs/roa.toml,configs/roa_am.toml
//! pfg ablate --configs configs/aac_pfg.toml --method 'ik: configs/aac_pfg.toml; env.arm_action="ik_residual"' --seeds 1,2,3
//! ```

mod args;
mod print;

use args::{Cli, Command};
use clap::Parser;
use pfg::config::TrainConfig;
use pfg::rl::onnx::{NormalizerPrecision, OnnxOptions};
use pfg::task::{EvalOptions, VelocityCommand};
use pfg::workflow;

/// The other processes of a data-parallel launch (`mpirun -np N pfg train`, feature `mpi`);
/// `None` for one process.
type Ranks = Option<std::sync::Arc<dyn pfg::rl::distributed::Collective>>;

fn run(cli: Cli, ranks: Ranks) -> pfg::Result<()> {
    if let (Some(r), false) = (&ranks, matches!(cli.command, Command::Train { .. })) {
        return Err(pfg::Error::Distributed {
            rank: r.rank(),
            size: r.size(),
            message: "only `pfg train` runs on several processes; run the other commands \
                      without mpirun"
                .into(),
        });
    }
    match cli.command {
        Command::Config { ranges: false } => print!("{}", TrainConfig::default().to_toml()?),
        Command::Config { ranges: true } => print!("{}", pfg::ranges::full_range_table()),
        Command::Quickstart {
            iterations,
            num_envs,
            dir,
            targets,
            commands,
            documented,
            config,
        } => {
            let plan = workflow::QuickstartPlan {
                iterations,
                num_envs,
                dir,
                targets,
                commands,
                documented,
                config,
            };
            print::quickstart_done(&workflow::quickstart(&plan, print::quickstart_stage)?);
        }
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
            let options = EvalOptions {
                targets,
                commands,
                seed,
                protocol,
                ..Default::default()
            };
            let name = name.unwrap_or_else(|| {
                let stem = run.file_name().and_then(|s| s.to_str());
                stem.unwrap_or("run").to_string()
            });
            let output = workflow::EvalOutput {
                out: out.unwrap_or_else(|| run.clone()),
                overwrite,
                redraw_figures,
            };
            let (evaluated, files) =
                workflow::evaluate_into(&run, &name, &options, num_envs, &output)?;
            let seconds = evaluated.seconds;
            eprintln!(
                "evaluated {name} ({} protocol) in {seconds:.0} s",
                protocol.name()
            );
            print::report(&files);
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
        } => {
            let options = workflow::PlayOptions {
                seconds,
                num_envs,
                command: velocity_command(command)?,
                seed,
                onnx,
            };
            let recording = workflow::Recording { gif, frames, fps };
            print::play_header(&run);
            let summary = workflow::play(&run, &options, &recording, print::play_row)?;
            print::played(&summary, &recording);
        }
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
            let options = EvalOptions {
                targets,
                commands,
                ..Default::default()
            };
            let mut all: Vec<_> = configs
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
            let files = workflow::ablate(&plan, &options, print::ablation_progress)?;
            print!("{}", files.summary_table);
            print::report(&files.report);
            if let Some((md, js)) = &files.summary {
                println!("wrote {} and {}", md.display(), js.display());
            }
        }
        Command::Export {
            run,
            onnx,
            f32_normalizer,
        } => {
            let normalizer = match f32_normalizer {
                true => NormalizerPrecision::F32,
                false => NormalizerPrecision::F64,
            };
            let e = workflow::export_run(&run, &onnx, &OnnxOptions { normalizer })?;
            print::exported(&onnx, &e);
        }
        Command::Train {
            config,
            overrides,
            resume,
            branch_from,
        } => {
            let size = ranks.as_ref().map(|r| r.size());
            let cfg = workflow::train_config_on(config.as_deref(), &overrides, resume, size)?;
            let root = ranks.as_ref().is_none_or(|r| r.rank() == 0);
            let finals = match (&branch_from, &ranks) {
                (Some(_), Some(r)) => {
                    return Err(pfg::Error::Distributed {
                        rank: r.rank(),
                        size: r.size(),
                        message: "--branch-from runs in one process; branch without mpirun".into(),
                    });
                }
                (Some(from), None) => workflow::train_branched(from, &cfg)?,
                (None, _) => workflow::train_configured_on(&cfg, resume, ranks.clone())?,
            };
            if root {
                print::trained(&cfg.runner.dir, &finals);
            }
            if let Some(r) = &ranks {
                print::communication(r.rank(), r.size(), r.payload_bytes(), cfg.task.iterations);
            }
        }
    }
    Ok(())
}

/// `--command vx,vy,wz` as a velocity command.
fn velocity_command(c: Option<Vec<f64>>) -> pfg::Result<Option<VelocityCommand>> {
    match c.as_deref() {
        None => Ok(None),
        Some(&[vx, vy, wz]) => Ok(Some(VelocityCommand { vx, vy, wz })),
        Some(c) => Err(pfg::Error::len_mismatch("--command vx,vy,wz", 3, c.len())),
    }
}

/// MPI's world when this process was started by `mpirun` with more than one rank.
#[cfg(feature = "mpi")]
fn mpi_world() -> pfg::Result<Option<std::sync::Arc<pfg::rl::distributed::MpiWorld>>> {
    use pfg::rl::distributed::{Collective, MpiWorld, launched_by_mpirun};
    if !launched_by_mpirun() {
        return Ok(None);
    }
    let world = MpiWorld::init()?;
    Ok((world.size() > 1).then(|| std::sync::Arc::new(world)))
}

fn main() {
    // SAFETY: first thing in main, before any other thread exists.
    unsafe { pfg::use_cpu_process_settings() }
    let cli = Cli::parse();
    #[cfg(feature = "mpi")]
    {
        let world = match mpi_world() {
            Ok(w) => w,
            Err(e) => {
                eprintln!("error: {e}");
                std::process::exit(1);
            }
        };
        if let Some(w) = world.clone() {
            // A panic on one rank must end them all too (MPI_Finalize would wait for the
            // others, which wait in a collective).
            let on_panic = w.clone();
            let report = std::panic::take_hook();
            std::panic::set_hook(Box::new(move |info| {
                report(info);
                eprintln!("stopping every rank (MPI_Abort)");
                on_panic.abort(2);
            }));
            let ranks: Ranks = Some(w.clone());
            if let Err(e) = run(cli, ranks) {
                // The other ranks wait in a collective: end them all, with this error shown.
                use pfg::rl::distributed::Collective;
                match e {
                    pfg::Error::Distributed { .. } => eprintln!("error: {e}"),
                    _ => eprintln!("error on rank {} of {}: {e}", w.rank(), w.size()),
                }
                eprintln!("stopping every rank (MPI_Abort)");
                w.abort(1);
            }
            // The hook holds a reference to the world: dropped here, so that MPI is finalised
            // when `w` goes.
            drop(std::panic::take_hook());
            return;
        }
    }
    #[cfg(not(feature = "mpi"))]
    if let Some(n) = pfg::rl::distributed::launcher_ranks().filter(|&n| n != 1) {
        eprintln!(
            "error: started by an MPI launcher ({n} processes) but built without the `mpi` \
             feature: every process would train the same run alone. Build with \
             `cargo build --release --features mpi`, or run without mpirun"
        );
        std::process::exit(1);
    }
    if let Err(e) = run(cli, None) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
