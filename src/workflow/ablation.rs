//! The paper's ablation at any scale: several configurations trained with the same budget and
//! seeds, each evaluated with the same targets and commands, the Fig. 5 curves drawn and the
//! Table III rows written (`pfg ablate`).
//!
//! A method is a configuration file with optional overrides ([`MethodSpec`]). With seeds, each
//! method trains once per seed into `<out>/<method>/seed<S>` and the table gives mean ± std over
//! the seeds, the figures seed bands. Every run folder keeps its own `eval.json`, so an ablation
//! run again with the same arguments reuses what is done: a run whose `config.toml` is the
//! requested one and whose checkpoint is at the requested iterations is not retrained (one
//! stopped early is resumed for the rest), and its evaluation is reused when it was made with
//! the same options on as many envs.

use super::report::{ReportFiles, write_report};
use super::run_dir::{evaluate_run, io, save_config, term_curve, train};
use crate::config::{TaskName, TrainConfig};
use crate::error::{Error, Result};
use crate::rl::{IterationRecord, VecEnv, load_run};
use crate::task::{EvalOptions, EvalReport};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// One method of an ablation: a name, its configuration file and overrides applied to it.
#[derive(Clone, Debug, PartialEq)]
pub struct MethodSpec {
    /// The method's name (its run folder and table row).
    pub name: String,
    /// Its configuration file.
    pub config: PathBuf,
    /// `KEY=VALUE` overrides of that file (before the ablation's own).
    pub overrides: Vec<String>,
}

impl MethodSpec {
    /// A configuration file as it is, named by its stem (`configs/aac_pfg.toml` → `aac_pfg`).
    pub fn from_config(path: &Path) -> MethodSpec {
        MethodSpec {
            name: path
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("method")
                .to_string(),
            config: path.to_path_buf(),
            overrides: Vec::new(),
        }
    }
}

/// `NAME: CONFIG.toml; KEY=VALUE; …` (overrides optional), or a bare `CONFIG.toml`.
impl FromStr for MethodSpec {
    type Err = Error;

    fn from_str(s: &str) -> Result<MethodSpec> {
        let bad = |message: String| Error::InvalidArgument {
            what: format!("method '{s}'"),
            message,
        };
        let (name, rest) = match s.split_once(':') {
            Some((n, r)) => (Some(n.trim()), r),
            None => (None, s),
        };
        let mut parts = rest.split(';').map(str::trim).filter(|p| !p.is_empty());
        let config = PathBuf::from(parts.next().ok_or_else(|| {
            bad("no configuration file (NAME: CONFIG.toml; KEY=VALUE; …)".into())
        })?);
        let overrides: Vec<String> = parts.map(str::to_string).collect();
        if let Some(o) = overrides.iter().find(|o| !o.contains('=')) {
            return Err(bad(format!("'{o}' is not KEY=VALUE")));
        }
        let mut spec = MethodSpec::from_config(&config);
        if let Some(n) = name {
            if n.is_empty() || n.contains(['/', '\\']) || n.starts_with('.') {
                return Err(bad(format!(
                    "the name '{n}' cannot name a run folder (empty, a path or hidden)"
                )));
            }
            spec.name = n.to_string();
        }
        spec.overrides = overrides;
        Ok(spec)
    }
}

/// What an ablation trains and where.
#[derive(Clone, Debug, PartialEq)]
pub struct AblationPlan {
    /// The methods, in table order (names unique).
    pub methods: Vec<MethodSpec>,
    /// Seeds, each method trained once per seed into `<out>/<method>/seed<S>`; empty: once with
    /// each configuration's own `runner.seed` into `<out>/<method>`.
    pub seeds: Vec<u64>,
    /// Training iterations of every run (default: each configuration's).
    pub iterations: Option<usize>,
    /// Parallel envs of every run (default: each configuration's); the evaluation runs on as
    /// many.
    pub num_envs: Option<usize>,
    /// Output folder.
    pub out: PathBuf,
    /// `KEY=VALUE` overrides applied to every method after its own.
    pub overrides: Vec<String>,
}

/// One run of the ablation: a method at a seed.
#[derive(Clone, Debug, PartialEq)]
pub struct AblationRun {
    /// The method's name.
    pub method: String,
    /// Its seed (`runner.seed`).
    pub seed: u64,
    /// Its run folder.
    pub dir: PathBuf,
    /// Iterations it trains.
    pub iterations: usize,
    /// Parallel envs.
    pub num_envs: usize,
}

/// What the ablation reports as it goes.
#[derive(Clone, Debug, PartialEq)]
pub enum AblationProgress<'a> {
    /// A run is about to train; `from` iterations are already done (0: a fresh run).
    Training {
        /// The run.
        run: &'a AblationRun,
        /// Iterations found in its checkpoint and continued from.
        from: usize,
    },
    /// A run's folder already holds its trained checkpoint: not retrained.
    Trained(&'a AblationRun),
    /// A run was evaluated, in `seconds` of wall time (`reused`: its `eval.json` was kept).
    Evaluated {
        /// The run.
        run: &'a AblationRun,
        /// Wall-clock seconds of its evaluation (0 when reused).
        seconds: f64,
        /// Whether the evaluation on file was reused.
        reused: bool,
    },
}

/// One metric over a method's seeds: mean and sample standard deviation of the finite values,
/// and how many seeds gave a non-finite one (a p60 error is infinite when more than 40 % of the
/// targets ended in a fall).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SeedStat {
    /// Mean of the finite values (NaN when none).
    #[serde(with = "crate::json_real")]
    pub mean: f64,
    /// Their sample standard deviation (n − 1; 0 for one value, NaN for none).
    #[serde(with = "crate::json_real")]
    pub std: f64,
    /// Seeds whose value is not finite, left out of `mean` and `std`.
    pub non_finite: usize,
}

impl SeedStat {
    /// The statistic of `values`.
    pub fn of(values: &[f64]) -> SeedStat {
        let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
        let n = finite.len() as f64;
        let mean = if finite.is_empty() {
            f64::NAN
        } else {
            finite.iter().sum::<f64>() / n
        };
        let std = match finite.len() {
            0 => f64::NAN,
            1 => 0.0,
            _ => (finite.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt(),
        };
        SeedStat {
            mean,
            std,
            non_finite: values.len() - finite.len(),
        }
    }

    fn cell(&self, digits: usize, seeds: usize) -> String {
        let base = if self.mean.is_nan() {
            "∞".to_string()
        } else {
            format!("{:.*} ± {:.*}", digits, self.mean, digits, self.std)
        };
        if self.non_finite > 0 && !self.mean.is_nan() {
            format!("{base} (∞ on {} of {seeds})", self.non_finite)
        } else {
            base
        }
    }
}

/// A method's metrics over its seeds (the `summary.json` entries and the seed table's rows).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MethodSummary {
    /// The method.
    pub method: String,
    /// Its seeds.
    pub seeds: Vec<u64>,
    /// Iterations each run trained.
    pub iterations: usize,
    /// Environment steps each run trained.
    pub env_steps: usize,
    /// IK solution rate along the reference trajectories.
    pub ik_solution_rate: SeedStat,
    /// 60th-percentile position error \[m\].
    pub position_p60: SeedStat,
    /// 60th-percentile rotation error \[rad\].
    pub rotation_p60: SeedStat,
    /// Fraction of targets ended closer in position.
    pub position_closer: SeedStat,
    /// Fraction of targets ended closer in rotation.
    pub rotation_closer: SeedStat,
    /// Falls during pose tracking (of `targets`).
    pub pose_falls: SeedStat,
    /// Targets per run.
    pub targets: usize,
    /// Mean linear velocity tracking error \[m/s\] (commands that did not fall).
    pub lvte: SeedStat,
    /// Mean angular velocity tracking error \[rad/s\].
    pub avte: SeedStat,
    /// Falls during velocity tracking (of `commands`).
    pub velocity_falls: SeedStat,
    /// Commands per run.
    pub commands: usize,
}

impl MethodSummary {
    /// The summary of one method's reports (one per seed, same protocol).
    pub fn of(method: &str, seeds: &[u64], reports: &[&EvalReport]) -> MethodSummary {
        let stat = |f: &dyn Fn(&EvalReport) -> f64| {
            SeedStat::of(&reports.iter().map(|r| f(r)).collect::<Vec<_>>())
        };
        let first = reports.first();
        MethodSummary {
            method: method.to_string(),
            seeds: seeds.to_vec(),
            iterations: first.map_or(0, |r| r.iterations),
            env_steps: first.map_or(0, |r| r.env_steps),
            ik_solution_rate: stat(&|r| r.pose.ik_solution_rate),
            position_p60: stat(&|r| r.pose.position_p60),
            rotation_p60: stat(&|r| r.pose.rotation_p60),
            position_closer: stat(&|r| r.pose.position_closer_fraction),
            rotation_closer: stat(&|r| r.pose.rotation_closer_fraction),
            pose_falls: stat(&|r| r.pose.falls as f64),
            targets: first.map_or(0, |r| r.pose.targets),
            lvte: stat(&|r| r.velocity.lvte_mean),
            avte: stat(&|r| r.velocity.avte_mean),
            velocity_falls: stat(&|r| r.velocity.falls as f64),
            commands: first.map_or(0, |r| r.velocity.commands),
        }
    }

    /// The markdown table of `summaries`: mean ± std over each method's seeds.
    pub fn markdown_table(summaries: &[MethodSummary]) -> String {
        let mut s = String::from(
            "| method | seeds | iterations | env steps | IK solution rate | pos. error p60 [m] | rot. error p60 [rad] | pos. closer | rot. closer | falls (pose) | LVTE [m/s] | AVTE [rad/s] | falls (vel.) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
        );
        for m in summaries {
            let n = m.seeds.len();
            let pct = |x: &SeedStat| {
                SeedStat {
                    mean: 100.0 * x.mean,
                    std: 100.0 * x.std,
                    non_finite: x.non_finite,
                }
                .cell(1, n)
                    + " %"
            };
            s.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} of {} | {} | {} | {} of {} |\n",
                m.method,
                m.seeds
                    .iter()
                    .map(u64::to_string)
                    .collect::<Vec<_>>()
                    .join(", "),
                m.iterations,
                m.env_steps,
                m.ik_solution_rate.cell(3, n),
                m.position_p60.cell(3, n),
                m.rotation_p60.cell(2, n),
                pct(&m.position_closer),
                pct(&m.rotation_closer),
                m.pose_falls.cell(1, n),
                m.targets,
                m.lvte.cell(3, n),
                m.avte.cell(3, n),
                m.velocity_falls.cell(1, n),
                m.commands,
            ));
        }
        s
    }
}

/// What [`ablate`] wrote.
#[derive(Clone, Debug)]
pub struct AblationFiles {
    /// `eval.json` (every run's report) and `eval.md` (their table, one row per run).
    pub report: ReportFiles,
    /// With seeds: `summary.md` (mean ± std per method; also at the top of `eval.md`) and
    /// `summary.json`.
    pub summary: Option<(PathBuf, PathBuf)>,
    /// The seed table (empty without seeds).
    pub summary_table: String,
}

/// Trains and evaluates every method of `plan` (loco_manip only) at every seed, draws the
/// Fig. 5 curves (`fig5_ik_solution_rate.png`, `fig5_velocity_tracking_reward.png`; seed bands
/// with seeds) and writes the reports into `plan.out`. Run folders already holding the
/// requested run are reused (see the module docs). `on_progress` hears of each run as it goes.
pub fn ablate(
    plan: &AblationPlan,
    options: &EvalOptions,
    mut on_progress: impl FnMut(AblationProgress<'_>),
) -> Result<AblationFiles> {
    check_names(&plan.methods)?;
    let seeded = !plan.seeds.is_empty();
    let seeds: Vec<Option<u64>> = if seeded {
        plan.seeds.iter().copied().map(Some).collect()
    } else {
        vec![None]
    };
    // Every configuration first, so a typo in the last one stops the ablation before hours of
    // training.
    let mut planned = Vec::new();
    for method in &plan.methods {
        for seed in &seeds {
            planned.push((method, run_config(plan, method, *seed)?));
        }
    }
    let mut reports = Vec::new();
    let mut curves: Vec<(String, Vec<IterationRecord>)> = Vec::new();
    for (method, cfg) in &planned {
        let run = AblationRun {
            method: method.name.clone(),
            seed: cfg.runner.seed,
            dir: cfg.runner.dir.clone(),
            iterations: cfg.task.iterations,
            num_envs: cfg.task.num_envs,
        };
        let history = train_or_reuse(cfg, &run, &mut on_progress)?;
        let name = if seeded {
            format!("{} (seed {})", run.method, run.seed)
        } else {
            run.method.clone()
        };
        let report = evaluate_or_reuse(&run, &name, options, &mut on_progress)?;
        curves.push((run.method.clone(), history));
        reports.push((run, report));
    }
    io(&plan.out, std::fs::create_dir_all(&plan.out))?;
    write_figures(&plan.out, &plan.methods, &curves, seeded)?;
    let all: Vec<EvalReport> = reports.iter().map(|(_, r)| r.clone()).collect();
    if !seeded {
        return Ok(AblationFiles {
            report: write_report(&plan.out, &all)?,
            summary: None,
            summary_table: String::new(),
        });
    }
    let summaries: Vec<MethodSummary> = plan
        .methods
        .iter()
        .map(|m| {
            let mine: Vec<&EvalReport> = reports
                .iter()
                .filter(|(run, _)| run.method == m.name)
                .map(|(_, r)| r)
                .collect();
            MethodSummary::of(&m.name, &plan.seeds, &mine)
        })
        .collect();
    let table = MethodSummary::markdown_table(&summaries);
    let report = write_report(&plan.out, &all)?;
    let md = plan.out.join("summary.md");
    io(&md, std::fs::write(&md, &table))?;
    let js = plan.out.join("summary.json");
    let text = serde_json::to_string_pretty(&summaries).map_err(|e| Error::InvalidArgument {
        what: "ablation summary".into(),
        message: e.to_string(),
    })?;
    io(&js, std::fs::write(&js, text))?;
    // eval.md: the seed table first, then one row per run.
    io(
        &report.markdown,
        std::fs::write(&report.markdown, format!("{table}\n{}", report.table)),
    )?;
    Ok(AblationFiles {
        report,
        summary: Some((md, js)),
        summary_table: table,
    })
}

fn check_names(methods: &[MethodSpec]) -> Result<()> {
    for (i, m) in methods.iter().enumerate() {
        if methods[..i].iter().any(|o| o.name == m.name) {
            return Err(Error::InvalidArgument {
                what: format!("method '{}'", m.name),
                message: "two methods share this name (and would share a run folder); name \
                          them (NAME: CONFIG.toml; …)"
                    .into(),
            });
        }
    }
    if methods.is_empty() {
        return Err(Error::InvalidArgument {
            what: "ablation".into(),
            message: "no methods (--configs or --method)".into(),
        });
    }
    Ok(())
}

/// The resolved configuration of one run: the method's file and overrides, the plan's, then
/// the run folder, seed, iterations and envs.
fn run_config(plan: &AblationPlan, method: &MethodSpec, seed: Option<u64>) -> Result<TrainConfig> {
    let dir = match seed {
        Some(s) => plan.out.join(&method.name).join(format!("seed{s}")),
        None => plan.out.join(&method.name),
    };
    let mut sets = method.overrides.clone();
    sets.extend(plan.overrides.iter().cloned());
    sets.push(format!("runner.dir={}", toml_string(&dir)));
    if let Some(s) = seed {
        sets.push(format!("runner.seed={s}"));
    }
    if let Some(i) = plan.iterations {
        sets.push(format!("task.iterations={i}"));
    }
    if let Some(n) = plan.num_envs {
        sets.push(format!("task.num_envs={n}"));
    }
    let cfg = TrainConfig::load(&method.config, &sets)?;
    if cfg.task.name != TaskName::LocoManip {
        return Err(Error::InvalidArgument {
            what: method.config.display().to_string(),
            message: "the ablation compares loco_manip configurations".into(),
        });
    }
    Ok(cfg)
}

/// A path as a TOML basic string (quotes and backslashes escaped).
fn toml_string(p: &Path) -> String {
    let s = p.display().to_string();
    format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))
}

/// The run already in the folder of `cfg`, when its `config.toml` is `cfg` (up to the
/// iteration count, checkpoint interval, progress bar and run folder — a copied ablation
/// folder still holds the original's `runner.dir`, and a resume writes where it is started)
/// and its checkpoint loads; `None` for a fresh folder or another run's.
fn saved_run(cfg: &TrainConfig, spec: &crate::rl::EnvSpec) -> Option<crate::rl::SavedRun> {
    let dir = &cfg.runner.dir;
    let saved = TrainConfig::load(&dir.join("config.toml"), &[]).ok()?;
    let mut same = saved.clone();
    same.task.iterations = cfg.task.iterations;
    same.runner.checkpoint_every = cfg.runner.checkpoint_every;
    same.runner.progress = cfg.runner.progress;
    same.runner.dir = cfg.runner.dir.clone();
    if !same.differences(cfg).ok()?.is_empty() {
        return None;
    }
    load_run(dir, spec).ok()
}

fn train_or_reuse(
    cfg: &TrainConfig,
    run: &AblationRun,
    on_progress: &mut impl FnMut(AblationProgress<'_>),
) -> Result<Vec<IterationRecord>> {
    let env = super::run_dir::robot_env(cfg, cfg.task.num_envs)?;
    let saved = saved_run(cfg, env.spec());
    let done = saved.as_ref().map(|s| s.iteration);
    if done != Some(cfg.task.iterations) {
        // An evaluation on file is of the checkpoint about to change.
        for stale in ["eval.json", "eval.md"] {
            let p = cfg.runner.dir.join(stale);
            if p.exists() {
                io(&p, std::fs::remove_file(&p))?;
            }
        }
    }
    match (done, saved) {
        (Some(d), Some(s)) if d == cfg.task.iterations => {
            on_progress(AblationProgress::Trained(run));
            Ok(s.history)
        }
        (Some(d), _) if d > 0 && d < cfg.task.iterations => {
            on_progress(AblationProgress::Training { run, from: d });
            save_config(cfg)?;
            let mut rest = cfg.clone();
            rest.task.iterations = cfg.task.iterations - d;
            let runner = train(env, &rest, true)?;
            Ok(runner.history().to_vec())
        }
        _ => {
            on_progress(AblationProgress::Training { run, from: 0 });
            save_config(cfg)?;
            let runner = train(env, cfg, false)?;
            Ok(runner.history().to_vec())
        }
    }
}

fn evaluate_or_reuse(
    run: &AblationRun,
    name: &str,
    options: &EvalOptions,
    on_progress: &mut impl FnMut(AblationProgress<'_>),
) -> Result<EvalReport> {
    let path = run.dir.join("eval.json");
    let on_file: Option<EvalReport> = std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| serde_json::from_str::<Vec<EvalReport>>(&t).ok())
        .and_then(|mut v| (v.len() == 1).then(|| v.remove(0)));
    if let Some(mut r) = on_file {
        if r.options == *options && r.iterations == run.iterations && r.eval_envs == run.num_envs {
            r.name = name.to_string();
            on_progress(AblationProgress::Evaluated {
                run,
                seconds: 0.0,
                reused: true,
            });
            return Ok(r);
        }
    }
    let evaluated = evaluate_run(&run.dir, name, options, run.num_envs, true)?;
    write_report(&run.dir, std::slice::from_ref(&evaluated.report))?;
    on_progress(AblationProgress::Evaluated {
        run,
        seconds: evaluated.seconds,
        reused: false,
    });
    Ok(evaluated.report)
}

fn write_figures(
    out: &Path,
    methods: &[MethodSpec],
    curves: &[(String, Vec<IterationRecord>)],
    seeded: bool,
) -> Result<()> {
    let figures = [
        (
            "fig5_ik_solution_rate.png",
            "ik_solution_rate",
            crate::plot::IK_TITLE,
            crate::plot::IK_LABEL,
            Some((0.0, 1.0)),
        ),
        (
            "fig5_velocity_tracking_reward.png",
            "velocity_tracking_reward",
            crate::plot::VEL_TITLE,
            crate::plot::VEL_LABEL,
            None,
        ),
    ];
    for (file, key, title, label, y_range) in figures {
        let plot = crate::plot::LinePlot {
            y_range,
            ..crate::plot::LinePlot::new(title, "iteration", label)
        };
        if seeded {
            let bands: Vec<crate::plot::MethodSeeds<'_>> = methods
                .iter()
                .map(|m| {
                    let seeds = curves
                        .iter()
                        .filter(|(n, _)| *n == m.name)
                        .map(|(_, h)| term_curve(h, key))
                        .collect();
                    (m.name.as_str(), seeds)
                })
                .collect();
            crate::plot::band_plot(&out.join(file), &plot, &bands)?;
        } else {
            let series: Vec<(&str, Vec<(f64, f64)>)> = curves
                .iter()
                .map(|(n, h)| (n.as_str(), term_curve(h, key)))
                .collect();
            plot.write(&out.join(file), &series)?;
        }
    }
    Ok(())
}
