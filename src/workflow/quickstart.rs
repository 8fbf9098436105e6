//! `pfg quickstart`: the main job, small — a short AAC+PFG run on the built-in robot (or any
//! loco-manipulation config, `--config`), its evaluation next to the committed AAC+PFG policy's
//! on the same targets and commands (where that policy is of the same robot), and a GIF of the
//! new policy.

use super::play::{PlayOptions, PlaySummary, Recording, play};
use super::report::{ReportFiles, write_report};
use super::run_dir::{evaluate_run, save_config, train};
use crate::config::TrainConfig;
use crate::error::Result;
use crate::task::{EvalOptions, VelocityCommand};
use std::path::{Path, PathBuf};

/// The shipped AAC+PFG configuration, the quickstart's base.
const AAC_PFG: &str = include_str!("../../configs/aac_pfg.toml");

/// The committed AAC+PFG run's training samples (2000 iterations × 128 envs), the yardstick
/// the quickstart's budget is given against.
const COMMITTED_RUN_ENV_ITERATIONS: f64 = 2000.0 * 128.0;

/// What the quickstart runs. The CLI's defaults: 60 iterations × 64 envs into
/// `runs/quickstart`, 256 targets and 64 commands, compared with `results/aac_pfg`.
#[derive(Clone, Debug)]
pub struct QuickstartPlan {
    /// Training iterations.
    pub iterations: usize,
    /// Parallel envs (training and evaluation).
    pub num_envs: usize,
    /// The run folder.
    pub dir: PathBuf,
    /// Evaluation targets (the same set for the committed policy).
    pub targets: usize,
    /// Evaluation velocity commands.
    pub commands: usize,
    /// The committed run to compare with; skipped where it has no `checkpoint.json`.
    pub documented: PathBuf,
    /// The configuration to train (`None`: the shipped `configs/aac_pfg.toml`); its
    /// iterations, envs, folder and checkpoint interval are the plan's.
    pub config: Option<PathBuf>,
}

/// A quickstart stage as it starts or ends, for the caller to show.
#[derive(Clone, Debug)]
pub enum QuickstartStage<'a> {
    /// Training starts: its configuration and the share of the committed run's samples [%].
    Training {
        /// The configuration trained.
        config: &'a TrainConfig,
        /// `iterations × num_envs` against the committed run's, in percent.
        share_of_committed: f64,
    },
    /// The evaluation starts on this many targets and commands.
    Evaluating {
        /// Target poses.
        targets: usize,
        /// Velocity commands.
        commands: usize,
    },
    /// A run folder was evaluated, in `seconds`.
    Evaluated {
        /// The name in the table.
        name: &'a str,
        /// Wall time of its evaluation \[s\].
        seconds: f64,
    },
    /// The committed run is not there (not run from the repository root).
    NoDocumented(&'a Path),
    /// The committed run was trained on another robot than the configuration's: not compared.
    OtherRobot(&'a Path),
}

/// What the quickstart wrote.
#[derive(Clone, Debug)]
pub struct QuickstartFiles {
    /// The evaluation table and files (the new run and, where present, the committed one).
    pub report: ReportFiles,
    /// The new policy's GIF.
    pub gif: PathBuf,
    /// What playing it for the GIF did.
    pub play: PlaySummary,
    /// The committed run's GIF, where the committed run was found.
    pub documented_gif: Option<PathBuf>,
}

/// Runs the quickstart; `on_stage` hears each stage (the library prints nothing).
pub fn quickstart(
    plan: &QuickstartPlan,
    mut on_stage: impl FnMut(QuickstartStage),
) -> Result<QuickstartFiles> {
    let (iterations, num_envs, dir) = (plan.iterations, plan.num_envs, plan.dir.as_path());
    let sets = vec![
        format!("task.iterations={iterations}"),
        format!("task.num_envs={num_envs}"),
        format!("runner.dir=\"{}\"", dir.display()),
        "runner.checkpoint_every=20".to_string(),
    ];
    let cfg = match &plan.config {
        None => TrainConfig::from_toml_str(AAC_PFG, "configs/aac_pfg.toml", &sets)?,
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|source| crate::Error::Io {
                path: path.clone(),
                source,
            })?;
            TrainConfig::from_toml_str(&text, &path.display().to_string(), &sets)?
        }
    };
    if cfg.task.name != crate::config::TaskName::LocoManip {
        return Err(crate::Error::InvalidArgument {
            what: "quickstart --config".into(),
            message: "the quickstart trains and evaluates the loco-manipulation task; this \
                      config's task.name is not \"loco_manip\""
                .into(),
        });
    }
    save_config(&cfg)?;
    on_stage(QuickstartStage::Training {
        config: &cfg,
        share_of_committed: 100.0 * (iterations * num_envs) as f64 / COMMITTED_RUN_ENV_ITERATIONS,
    });
    train(super::run_dir::robot_env(&cfg, num_envs)?, &cfg, false)?;
    let options = EvalOptions {
        targets: plan.targets,
        commands: plan.commands,
        ..Default::default()
    };
    on_stage(QuickstartStage::Evaluating {
        targets: plan.targets,
        commands: plan.commands,
    });
    let mut evaluate = |run: &Path, name: String, curves: bool| {
        let e = evaluate_run(run, &name, &options, num_envs, curves)?;
        on_stage(QuickstartStage::Evaluated {
            name: &name,
            seconds: e.seconds,
        });
        Ok::<_, crate::Error>(e.report)
    };
    let label = match &plan.config {
        None => "AAC+PFG".to_string(),
        Some(p) => p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
    };
    let mine = evaluate(dir, format!("{label} quickstart ({iterations} it)"), true)?;
    mine.workspace_map(&dir.join("workspace_map.png"), 0.3)?;
    let mut reports = vec![mine];
    let documented = &plan.documented;
    let committed = documented.join("checkpoint.json").exists();
    let same_robot = !committed
        || super::run_dir::loco_manip_config(documented).is_ok_and(|d| d.robot == cfg.robot);
    if committed && !same_robot {
        on_stage(QuickstartStage::OtherRobot(documented));
    } else if committed {
        let name = format!("AAC+PFG, 6.1 M samples ({})", documented.display());
        reports.push(evaluate(documented, name, false)?);
    } else {
        on_stage(QuickstartStage::NoDocumented(documented));
    }
    let report = write_report(dir, &reports)?;
    let gif = dir.join("policy.gif");
    let walk = PlayOptions {
        seconds: 4.0,
        num_envs: 1,
        command: Some(VelocityCommand {
            vx: 0.5,
            vy: 0.0,
            wz: 0.0,
        }),
        seed: None,
        onnx: None,
    };
    let recording = Recording {
        gif: Some(gif.clone()),
        frames: None,
        fps: 12.5,
    };
    let play = play(dir, &walk, &recording, |_| {})?;
    Ok(QuickstartFiles {
        report,
        gif,
        play,
        documented_gif: (committed && same_robot).then(|| documented.join("policy.gif")),
    })
}
