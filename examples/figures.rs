//! Regenerates the figures of the committed results from their logs only (no training, a few
//! seconds).
//!
//! ```text
//! cargo run --release --example figures [-- --results results --out runs/figures]
//! cargo run --release --example figures -- --out results     # redraw the committed figures
//! ```
//!
//! Reads the `log.csv` / `terms.csv` the runner wrote into the run folders under `--results` and
//! writes under `--out` (default `runs/figures`), mirroring the layout:
//! - `aac_pfg/` and `aac_pfg_soft/`: `learning_curve.png` (mean episode return of every reward
//!   stream against environment steps, as `Runner::plot_learning_curve`) and
//!   `training_curves.png` (per-episode IK solution rate and velocity-tracking reward against the
//!   iteration, as `pfg train`'s `write_task_curves`, one panel each) and `workspace_map.png`
//!   (from the samples of `eval.json`, as `pfg eval`);
//! - `ablation/`: `fig5_ik_solution_rate.png` and `fig5_velocity_tracking_reward.png` (one seed
//!   per method, as `pfg ablate`) from `<method>.terms.csv`;
//! - `ablation_parts/fig5_seed_bands.png`: Fig. 5 with seed bands (mean over seeds of each
//!   seed's moving average, band min–max over seeds) for the 300-iteration methods that have
//!   `terms.csv` in at least two seed folders (`<method>_s<N>`);
//! - `sim_defaults/return_seed_bands.png`: the mean episode return with seed bands for the
//!   simulator settings with at least two seeds (these folders hold `log.csv` only);
//! - `mpi/learning_curves.png`: the one-process and the two-rank run of the data-parallel
//!   comparison.
//!
//! Folders without the logs a figure needs are skipped and named on the output.

mod common;

use std::path::{Path, PathBuf};

use clap::Parser;
use pfg::plot::{LinePlot, MethodSeeds, Panel, SeedCurves};

/// Per method, per panel (IK rate, velocity reward), the seeds' curves.
type PanelSeeds = (&'static str, Vec<SeedCurves>);

#[derive(Parser)]
#[command(about = "Regenerate the figures of the committed results from their logs")]
struct Args {
    /// Folder holding the committed results.
    #[arg(long, default_value = "results")]
    results: PathBuf,
    /// Write the figures here, in the same layout as under --results (default runs/figures:
    /// the committed figures stay as they are unless you point --out at --results).
    #[arg(long, default_value = "runs/figures")]
    out: PathBuf,
}

/// A CSV file the runner wrote: its header and its rows (empty or unparsable cells are `None`).
struct Csv {
    path: PathBuf,
    header: Vec<String>,
    rows: Vec<Vec<Option<f64>>>,
}

impl Csv {
    fn read(path: &Path) -> pfg::Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| pfg::Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        let header = lines
            .next()
            .map(|h| h.split(',').map(|c| c.trim().to_string()).collect())
            .unwrap_or_default();
        let rows = lines
            .map(|l| l.split(',').map(|c| c.trim().parse::<f64>().ok()).collect())
            .collect();
        Ok(Self {
            path: path.to_path_buf(),
            header,
            rows,
        })
    }

    fn column(&self, name: &str) -> pfg::Result<usize> {
        self.header
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| pfg::Error::InvalidArgument {
                what: self.path.display().to_string(),
                message: format!("no column '{name}' (columns: {})", self.header.join(", ")),
            })
    }

    /// `(x, y)` of the rows where both columns hold a number.
    fn curve(&self, x: &str, y: &str) -> pfg::Result<Vec<(f64, f64)>> {
        let (i, j) = (self.column(x)?, self.column(y)?);
        Ok(self
            .rows
            .iter()
            .filter_map(|r| Some((r.get(i).copied()??, r.get(j).copied()??)))
            .collect())
    }
}

/// Where a figure of `rel` (relative to the results folder) is written.
fn target(args: &Args, rel: &str) -> pfg::Result<PathBuf> {
    let path = args.out.join(rel);
    common::ensure_parent(&path)?;
    Ok(path)
}

use pfg::plot::{IK_LABEL, IK_TITLE, VEL_LABEL, VEL_TITLE};

/// `learning_curve.png` and `training_curves.png` of one run folder.
fn single_run(args: &Args, run: &str, method: &str) -> pfg::Result<()> {
    let dir = args.results.join(run);
    let log = dir.join("log.csv");
    if log.exists() {
        let csv = Csv::read(&log)?;
        let streams: Vec<String> = csv
            .header
            .iter()
            .filter_map(|h| h.strip_prefix("return_").map(str::to_string))
            .collect();
        let mut series = Vec::new();
        for s in &streams {
            series.push((s.as_str(), csv.curve("env_steps", &format!("return_{s}"))?));
        }
        let out = target(args, &format!("{run}/learning_curve.png"))?;
        LinePlot::new(
            format!("{method} ({run}): mean episode return over training"),
            "environment steps",
            "mean episode return (Σ weighted reward terms)",
        )
        .write(&out, &series)?;
        println!("wrote {}", out.display());
    } else {
        println!("skipped {}: no log.csv", dir.display());
    }
    let terms = dir.join("terms.csv");
    if terms.exists() {
        let csv = Csv::read(&terms)?;
        let out = target(args, &format!("{run}/training_curves.png"))?;
        pfg::plot::task_curves(
            &out,
            &format!(
                "{method} ({run}): per-episode diagnostics, mean over each iteration's episodes"
            ),
            &csv.curve("iteration", "ik_solution_rate")?,
            &csv.curve("iteration", "velocity_tracking_reward")?,
        )?;
        println!("wrote {}", out.display());
    } else {
        println!("skipped {}: no terms.csv", dir.display());
    }
    // The workspace map (Fig. 6) as `pfg eval` draws it (`EvalReport::workspace_map`), from the
    // samples in eval.json; read as JSON values because a fall's infinite error is stored as null.
    let eval = dir.join("eval.json");
    let report: Option<serde_json::Value> = std::fs::read_to_string(&eval)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let first = report.as_ref().and_then(|v| v.get(0));
    let samples = first
        .and_then(|r| r.get("pose")?.get("samples")?.as_array())
        .map(|a| {
            a.iter()
                .filter_map(|s| {
                    let p = s.get("position_body")?.as_array()?;
                    let e = s.get("position_error")?.as_f64().unwrap_or(f64::INFINITY);
                    Some((p.first()?.as_f64()?, p.get(2)?.as_f64()?, e))
                })
                .collect::<Vec<_>>()
        })
        .unwrap_or_default();
    if samples.is_empty() {
        println!("skipped {}: no eval.json with samples", eval.display());
    } else {
        let name = first
            .and_then(|r| r.get("name")?.as_str())
            .unwrap_or(method);
        let out = target(args, &format!("{run}/workspace_map.png"))?;
        pfg::plot::scatter_map(
            &out,
            &format!(
                "{name}: EE position error over the targets (blue 0 → red ≥ 0.3 m, black: fell)"
            ),
            "target x in the trunk frame [m]",
            "target z [m]",
            &samples,
            0.3,
        )?;
        println!("wrote {}", out.display());
    }
    Ok(())
}

/// `ablation/fig5_*.png`: one seed per method, from `<method>.terms.csv`.
fn ablation(args: &Args) -> pfg::Result<()> {
    let methods = [
        ("aac", "AAC"),
        ("aac_pfg", "AAC+PFG"),
        ("roa", "ROA"),
        ("roa_am", "ROA+AM"),
    ];
    let dir = args.results.join("ablation");
    let (mut ik, mut vel) = (Vec::new(), Vec::new());
    for (stem, name) in methods {
        let path = dir.join(format!("{stem}.terms.csv"));
        if !path.exists() {
            println!("skipped {}: missing", path.display());
            continue;
        }
        let csv = Csv::read(&path)?;
        ik.push((name, csv.curve("iteration", "ik_solution_rate")?));
        vel.push((name, csv.curve("iteration", "velocity_tracking_reward")?));
    }
    if ik.is_empty() {
        return Ok(());
    }
    let out = target(args, "ablation/fig5_ik_solution_rate.png")?;
    LinePlot {
        y_range: Some((0.0, 1.0)),
        ..LinePlot::new(
            "Fig. 5 (ablation, seed 1): IK solution rate, per-episode mean",
            "iteration",
            IK_LABEL,
        )
    }
    .write(&out, &ik)?;
    println!("wrote {}", out.display());
    let out = target(args, "ablation/fig5_velocity_tracking_reward.png")?;
    LinePlot::new(
        "Fig. 5 (ablation, seed 1): velocity-tracking reward exp(−|v_cmd − v| / σ)",
        "iteration",
        VEL_LABEL,
    )
    .write(&out, &vel)?;
    println!("wrote {}", out.display());
    Ok(())
}

/// The seed folders `<group>/<prefix>_s<N>` that hold `file`, sorted by N; prints the ones
/// without it.
fn seeds(args: &Args, group: &str, prefix: &str, file: &str) -> Vec<PathBuf> {
    let dir = args.results.join(group);
    let mut found: Vec<(u32, PathBuf)> = std::fs::read_dir(&dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().to_string();
            let n = name
                .strip_prefix(prefix)?
                .strip_prefix("_s")?
                .parse()
                .ok()?;
            Some((n, e.path()))
        })
        .collect();
    found.sort();
    let (with, without): (Vec<_>, Vec<_>) = found
        .into_iter()
        .map(|(_, p)| p)
        .partition(|p| p.join(file).exists());
    for p in without {
        println!("skipped {}: no {file}", p.display());
    }
    with
}

/// `task.iterations` of a run's `config.toml`, if it can be read.
fn budget(run: &Path) -> Option<i64> {
    let text = std::fs::read_to_string(run.join("config.toml")).ok()?;
    let v: toml::Value = toml::from_str(&text).ok()?;
    v.get("task")?.get("iterations")?.as_integer()
}

/// The methods (display name, seeds' curves of each column) with ≥ 2 seeds holding `file` and
/// the budget `iterations`.
fn banded(
    args: &Args,
    methods: &[(&'static str, &str, &str)],
    file: &str,
    iterations: i64,
    columns: &[(&str, &str)],
) -> pfg::Result<Vec<PanelSeeds>> {
    let mut out = Vec::new();
    for (name, group, prefix) in methods {
        let runs: Vec<PathBuf> = seeds(args, group, prefix, file)
            .into_iter()
            .filter(|r| {
                let ok = budget(r) == Some(iterations);
                if !ok {
                    println!("skipped {}: not {iterations} iterations", r.display());
                }
                ok
            })
            .collect();
        if runs.len() < 2 {
            println!(
                "skipped {name} ({group}/{prefix}_s*): {} seed(s) with {file}",
                runs.len()
            );
            continue;
        }
        let mut per_column = vec![Vec::new(); columns.len()];
        for r in &runs {
            let csv = Csv::read(&r.join(file))?;
            for (k, (x, y)) in columns.iter().enumerate() {
                per_column[k].push(csv.curve(x, y)?);
            }
        }
        out.push((*name, per_column));
    }
    Ok(out)
}

fn seed_counts(methods: &[PanelSeeds]) -> String {
    let n: Vec<String> = methods
        .iter()
        .map(|m| m.1.first().map(|s| s.len()).unwrap_or(0).to_string())
        .collect();
    n.join(" / ")
}

/// `ablation_parts/fig5_seed_bands.png`.
fn fig5_bands(args: &Args) -> pfg::Result<()> {
    let methods = [
        ("AAC+PFG", "sim_defaults", "implicit_10ms"),
        ("+ F_soft reward", "ablation_parts", "soft_reward"),
        ("+ IK prior", "ablation_parts", "ik_prior"),
        ("+ all extensions", "extensions", "aac_pfg_soft"),
    ];
    let found = banded(
        args,
        &methods,
        "terms.csv",
        300,
        &[
            ("iteration", "ik_solution_rate"),
            ("iteration", "velocity_tracking_reward"),
        ],
    )?;
    if found.is_empty() {
        println!("skipped Fig. 5 seed bands: no method with 2 seeds");
        return Ok(());
    }
    let column = |k: usize| -> Vec<MethodSeeds<'_>> {
        found
            .iter()
            .map(|(n, c)| (*n, c.get(k).cloned().unwrap_or_default()))
            .collect()
    };
    let (ik, vel) = (column(0), column(1));
    let ik_plot = LinePlot {
        y_range: Some((0.0, 1.0)),
        ..LinePlot::new(IK_TITLE, "iteration", IK_LABEL)
    };
    let vel_plot = LinePlot::new(VEL_TITLE, "iteration", VEL_LABEL);
    let out = target(args, "ablation_parts/fig5_seed_bands.png")?;
    pfg::plot::panels(
        &out,
        &format!(
            "Fig. 5, AAC+PFG with each extension, 300 iterations: bands across seeds ({} seeds), \
             per-episode means",
            seed_counts(&found)
        ),
        &[Panel::Bands(&ik_plot, &ik), Panel::Bands(&vel_plot, &vel)],
        2,
        (1500, 580),
    )?;
    println!("wrote {}", out.display());
    for (k, what) in [(0, "IK solution rate"), (1, "velocity-tracking reward")] {
        for (name, seeds) in column(k) {
            let b = pfg::plot::seed_band(&seeds, pfg::plot::Smoothing::Auto, Default::default());
            if let Some((x, m, lo, hi)) = b.last() {
                println!("  {what}, {name}: {m:.3} (seeds {lo:.3} … {hi:.3}) at iteration {x}");
            }
        }
    }
    Ok(())
}

/// `sim_defaults/return_seed_bands.png`.
fn return_bands(args: &Args) -> pfg::Result<()> {
    let methods = [
        (
            "reference: explicit PD, 5 ms × 4",
            "sim_defaults",
            "reference",
        ),
        (
            "defaults: implicit PD, 10 ms × 2",
            "sim_defaults",
            "implicit_10ms",
        ),
        ("explicit PD, 10 ms × 2", "sim_defaults", "explicit_10ms"),
    ];
    let found = banded(
        args,
        &methods,
        "log.csv",
        300,
        &[("iteration", "return_total")],
    )?;
    if found.is_empty() {
        println!("skipped return seed bands: no setting with 2 seeds");
        return Ok(());
    }
    let curves: Vec<MethodSeeds<'_>> = found
        .iter()
        .map(|(n, c)| (*n, c.first().cloned().unwrap_or_default()))
        .collect();
    let out = target(args, "sim_defaults/return_seed_bands.png")?;
    pfg::plot::band_plot(
        &out,
        &LinePlot::new(
            format!(
                "AAC+PFG on three simulator settings, 300 iterations: bands across seeds ({} seeds)",
                seed_counts(&found)
            ),
            "iteration (3072 environment steps each)",
            "mean episode return (Σ weighted reward terms)",
        ),
        &curves,
    )?;
    println!("wrote {}", out.display());
    Ok(())
}

/// `mpi/learning_curves.png`: the mean episode return of the one-process run and the two-rank
/// run of the same global envs against environment steps (the data-parallel comparison).
fn data_parallel(args: &Args) -> pfg::Result<()> {
    let runs = [
        ("one process, 2 threads, 128 envs", "mpi/one_process"),
        ("mpirun -np 2, 1 thread each, 2 × 64 envs", "mpi/two_ranks"),
    ];
    let mut series = Vec::new();
    for (name, rel) in runs {
        let log = args.results.join(rel).join("log.csv");
        if !log.exists() {
            println!("skipped {}: no log.csv", log.display());
            return Ok(());
        }
        series.push((name, Csv::read(&log)?.curve("env_steps", "return_total")?));
    }
    let out = target(args, "mpi/learning_curves.png")?;
    LinePlot::new(
        "configs/aac_pfg.toml, 300 iterations: one process against two ranks",
        "environment steps",
        "mean episode return (Σ weighted reward terms)",
    )
    .write(&out, &series)?;
    println!("wrote {}", out.display());
    Ok(())
}

fn run() -> pfg::Result<()> {
    let args = Args::parse();
    if pfg::plot::register_system_font().is_none() {
        println!("no system font found (set PFG_FONT): the figures will carry no text");
    }
    single_run(&args, "aac_pfg", "AAC+PFG")?;
    single_run(&args, "aac_pfg_soft", "AAC+PFG + extensions")?;
    ablation(&args)?;
    fig5_bands(&args)?;
    return_bands(&args)?;
    data_parallel(&args)
}

fn main() {
    common::main_with(run);
}
