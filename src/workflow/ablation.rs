//! The paper's ablation at any scale: several configurations trained with the same budget and
//! seed, each evaluated with the same targets and commands, the Fig. 5 curves drawn and the
//! Table III rows written (`pfg ablate`).

use super::report::{ReportFiles, write_report};
use super::run_dir::{evaluate_run, save_config, term_curve, train};
use crate::config::{TaskName, TrainConfig};
use crate::error::{Error, Result};
use crate::task::{EvalOptions, LocoManip};
use std::path::{Path, PathBuf};

/// What the ablation reports as it goes.
#[derive(Clone, Debug, PartialEq)]
pub enum AblationProgress<'a> {
    /// A method is about to train.
    Training(&'a AblationMethod),
    /// A method was evaluated, in `seconds` of wall time.
    Evaluated {
        /// The method.
        method: &'a AblationMethod,
        /// Wall-clock seconds of its evaluation.
        seconds: f64,
    },
}

/// One method of the ablation.
#[derive(Clone, Debug, PartialEq)]
pub struct AblationMethod {
    /// The config file's stem (`aac_pfg`, …).
    pub name: String,
    /// Its run folder (`<out>/<name>`).
    pub dir: PathBuf,
    /// Iterations it trains.
    pub iterations: usize,
    /// Parallel envs.
    pub num_envs: usize,
}

/// Trains and evaluates every configuration in `configs` (loco_manip only) with `overrides`
/// (then `iterations` / `num_envs` where given) into `<out>/<method>`, draws
/// `fig5_ik_solution_rate.png` and `fig5_velocity_tracking_reward.png` and writes the report
/// into `out`. `on_progress` hears of each method before it trains and after its evaluation.
pub fn ablate(
    configs: &[PathBuf],
    iterations: Option<usize>,
    num_envs: Option<usize>,
    out: &Path,
    options: &EvalOptions,
    overrides: &[String],
    mut on_progress: impl FnMut(AblationProgress<'_>),
) -> Result<ReportFiles> {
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
            return Err(Error::InvalidArgument {
                what: path.display().to_string(),
                message: "the ablation compares loco_manip configurations".into(),
            });
        }
        save_config(&cfg)?;
        let method = AblationMethod {
            name: name.clone(),
            dir: dir.clone(),
            iterations: cfg.task.iterations,
            num_envs: cfg.task.num_envs,
        };
        on_progress(AblationProgress::Training(&method));
        let env = LocoManip::new(cfg.env.clone(), cfg.task.num_envs)?;
        let runner = train(env, &cfg, false)?;
        ik_curves.push((
            name.clone(),
            term_curve(runner.history(), "ik_solution_rate"),
        ));
        vel_curves.push((
            name.clone(),
            term_curve(runner.history(), "velocity_tracking_reward"),
        ));
        let evaluated = evaluate_run(&dir, &name, options, cfg.task.num_envs, true)?;
        on_progress(AblationProgress::Evaluated {
            method: &method,
            seconds: evaluated.seconds,
        });
        reports.push(evaluated.report);
    }
    fn series(c: &[(String, Vec<(f64, f64)>)]) -> Vec<(&str, Vec<(f64, f64)>)> {
        c.iter().map(|(n, v)| (n.as_str(), v.clone())).collect()
    }
    crate::plot::LinePlot {
        y_range: Some((0.0, 1.0)),
        ..crate::plot::LinePlot::new(crate::plot::IK_TITLE, "iteration", crate::plot::IK_LABEL)
    }
    .write(&out.join("fig5_ik_solution_rate.png"), &series(&ik_curves))?;
    crate::plot::LinePlot::new(crate::plot::VEL_TITLE, "iteration", crate::plot::VEL_LABEL).write(
        &out.join("fig5_velocity_tracking_reward.png"),
        &series(&vel_curves),
    )?;
    write_report(out, &reports)
}
